//! When a vehicle took a sample, on our clock: its `time_boot_ms` plus an estimated offset.
//!
//! Arrival time says nothing about age once a host stalls: after a 2 s pause the kernel hands
//! over 2 s of buffered samples at once, all "just received". The vehicle's own clock dates
//! each one. The offset is the smallest `arrival - time_boot_ms` seen (one-way delay is never
//! negative, so the minimum converges on the true offset plus the smallest delay), allowed to
//! creep upwards slowly so it follows a vehicle clock that runs slow against ours. A large step
//! back of `time_boot_ms` is a reboot and starts the estimate afresh.

use std::time::Duration;

/// How fast the estimate may follow a vehicle clock running slow against ours (s per s).
const DRIFT: f64 = 1e-3;
/// `time_boot_ms` going back by more than this is a reboot, not a late sample.
pub const REBOOT_STEP: Duration = Duration::from_secs(5);

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VehicleClock {
    /// Our time minus the vehicle's, in seconds.
    offset: Option<f64>,
    /// Our time of the last update, for the drift allowance.
    updated: f64,
    last_boot_ms: Option<u32>,
    pub reboots: u64,
}

/// What a sample's `time_boot_ms` says about it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Dated {
    /// Newer than every sample before: taken at this time on our clock.
    Fresh(Duration),
    /// Older than the newest sample seen (reordered or duplicated on the way).
    Late,
}

impl VehicleClock {
    pub fn new() -> Self {
        Self::default()
    }

    /// Dates a sample stamped `boot_ms` that arrived at `arrival` (our clock).
    pub fn date(&mut self, boot_ms: u32, arrival: Duration) -> Dated {
        if let Some(last) = self.last_boot_ms {
            let back = last.saturating_sub(boot_ms);
            if boot_ms <= last && u64::from(back) < REBOOT_STEP.as_millis() as u64 {
                return Dated::Late;
            }
            if boot_ms < last {
                self.reboots += 1;
                self.offset = None;
            }
        }
        self.last_boot_ms = Some(boot_ms);
        let now = arrival.as_secs_f64();
        let vt = f64::from(boot_ms) / 1e3;
        let candidate = now - vt;
        let offset = match self.offset {
            Some(o) => (o + DRIFT * (now - self.updated).max(0.0)).min(candidate),
            None => candidate,
        };
        self.offset = Some(offset);
        self.updated = now;
        Dated::Fresh(Duration::from_secs_f64((vt + offset).clamp(0.0, now)))
    }

    /// Our clock minus the vehicle's (s), once a sample has been dated.
    pub fn offset(&self) -> Option<f64> {
        self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(x: u64) -> Duration {
        Duration::from_millis(x)
    }

    #[test]
    fn a_stall_does_not_make_old_samples_fresh() {
        let mut c = VehicleClock::new();
        // 20 ms samples arriving 1 ms after they were taken (vehicle clock 100 s ahead of ours).
        for k in 0..50u64 {
            let boot = 100_000 + 20 * k as u32;
            let Dated::Fresh(t) = c.date(boot, ms(1 + 20 * k)) else {
                panic!()
            };
            assert!(
                t.abs_diff(ms(1 + 20 * k)) < Duration::from_micros(1),
                "{t:?}"
            );
        }
        // We stall 2 s; then 100 buffered samples arrive at once.
        let arrival = ms(3000);
        let Dated::Fresh(t) = c.date(100_000 + 20 * 50, arrival) else {
            panic!()
        };
        assert!(arrival - t > ms(1900), "dated {t:?}, not at its arrival");
    }

    #[test]
    fn late_samples_and_reboots() {
        let mut c = VehicleClock::new();
        assert!(matches!(c.date(10_000, ms(5)), Dated::Fresh(_)));
        assert_eq!(c.date(9_980, ms(6)), Dated::Late);
        assert_eq!(c.date(10_000, ms(7)), Dated::Late);
        // A reboot: time_boot_ms starts again near zero.
        assert!(matches!(c.date(300, ms(8)), Dated::Fresh(t) if t.abs_diff(ms(8)) < ms(1)));
        assert_eq!(c.reboots, 1);
    }

    #[test]
    fn the_offset_follows_a_slow_vehicle_clock() {
        let mut c = VehicleClock::new();
        // The vehicle clock runs 100 ppm slow: without the drift allowance its samples would
        // look ever older.
        let mut worst: f64 = 0.0;
        for k in 0..100_000u64 {
            let ours = 0.02 * k as f64;
            let boot = (ours * (1.0 - 1e-4) * 1e3) as u32;
            let arrival = Duration::from_secs_f64(ours + 0.001);
            if let Dated::Fresh(t) = c.date(boot, arrival) {
                worst = worst.max((arrival - t).as_secs_f64());
            }
        }
        assert!(worst < 0.01, "age error {worst} s");
    }
}
