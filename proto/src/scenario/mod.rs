//! Scenario files: TOML in, a validated [`Scenario`] out, or one error naming the file, the
//! field and the rule it breaks.

mod soak;
mod validate;

pub use soak::{Soak, SoakSection, StreamLimits, StreamRule, message_name};

use crate::geom::Vec2;
use crate::params::{Gains, Params, Profile};
use crate::start::{StartError, sample_start};
use crate::world::World;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file as written. Public so that tools (sweeps) can change a field and validate again.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub description: Option<String>,
    pub formation: FormationSection,
    #[serde(default)]
    pub gains: Gains,
    #[serde(default)]
    pub uav: UavSection,
    #[serde(default)]
    pub profile: Profile,
    #[serde(default)]
    pub run: RunSection,
    pub start: StartSection,
    pub goal: GoalSection,
    #[serde(default)]
    pub world: WorldSection,
    /// How `companion fly` takes the vehicles up and flies them.
    #[serde(default)]
    pub mission: MissionSection,
    /// The real vehicles `companion fly` talks to, one per slot in order (not needed with `--sitl`).
    #[serde(default)]
    pub vehicles: Vec<VehicleSection>,
    /// How `companion soak` flies for hours, and its timing thresholds.
    #[serde(default)]
    pub soak: SoakSection,
}

/// What to do when a vehicle goes silent during the formation flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OnVehicleLost {
    /// The rest re-form a V of n - 1 (leader re-chosen) and go on.
    #[default]
    Reform,
    /// Every vehicle switches to its hold mode and the flight ends.
    HoldAll,
    /// Every vehicle lands and the flight ends.
    LandAll,
}

/// What a formation step sends each vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Setpoints {
    /// The behaviour stack runs on a reference formation (the paper's single integrators) that
    /// each vehicle tracks with position + velocity set-points, its own position loop damping
    /// the error; a reference that runs ahead of its vehicle is held within the leash.
    #[default]
    Reference,
    /// The paper's way: the behaviour stack runs on the vehicles' telemetry and each gets its
    /// command as a bare velocity set-point.
    Velocity,
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionSection {
    /// Formation height above each vehicle's origin (m).
    pub altitude: f64,
    /// The climb is done within this distance of the formation height (m).
    pub altitude_tolerance: f64,
    /// Altitude hold: vz = altitude_gain * (z_target - z), clipped to vz_max (1/s, m/s).
    pub altitude_gain: f64,
    pub vz_max: f64,
    /// Point each vehicle's nose along its heading (yaw set-point); otherwise yaw is left alone.
    pub yaw_along_heading: bool,
    /// A set-point is computed only from telemetry this fresh (s); a staler vehicle gets none.
    pub telemetry_max_age_s: f64,
    /// A vehicle with no heartbeat for this long is lost (s).
    pub heartbeat_timeout_s: f64,
    pub on_vehicle_lost: OnVehicleLost,
    /// Time allowed for every heartbeat and position to arrive (s).
    pub connect_timeout_s: f64,
    /// Time allowed for arming, retries included (s).
    pub arm_timeout_s: f64,
    /// Time allowed for the climb to formation height (s).
    pub climb_timeout_s: f64,
    /// PX4: set-points stream this long before OFFBOARD is asked for (s).
    pub prestream_s: f64,
    /// Altitude hold at formation height for this long before the formation starts (s).
    pub settle_s: f64,
    /// Time allowed for the hold-mode switch and the landing at the end (s).
    pub end_timeout_s: f64,
    pub setpoints: Setpoints,
    /// Reference set-points: how far a vehicle's reference may run ahead of its measured
    /// position (m) before it is held back.
    pub tracking_leash_m: f64,
    /// The safety filter's time constant in a flight (s), in place of the profile's
    /// `safety_time_constant` (which the offline runs keep): a gap may close no faster than
    /// in this time. Real vehicles answer a set-point a few tenths of a second late and
    /// overshoot, so a filter that lets single integrators close a gap in 0.25 s lets
    /// vehicles run into each other (`docs/fly.md`).
    pub safety_time_constant_s: f64,
    /// MAVLink 2 signing key file (64 hex digits or 32 raw bytes), relative to the scenario
    /// file: everything sent is signed, and only correctly signed frames are accepted.
    pub signing_key: Option<PathBuf>,
}

