//! Behaviour parameters and the named choices that separate the project's defaults from
//! the published code's.

use crate::vshape::WingRule;
use crate::world::Gate;
use serde::{Deserialize, Serialize};

/// Gains of the five behaviours (the paper's symbols).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    pub k_f: f64,
    pub k_g: f64,
    pub k_o: f64,
    pub k_c: f64,
    pub beta_c: f64,
    pub k_r: f64,
    pub beta_r: f64,
}

impl Default for Gains {
    /// The published values.
    fn default() -> Self {
        Self {
            k_f: 0.8,
            k_g: 0.6,
            k_o: 1.0,
            k_c: 0.12,
            beta_c: 2.5,
            k_r: 0.12,
            beta_r: 2.5,
        }
    }
}

/// Whether the UAVs are updated from one snapshot or one after another in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UpdateOrder {
    /// All UAVs computed from one snapshot, then all moved: how real vehicles move.
    #[default]
    Synchronous,
    /// UAV 1..n in turn, each seeing the new state of those before it (the published code).
    Sequential,
}

/// How far the reconfiguration behaviour reaches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReconfigurationRange {
    /// Only same-wing UAVs within the sensing range r_s: what a UAV can actually sense.
    #[default]
    Sensing,
    /// Every same-wing pair at any distance (the published code).
    Unlimited,
}

/// The named choices where the project departs from the published code. `docs/profiles.md`
/// gives the reason for each.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Profile {
    pub update: UpdateOrder,
    pub wing_rule: WingRule,
    pub reconfiguration_range: ReconfigurationRange,
    /// Range gate of the obstacle, collision and (sensing-range) reconfiguration terms.
    pub gate: Gate,
    /// Clamp the singular denominators (|p_ij| - r_a, obstacle distance) to `guard_distance`
    /// and keep every repulsion repulsive inside r_a or inside an obstacle.
    pub singularity_guards: bool,
    /// Smallest denominator distance (m) the guards allow.
    pub guard_distance: f64,
    /// Norm limit of the goal term (m/s); none in the paper, 1.0 in the published code. The
    /// default 1.5 keeps the leader below v_max so followers have speed left to close gaps.
    pub goal_speed_limit: Option<f64>,
    /// The goal term is zero within this distance of the goal (m); 0.1 in the published code.
    pub goal_deadband: f64,
    /// Multiplies k_o; the published code hard-codes 1/2.
    pub obstacle_gain_factor: f64,
    /// The safety filter after the behaviour stack (`proto::safety`): no pair closes below
    /// r_a + `safety_margin`, no UAV below `safety_clearance` of an obstacle, faster than the
    /// gap closes in `safety_time_constant`.
    pub safety_filter: bool,
    pub safety_margin: f64,
    pub safety_clearance: f64,
    pub safety_time_constant: f64,
}

impl Default for Profile {
    /// The project defaults: physically sensible choices.
    fn default() -> Self {
        Self {
            update: UpdateOrder::Synchronous,
            wing_rule: WingRule::Symmetric,
            reconfiguration_range: ReconfigurationRange::Sensing,
            gate: Gate::Strict,
            singularity_guards: true,
            guard_distance: 0.01,
            goal_speed_limit: Some(1.5),
            goal_deadband: 0.0,
            obstacle_gain_factor: 1.0,
            safety_filter: true,
            safety_margin: 0.05,
            safety_clearance: 0.1,
            safety_time_constant: 0.25,
        }
    }
}

impl Profile {
    /// The published code's choices (with true polygon edges).
    pub fn reference() -> Self {
        Self {
            update: UpdateOrder::Sequential,
            wing_rule: WingRule::Reference,
            reconfiguration_range: ReconfigurationRange::Unlimited,
            gate: Gate::Inclusive,
            singularity_guards: false,
            guard_distance: 0.01,
            goal_speed_limit: Some(1.0),
            goal_deadband: 0.1,
            obstacle_gain_factor: 0.5,
            safety_filter: false,
            ..Self::default()
        }
    }

    /// The guard distance when guards are on.
    #[inline]
    pub fn guard(&self) -> Option<f64> {
        self.singularity_guards.then_some(self.guard_distance)
    }
}

/// Everything the behaviour stack needs besides the world and the goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Desired distance between consecutive UAVs (m).
    pub d: f64,
    /// Wing bearing from the leader's heading (rad); 3 pi / 4 trails the wings behind.
    pub alpha: f64,
    pub gains: Gains,
    /// Alert radius (m).
    pub r_a: f64,
    /// Sensing radius (m).
    pub r_s: f64,
    /// Norm clip of the summed command (m/s).
    pub v_max: f64,
    pub profile: Profile,
}

impl Default for Params {
    /// The paper's narrow-passage parameters with the project's default profile.
    fn default() -> Self {
        Self {
            d: 0.8,
            alpha: 3.0 * std::f64::consts::FRAC_PI_4,
            gains: Gains::default(),
            r_a: 0.3,
            r_s: 2.0,
            v_max: 2.0,
            profile: Profile::default(),
        }
    }
}
