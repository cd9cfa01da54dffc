//! What a flight core is started with beyond the scenario, and the phase it is in.

use proto::signing::Key;
use std::time::Duration;

/// The flight's phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Startup,
    Formation,
    Ending,
    Finished,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Startup => "startup",
            Phase::Formation => "formation",
            Phase::Ending => "ending",
            Phase::Finished => "finished",
        }
    }
}

/// Options of the core beyond the scenario.
#[derive(Clone, Debug, Default)]
pub struct CoreOptions {
    /// Land every vehicle at the end (after the goal or a vehicle lost to `land_all`).
    pub land: bool,
    /// Unix time (us) at flight time zero: the .tlog's timestamps and the signing clock.
    pub epoch_us: u64,
    /// Keep a .tlog in memory.
    pub tlog: bool,
    /// MAVLink 2 signing: sign everything sent, and accept only correctly signed frames.
    pub signing_key: Option<Key>,
    /// Turn off the streams the companion never reads on each vehicle's link at connect
    /// (`spec::QUIET_STREAMS`): right for a link of our own, not for one a ground station
    /// shares.
    pub quiet_streams: bool,
    /// Fly the course back and forth instead of once (`companion soak`).
    pub soak: Option<SoakRun>,
}

/// How long a soak flies: its formation flight ends after `duration` or `laps` round trips
/// (0: no limit), whichever comes first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoakRun {
    pub duration: Duration,
    pub laps: u64,
}
