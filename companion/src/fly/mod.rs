//! `companion fly`: the formation flown over MAVLink, against real vehicles or the bundled SITL.
//!
//! [`flight::FlightCore`] decides everything and does no IO; [`driver`] moves its datagrams
//! over UDP on the wall clock (or the in-process SITL's clock); [`harness`] wires it to the
//! simulated fleet in memory on a virtual clock. See `docs/design.md`.

pub mod driver;
mod ending;
pub mod event;
pub mod flight;
mod formation;
#[cfg(feature = "sitl")]
pub mod harness;
mod options;
pub mod outbox;
mod progress;
pub mod record;
pub mod routing;
pub(crate) mod sockets;
pub mod spec;
mod startup;
pub mod timing;
pub mod tlog;
mod vehicle;

#[cfg(feature = "sitl")]
pub use driver::SitlOptions;
pub use driver::{FlyOptions, FlyReport, fly, runtime};
pub use event::{Event, Outcome};
pub use flight::{CoreOptions, FlightCore, Phase, SoakRun};
pub use spec::VehicleSpec;
