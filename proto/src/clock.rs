//! A sim clock one process can share between its simulator and its controller.
//!
//! An in-process lock-stepped or sped-up SITL owns the time; the companion reads the same
//! value, so every timeout on both sides runs on one clock (no wall-clock timeout inside a
//! sped-up run). Reading it is not IO: it is a number another part of the program writes.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

#[derive(Clone, Debug, Default)]
pub struct SharedClock(Arc<AtomicU64>);

impl SharedClock {
    pub fn new() -> Self {
        Self::default()
    }

    /// Sim time since the simulation started.
    pub fn now(&self) -> Duration {
        Duration::from_micros(self.0.load(Ordering::Acquire))
    }

    /// Moves the clock to `t` (never backwards).
    pub fn set(&self, t: Duration) {
        let us = u64::try_from(t.as_micros()).unwrap_or(u64::MAX);
        self.0.fetch_max(us, Ordering::AcqRel);
    }
}

/// Unix time now (us): what the drivers stamp a run's start with (the .tlog, the signing
/// clock). Logic never calls it; it is handed the result.
pub fn unix_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::SystemTime::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shared_and_monotonic() {
        let a = SharedClock::new();
        let b = a.clone();
        a.set(Duration::from_millis(20));
        assert_eq!(b.now(), Duration::from_millis(20));
        a.set(Duration::from_millis(10));
        assert_eq!(b.now(), Duration::from_millis(20));
    }
}
