//! The companion controller: offline simulation, run metrics and outputs, and (over MAVLink)
//! flying the formation.

pub mod console;
pub mod fly;
pub mod metrics;
pub mod monitor;
pub mod output;
pub mod report;
pub mod sim;
pub mod simulate;
pub mod stepper;
pub mod sweep;
pub mod timing;