impl Default for MissionSection {
    fn default() -> Self {
        Self {
            altitude: 5.0,
            altitude_tolerance: 0.3,
            altitude_gain: 1.0,
            vz_max: 1.0,
            yaw_along_heading: false,
            telemetry_max_age_s: 0.3,
            heartbeat_timeout_s: 3.0,
            on_vehicle_lost: OnVehicleLost::Reform,
            // Five ArduPilot SITL instances on a loaded 2-core host report positions after
            // 68-77 s.
            connect_timeout_s: 120.0,
            arm_timeout_s: 30.0,
            climb_timeout_s: 60.0,
            prestream_s: 1.0,
            settle_s: 1.0,
            end_timeout_s: 60.0,
            setpoints: Setpoints::Reference,
            tracking_leash_m: 0.3,
            safety_time_constant_s: 2.5,
            signing_key: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSection {
    /// MAVLink system id of the vehicle's autopilot (1..=254; 255 is the companion).
    pub system_id: u8,
    /// `udpin:HOST:PORT` or `udpout:HOST:PORT`; several vehicles may share one.
    pub url: String,
    /// Where the vehicle's local NED origin sits in the formation frame (m).
    pub origin: [f64; 2],
    /// `px4` or `ardupilot`; detected from the heartbeat when absent.
    #[serde(default)]
    pub flavour: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FormationSection {
    /// Number of UAVs.
    pub n: usize,
    /// Desired distance between consecutive UAVs (m).
    pub d: f64,
    /// Wing bearing from the leader's heading, in degrees (135 = 3 pi / 4).
    pub alpha_deg: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct UavSection {
    pub r_a: f64,
    pub r_s: f64,
    pub v_max: f64,
}

impl Default for UavSection {
    fn default() -> Self {
        Self {
            r_a: 0.3,
            r_s: 2.0,
            v_max: 2.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSection {
    /// Control period (s).
    pub dt: f64,
    pub max_steps: u64,
    /// The run ends when the leader is within this distance of the goal (m).
    pub goal_tolerance: f64,
    /// Seed of the start sampling; `--seed` overrides it.
    pub seed: u64,
    /// Samples before this time (s) belong to the start: they count for `min_pair_distance`
    /// but not for `min_pair_distance_after_start` or `collisions`.
    pub start_window_s: f64,
}

impl Default for RunSection {
    fn default() -> Self {
        Self {
            dt: 0.02,
            max_steps: 10_000,
            goal_tolerance: 0.1,
            seed: 1,
            start_window_s: 1.0,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StartSection {
    /// Centre of the start square (m).
    pub center: [f64; 2],
    /// Half-width of the start square (m): each UAV is drawn uniformly in centre +- spread.
    #[serde(default = "default_spread")]
    pub spread: f64,
    /// Explicit start positions, one per UAV in slot order; they override sampling.
    #[serde(default)]
    pub positions: Option<Vec<[f64; 2]>>,
}

fn default_spread() -> f64 {
    1.0
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GoalSection {
    pub position: [f64; 2],
}

#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSection {
    /// Area drawn in plots: `[[x_min, y_min], [x_max, y_max]]`. Its edges are not walls.
    #[serde(default)]
    pub bounds: Option<[[f64; 2]; 2]>,
    /// The published narrow-passage map, with its corridor width as a parameter.
    #[serde(default)]
    pub narrow_passage: Option<NarrowPassageSection>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct NarrowPassageSection {
    /// Corridor width (m); the published map has 0.7.
    pub width: f64,
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObstacleSpec {
    Polygon { vertices: Vec<[f64; 2]> },
    Circle { center: [f64; 2], radius: f64 },
}

/// A validated scenario, ready to run.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    pub source: PathBuf,
    pub n: usize,
    pub params: Params,
    pub run: RunSection,
    pub start_center: Vec2,
    pub start_spread: f64,
    pub start_positions: Option<Vec<Vec2>>,
    pub goal: Vec2,
    pub world: World,
    pub soak: Soak,
    /// The file as parsed, for tools that change a field and validate again.
    pub file: ScenarioFile,
}

/// Why a scenario file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read the file: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}:{column}: field `{field}`: {message}")]
    Parse {
        file: PathBuf,
        line: usize,
        column: usize,
        field: String,
        message: String,
    },
    #[error("{file}: field `{field}`: {rule}")]
    Invalid {
        file: PathBuf,
        field: String,
        rule: String,
    },
}

impl ScenarioError {
    pub fn field(&self) -> Option<&str> {
        match self {
            ScenarioError::Read { .. } => None,
            ScenarioError::Parse { field, .. } | ScenarioError::Invalid { field, .. } => {
                Some(field)
            }
        }
    }
}

impl Scenario {
    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates TOML text; `path` names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|e| parse_error(e, text, path))?;
        Self::from_file(file, path)
    }

    /// Validates a parsed file.
    pub fn from_file(file: ScenarioFile, path: &Path) -> Result<Self, ScenarioError> {
        validate::validate(file, path)
    }

    /// The signing key file `mission.signing_key` names, relative to the scenario file.
    pub fn signing_key_file(&self) -> Option<PathBuf> {
        let k = self.file.mission.signing_key.as_ref()?;
        Some(match self.source.parent() {
            Some(dir) if k.is_relative() => dir.join(k),
            _ => k.clone(),
        })
    }

    /// Start positions, one per slot: the explicit ones, or the seeded draw.
    pub fn start_positions(&self, seed: u64) -> Result<Vec<Vec2>, StartError> {
        match &self.start_positions {
            Some(ps) => Ok(ps.clone()),
            None => sample_start(
                self.n,
                self.start_center,
                self.start_spread,
                self.params.r_a,
                &self.world,
                seed,
            ),
        }
    }
}

fn parse_error(e: toml::de::Error, text: &str, path: &Path) -> ScenarioError {
    let offset = e.span().map(|s| s.start).unwrap_or(0).min(text.len());
    // A missing key or section has no line of its own: name it instead of the line the
    // parser points at (the file's first line for a missing top-level section).
    if let Some(name) = e
        .message()
        .strip_prefix("missing field `")
        .and_then(|m| m.split('`').next())
    {
        let field = if offset == 0 {
            name.to_owned()
        } else {
            format!("{}.{name}", field_at(text, offset))
        };
        let what = if offset == 0 {
            format!("the scenario needs its [{name}] section")
        } else {
            "is required".to_owned()
        };
        return ScenarioError::Invalid {
            file: path.to_owned(),
            field,
            rule: format!("missing: {what}"),
        };
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = offset - before.rfind('\n').map(|i| i + 1).unwrap_or(0) + 1;
    ScenarioError::Parse {
        file: path.to_owned(),
        line,
        column,
        field: field_at(text, offset),
        message: e.message().trim().to_owned(),
    }
}

/// Dotted name of the key at byte `offset`: the last table header above it plus the key on its line.
fn field_at(text: &str, offset: usize) -> String {
    let line_start = text[..offset].rfind('\n').map(|i| i + 1).unwrap_or(0);
    let line_end = text[offset..]
        .find('\n')
        .map(|i| offset + i)
        .unwrap_or(text.len());
    let line = text[line_start..line_end].trim();
    let header = |l: &str| {
        let l = l.trim();
        l.starts_with('[').then(|| {
            l.trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_owned()
        })
    };
    if let Some(h) = header(line) {
        return h;
    }
    let section = text[..line_start].lines().rev().find_map(header);
    let key = line.split('=').next().unwrap_or("").trim();
    match (section, key.is_empty()) {
        (Some(s), false) => format!("{s}.{key}"),
        (Some(s), true) => s,
        (None, false) => key.to_owned(),
        (None, true) => "(top level)".to_owned(),
    }
}

#[cfg(test)]
mod tests;
