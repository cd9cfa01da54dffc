//! The `[soak]` section: how `companion soak` flies a course for hours and what its message
//! timing must meet. Every threshold has a default, so a scenario without the section soaks.

use super::ScenarioError;
use super::validate::Validator;
use super::{MissionSection, RunSection};
use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Duration;

/// The section as written.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SoakSection {
    /// Length of one statistics window (s): each becomes one line of timing.jsonl.
    pub window_s: f64,
    /// Flight time a soak lasts when `--duration` is not given (s).
    pub duration_s: f64,
    /// Round trips (start -> goal -> start) after which the soak ends; 0: no limit.
    pub laps: u64,
    /// Time the formation flies on at each end of the course, re-forming, before it turns (s).
    pub dwell_s: f64,
    /// A stream without its own `max_gap_ms` has a gap when one inter-arrival is longer than
    /// this many times its median.
    pub gap_factor: f64,
    /// Largest fraction of a vehicle's frames lost (by sequence number) in any window.
    pub max_loss: f64,
    /// Largest telemetry-to-set-point p99 of any vehicle over the run (ms of wall time; not
    /// judged when the flight clock is virtual).
    pub latency_p99_ms: f64,
    /// One row of trajectory.csv and metrics.csv per this much flight time (s); 0: every step.
    /// The safety metrics still see every step.
    pub trajectory_every_s: f64,
    /// A .tlog file is closed and the next begun at this size (MB)...
    pub tlog_max_mb: f64,
    /// ...and only this many are kept (the oldest is deleted).
    pub tlog_keep: usize,
    /// Per message name (as in the MAVLink XML, e.g. `LOCAL_POSITION_NED`): the least rate in
    /// any window and the longest gap. LOCAL_POSITION_NED and HEARTBEAT have defaults.
    pub streams: BTreeMap<String, StreamLimits>,
}

impl Default for SoakSection {
    fn default() -> Self {
        Self {
            window_s: 10.0,
            duration_s: 3600.0,
            laps: 0,
            dwell_s: 5.0,
            gap_factor: 5.0,
            max_loss: 0.01,
            latency_p99_ms: 20.0,
            trajectory_every_s: 0.5,
            tlog_max_mb: 64.0,
            tlog_keep: 4,
            streams: BTreeMap::new(),
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StreamLimits {
    /// Least messages per second in any window the stream was due in.
    pub min_rate_hz: Option<f64>,
    /// Longest time between two messages (ms).
    pub max_gap_ms: Option<f64>,
}

/// One stream's limits, by message id.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamRule {
    pub id: u32,
    pub name: &'static str,
    pub min_rate_hz: Option<f64>,
    pub max_gap: Option<Duration>,
}

/// The validated section.
#[derive(Clone, Debug, PartialEq)]
pub struct Soak {
    pub window: Duration,
    pub duration: Duration,
    pub laps: u64,
    pub dwell: Duration,
    pub gap_factor: f64,
    pub max_loss: f64,
    pub latency_p99: Duration,
    pub trajectory_every: Duration,
    pub tlog_max_bytes: u64,
    pub tlog_keep: usize,
    /// Sorted by id.
    pub streams: Vec<StreamRule>,
}

impl Soak {
    /// The thresholds of a scenario without a `[soak]` section (for `companion monitor`
    /// without a scenario).
    pub fn defaults() -> Self {
        Validator::new(std::path::Path::new("<defaults>"))
            .soak(
                &SoakSection::default(),
                &RunSection::default(),
                &MissionSection::default(),
            )
            .expect("the defaults are valid")
    }

    pub fn rule(&self, id: u32) -> Option<&StreamRule> {
        self.streams
            .binary_search_by_key(&id, |r| r.id)
            .ok()
            .map(|k| &self.streams[k])
    }
}

/// A message's name from its id, for reports; `None` for ids the dialect does not know.
pub fn message_name(id: u32) -> Option<&'static str> {
    MavMessage::default_message_from_id(id).map(|m| m.message_name())
}

/// The defaults follow the mission: positions are due every control period and are stale
/// after `telemetry_max_age_s`; heartbeats come at 1 Hz, and two lost in a row is a gap.
fn default_streams(
    run: &RunSection,
    mission: &MissionSection,
) -> [(&'static str, StreamLimits); 2] {
    [
        (
            "LOCAL_POSITION_NED",
            StreamLimits {
                min_rate_hz: Some(0.8 / run.dt),
                max_gap_ms: Some(mission.telemetry_max_age_s * 1e3),
            },
        ),
        (
            "HEARTBEAT",
            StreamLimits {
                min_rate_hz: Some(0.5),
                max_gap_ms: Some(2500.0),
            },
        ),
    ]
}

impl Validator<'_> {
    pub(super) fn soak(
        &self,
        s: &SoakSection,
        run: &RunSection,
        mission: &MissionSection,
    ) -> Result<Soak, ScenarioError> {
        for (name, v) in [
            ("soak.window_s", s.window_s),
            ("soak.duration_s", s.duration_s),
            ("soak.gap_factor", s.gap_factor),
            ("soak.latency_p99_ms", s.latency_p99_ms),
            ("soak.tlog_max_mb", s.tlog_max_mb),
        ] {
            self.positive(name, v)?;
        }
        for (name, v) in [
            ("soak.dwell_s", s.dwell_s),
            ("soak.trajectory_every_s", s.trajectory_every_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(self.err(name, format!("must be a finite number >= 0 (got {v})")));
            }
        }
        if !(0.0..=1.0).contains(&s.max_loss) {
            return Err(self.err(
                "soak.max_loss",
                format!("must be a fraction in [0, 1] (got {})", s.max_loss),
            ));
        }
        if s.tlog_keep == 0 {
            return Err(self.err("soak.tlog_keep", "must keep at least 1 file"));
        }
        let mut streams = Vec::new();
        let defaults = default_streams(run, mission);
        let given = s.streams.iter().map(|(k, v)| (k.as_str(), *v));
        let missing = defaults
            .into_iter()
            .filter(|(k, _)| !s.streams.contains_key(*k));
        for (name, limits) in given.chain(missing) {
            let field = format!("soak.streams.{name}");
            let Some(id) = MavMessage::message_id_from_name(name) else {
                return Err(self.err(
                    field,
                    "is not a MAVLink message name (write it as in the XML, e.g. LOCAL_POSITION_NED)",
                ));
            };
            if let Some(r) = limits.min_rate_hz {
                self.positive(&format!("{field}.min_rate_hz"), r)?;
            }
            if let Some(g) = limits.max_gap_ms {
                self.positive(&format!("{field}.max_gap_ms"), g)?;
            }
            streams.push(StreamRule {
                id,
                name: message_name(id).unwrap_or("?"),
                min_rate_hz: limits.min_rate_hz,
                max_gap: limits
                    .max_gap_ms
                    .map(|ms| Duration::from_secs_f64(ms / 1e3)),
            });
        }
        streams.sort_by_key(|r| r.id);
        let secs = Duration::from_secs_f64;
        Ok(Soak {
            window: secs(s.window_s),
            duration: secs(s.duration_s),
            laps: s.laps,
            dwell: secs(s.dwell_s),
            gap_factor: s.gap_factor,
            max_loss: s.max_loss,
            latency_p99: secs(s.latency_p99_ms / 1e3),
            trajectory_every: secs(s.trajectory_every_s),
            tlog_max_bytes: (s.tlog_max_mb * 1e6) as u64,
            tlog_keep: s.tlog_keep,
            streams,
        })
    }
}
