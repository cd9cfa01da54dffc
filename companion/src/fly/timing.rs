//! `timing.json`: per-vehicle message timing of a flight (telemetry rate and inter-arrival
//! percentiles, sequence gaps, set-point send jitter, telemetry-to-set-point latency).

use proto::link::LinkStats;
use serde::Serialize;
use std::time::Duration;

/// p50, p99 and max of a sample, in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    pub count: usize,
}

impl Percentiles {
    /// Nearest-rank percentiles; all zero for an empty sample.
    pub fn of(mut xs: Vec<f64>) -> Self {
        if xs.is_empty() {
            return Self::default();
        }
        xs.sort_by(f64::total_cmp);
        let rank = |q: f64| xs[((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len()) - 1];
        Self {
            p50: rank(0.50),
            p99: rank(0.99),
            max: xs[xs.len() - 1],
            count: xs.len(),
        }
    }
}

fn intervals_ms(ts: &[Duration]) -> Vec<f64> {
    ts.windows(2)
        .map(|w| (w[1].saturating_sub(w[0])).as_secs_f64() * 1e3)
        .collect()
}

#[derive(Clone, Debug, Serialize)]
pub struct VehicleTiming {
    pub system_id: u8,
    pub telemetry_samples: u64,
    /// Samples per second of the flight clock, over the span they arrived in.
    pub telemetry_rate_hz: f64,
    pub telemetry_inter_arrival_ms: Percentiles,
    /// Frames missing from the vehicle's sequence numbers (late ones not counted).
    pub sequence_gaps: u64,
    /// Frames that arrived twice, and after a later one.
    pub duplicate_frames: u64,
    pub late_frames: u64,
    /// Telemetry samples older than the newest one seen (dropped).
    pub reordered: u64,
    /// Well-framed frames of message ids the dialect does not know (skipped whole).
    pub unknown_message_frames: u64,
    /// Telemetry dropped as implausible, by reason: NaN or infinite, beyond reach, a clock
    /// that jumped ahead of ours, a position that moved faster than any multirotor.
    pub dropped_non_finite: u64,
    pub dropped_out_of_reach: u64,
    pub dropped_time_jump: u64,
    pub dropped_position_jump: u64,
    /// Heartbeats whose changed mode or arming was not confirmed by the next one.
    pub unconfirmed_heartbeats: u64,
    pub setpoints_sent: usize,
    pub setpoint_interval_ms: Percentiles,
    /// |interval - dt| of consecutive set-points.
    pub setpoint_jitter_ms: Percentiles,
    /// Wall time from receiving the telemetry that completed a control step to its set-point
    /// leaving the socket.
    pub telemetry_to_setpoint_us: Percentiles,
}

impl VehicleTiming {
    pub fn new(
        system_id: u8,
        link: &LinkStats,
        setpoints: &[Duration],
        dt: Duration,
        latency_us: Vec<f64>,
    ) -> Self {
        let arrivals = &link.telemetry_arrivals;
        let span = match (arrivals.first(), arrivals.last()) {
            (Some(a), Some(b)) if b > a => (*b - *a).as_secs_f64(),
            _ => 0.0,
        };
        let sp = intervals_ms(setpoints);
        let dt_ms = dt.as_secs_f64() * 1e3;
        Self {
            system_id,
            telemetry_samples: arrivals.len() as u64,
            telemetry_rate_hz: if span > 0.0 {
                (arrivals.len() - 1) as f64 / span
            } else {
                0.0
            },
            telemetry_inter_arrival_ms: Percentiles::of(intervals_ms(arrivals)),
            sequence_gaps: link.seq.lost,
            duplicate_frames: link.seq.duplicates,
            late_frames: link.seq.reordered,
            reordered: link.reordered,
            unknown_message_frames: link.unknown_frames,
            dropped_non_finite: link.non_finite,
            dropped_out_of_reach: link.out_of_reach,
            dropped_time_jump: link.time_jump,
            dropped_position_jump: link.position_jump,
            unconfirmed_heartbeats: link.unconfirmed_heartbeats,
            setpoints_sent: setpoints.len(),
            setpoint_jitter_ms: Percentiles::of(sp.iter().map(|x| (x - dt_ms).abs()).collect()),
            setpoint_interval_ms: Percentiles::of(sp),
            telemetry_to_setpoint_us: Percentiles::of(latency_us),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_hand() {
        let p = Percentiles::of((1..=100).map(f64::from).collect());
        assert_eq!((p.p50, p.p99, p.max, p.count), (50.0, 99.0, 100.0, 100));
        assert_eq!(Percentiles::of(vec![]), Percentiles::default());
    }

    #[test]
    fn timing_from_arrivals() {
        let ms = Duration::from_millis;
        let mut link = LinkStats {
            telemetry_arrivals: (0..=50).map(|k| ms(20 * k)).collect(),
            ..Default::default()
        };
        for s in [0, 1, 4] {
            link.seq.observe(s);
        }
        let sp = vec![ms(0), ms(20), ms(45)];
        let t = VehicleTiming::new(1, &link, &sp, ms(20), vec![100.0]);
        assert!((t.telemetry_rate_hz - 50.0).abs() < 1e-9);
        assert_eq!(t.telemetry_inter_arrival_ms.max, 20.0);
        assert_eq!(t.setpoint_jitter_ms.max, 5.0);
        assert_eq!(t.sequence_gaps, 2);
    }
}
