//! timing.json's `vehicles`: one summary per vehicle of a flight (telemetry rate and
//! inter-arrivals, sequence gaps, plausibility drops, set-point interval, jitter and latency),
//! read from the flight's message timing (`crate::timing`) and its link counters.

use super::flight::FlightCore;
use crate::timing::SourceKey;
use crate::timing::hist::Figures;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::LOCAL_POSITION_NED_DATA;
use proto::autopilot::AUTOPILOT_COMPONENT;
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct VehicleTiming {
    pub system_id: u8,
    pub telemetry_samples: u64,
    /// Samples per second of the flight clock, over the span they arrived in.
    pub telemetry_rate_hz: f64,
    pub telemetry_inter_arrival_ms: Figures,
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
    pub setpoints_sent: u64,
    pub setpoint_interval_ms: Figures,
    /// |interval - dt| of consecutive set-points.
    pub setpoint_jitter_ms: Figures,
    /// Wall time from receiving the telemetry that completed a control step to its set-point
    /// leaving the socket (us).
    pub telemetry_to_setpoint_us: Figures,
}

impl VehicleTiming {
    pub fn of(core: &FlightCore, i: usize) -> Self {
        let link = core.link(i);
        let stats = &link.stats;
        let key = SourceKey {
            link: core.link_of(i),
            system_id: link.system_id,
            component_id: AUTOPILOT_COMPONENT,
        };
        let timing = core.timing();
        let end = core.now();
        let telemetry = timing
            .stream(key, LOCAL_POSITION_NED_DATA::ID)
            .map(|s| s.run(end));
        let seq = timing.seq(key).unwrap_or_default();
        let (sent, jitter, latency) = timing.sent_figures(i);
        let sent = sent.run(end);
        Self {
            system_id: link.system_id,
            telemetry_samples: telemetry.as_ref().map_or(0, |t| t.count),
            telemetry_rate_hz: telemetry.as_ref().map_or(0.0, |t| t.rate_hz),
            telemetry_inter_arrival_ms: telemetry.map(|t| t.inter_ms).unwrap_or_default(),
            sequence_gaps: seq.lost,
            duplicate_frames: seq.duplicates,
            late_frames: seq.reordered,
            reordered: stats.reordered,
            unknown_message_frames: stats.unknown_frames,
            dropped_non_finite: stats.non_finite,
            dropped_out_of_reach: stats.out_of_reach,
            dropped_time_jump: stats.time_jump,
            dropped_position_jump: stats.position_jump,
            unconfirmed_heartbeats: stats.unconfirmed_heartbeats,
            setpoints_sent: sent.count,
            setpoint_interval_ms: sent.inter_ms,
            setpoint_jitter_ms: jitter,
            telemetry_to_setpoint_us: latency.scaled(1e3),
        }
    }
}
