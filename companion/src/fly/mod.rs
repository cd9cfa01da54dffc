//! `companion fly`: the formation flown over MAVLink, against the bundled SITL or real vehicles.
//!
//! [`mission`] decides everything (pure); [`driver`] moves bytes and owns the clock.

pub mod driver;
pub mod mission;
pub mod timing;
pub mod tlog;

pub use driver::{FlyOptions, FlyReport, SitlOptions, fly};
