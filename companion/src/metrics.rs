//! Run metrics, one definition for offline runs and flights (see docs/metrics.md).

use proto::grid::{min_pair_distance, pairs_within};
use proto::{FormationFrame, Params, Sightings, UavState, Vec2, World};
use serde::{Deserialize, Serialize};

/// Metrics of one sample (one row of metrics.csv).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    /// Mean over followers of |p_i - p_i^d| (m).
    pub formation_error: f64,
    /// Smallest distance between any two UAVs (m).
    pub min_pair_distance: f64,
    /// Mean of |p_i - p_{i+1}| over consecutive slots (m).
    pub mean_consecutive_distance: f64,
    /// Order Phi (eq. 11) of the headings, in [0, 1].
    pub order: f64,
    /// UAVs whose reconfiguration term is active.
    pub reconfiguration_active: usize,
}

impl StepMetrics {
    pub fn compute(
        states: &[UavState],
        goal: Vec2,
        params: &Params,
        reconfiguration_active: usize,
    ) -> Self {
        let n = states.len();
        let frame = FormationFrame::of(states, goal, params.alpha);
        let followers = n.saturating_sub(1).max(1) as f64;
        let formation_error = (0..n)
            .filter(|&i| i != frame.leader)
            .map(|i| (states[i].p - frame.desired(i, params)).norm())
            .sum::<f64>()
            / followers;
        let positions: Vec<Vec2> = states.iter().map(|s| s.p).collect();
        let mean_consecutive_distance = if n >= 2 {
            positions
                .windows(2)
                .map(|w| (w[0] - w[1]).norm())
                .sum::<f64>()
                / (n - 1) as f64
        } else {
            0.0
        };
        let heading_sum = states
            .iter()
            .fold(Vec2::zeros(), |acc, s| acc + s.unit_dir());
        Self {
            formation_error,
            min_pair_distance: min_pair_distance(&positions, params.r_s),
            mean_consecutive_distance,
            order: heading_sum.norm() / n.max(1) as f64,
            reconfiguration_active,
        }
    }
}

/// The keys of summary.json. A figure no sample gave (a flight that failed at start-up) is
/// NaN, written `null`, never a made-up number.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub seed: u64,
    pub n: usize,
    pub reached_goal: bool,
    /// No pair closer than r_a after the start window and no UAV ever inside an obstacle.
    #[serde(default)]
    pub safe: bool,
    #[serde(default)]
    pub r_a: f64,
    pub steps: u64,
    #[serde(deserialize_with = "null_as_nan")]
    pub sim_time_s: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub formation_error_mean: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub table_error: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub min_pair_distance: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub min_pair_distance_after_start: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub min_obstacle_clearance: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub mean_consecutive_distance: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub order_final: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub order_mean: f64,
    pub collisions: u64,
    pub reconfiguration_active_max: usize,
    #[serde(deserialize_with = "null_as_nan")]
    pub wall_time_s: f64,
}

/// Reads a JSON `null` (how serde_json writes NaN and infinities) back as NaN.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// How a run ended: what its summary needs besides the samples.
#[derive(Clone, Copy, Debug)]
pub struct RunEnd<'a> {
    pub scenario: &'a str,
    pub seed: u64,
    pub n: usize,
    pub reached_goal: bool,
    pub steps: u64,
    /// Time the run covered: steps x dt offline, the flight clock's span in a flight.
    pub sim_time_s: f64,
    pub wall_time_s: f64,
}

/// Folds samples into the summary as they arrive, so a flight needs no second pass.
#[derive(Clone, Debug)]
pub struct MetricsAccumulator {
    r_a: f64,
    d: f64,
    start_window_s: f64,
    samples: u64,
    formation_error_sum: f64,
    consecutive_sum: f64,
    order_sum: f64,
    order_last: f64,
    min_pair: f64,
    min_pair_after_start: f64,
    min_clearance: f64,
    reconfiguration_max: usize,
    collisions: u64,
    /// Pairs inside r_a at the last sample, sorted.
    pairs_in_contact: Vec<(usize, usize)>,
    inside_obstacle: Vec<bool>,
    scratch_pairs: Vec<(usize, usize)>,
    scratch_positions: Vec<Vec2>,
    /// Each UAV's sightings of the polygons, for its clearance at every sample.
    sightings: Vec<Sightings>,
}

impl MetricsAccumulator {
    pub fn new(params: &Params, start_window_s: f64) -> Self {
        Self {
            r_a: params.r_a,
            d: params.d,
            start_window_s,
            samples: 0,
            formation_error_sum: 0.0,
            consecutive_sum: 0.0,
            order_sum: 0.0,
            order_last: f64::NAN,
            min_pair: f64::INFINITY,
            min_pair_after_start: f64::INFINITY,
            min_clearance: f64::INFINITY,
            reconfiguration_max: 0,
            collisions: 0,
            pairs_in_contact: Vec::new(),
            inside_obstacle: Vec::new(),
            scratch_pairs: Vec::new(),
            scratch_positions: Vec::new(),
            sightings: Vec::new(),
        }
    }

    /// Adds the sample taken at time `t` (s).
    pub fn add(&mut self, t: f64, states: &[UavState], m: &StepMetrics, world: &World) {
        self.samples += 1;
        self.formation_error_sum += m.formation_error;
        self.consecutive_sum += m.mean_consecutive_distance;
        self.order_sum += m.order;
        self.order_last = m.order;
        self.min_pair = self.min_pair.min(m.min_pair_distance);
        self.reconfiguration_max = self.reconfiguration_max.max(m.reconfiguration_active);
        let mut positions = std::mem::take(&mut self.scratch_positions);
        positions.clear();
        positions.extend(states.iter().map(|s| s.p));
        if self.inside_obstacle.len() != states.len() {
            self.inside_obstacle = vec![false; states.len()];
            self.pairs_in_contact.clear();
        }
        let after_start = t >= self.start_window_s;
        if after_start {
            self.min_pair_after_start = self.min_pair_after_start.min(m.min_pair_distance);
        }
        // A collision is counted once when it begins: a pair entering r_a, or a UAV entering an obstacle.
        // Both lists are sorted ascending, so a binary search tells old contacts from new.
        pairs_within(&positions, self.r_a, &mut self.scratch_pairs);
        if after_start {
            let prev = &self.pairs_in_contact;
            self.collisions += self
                .scratch_pairs
                .iter()
                .filter(|p| prev.binary_search(p).is_err())
                .count() as u64;
        }
        std::mem::swap(&mut self.pairs_in_contact, &mut self.scratch_pairs);
        let seen = Sightings::one_each(&mut self.sightings, positions.len());
        for (i, (p, seen)) in positions.iter().zip(seen).enumerate() {
            let clearance = world.clearance_seen(*p, Some(seen));
            self.min_clearance = self.min_clearance.min(clearance);
            let inside = clearance < 0.0;
            if inside && !self.inside_obstacle[i] && after_start {
                self.collisions += 1;
            }
            self.inside_obstacle[i] = inside;
        }
        self.scratch_positions = positions;
    }

    pub fn finish(&self, end: &RunEnd) -> Summary {
        // Without a sample there is no mean: NaN (null in the JSON), not a number from zeros.
        let k = if self.samples == 0 {
            f64::NAN
        } else {
            self.samples as f64
        };
        let mean_consecutive_distance = self.consecutive_sum / k;
        Summary {
            scenario: end.scenario.to_owned(),
            seed: end.seed,
            n: end.n,
            reached_goal: end.reached_goal,
            safe: self.samples > 0
                && self.collisions == 0
                && self.min_pair_after_start >= self.r_a
                && self.min_clearance >= 0.0,
            r_a: self.r_a,
            steps: end.steps,
            sim_time_s: end.sim_time_s,
            formation_error_mean: self.formation_error_sum / k,
            // The published statistic: 0.5 * (sum_k m_k / 4 - d) / K, with its hard-coded 4.
            table_error: 0.5 * (self.consecutive_sum / 4.0 - self.d) / k,
            min_pair_distance: self.min_pair,
            min_pair_distance_after_start: self.min_pair_after_start,
            min_obstacle_clearance: self.min_clearance,
            mean_consecutive_distance,
            order_final: self.order_last,
            order_mean: self.order_sum / k,
            collisions: self.collisions,
            reconfiguration_active_max: self.reconfiguration_max,
            wall_time_s: end.wall_time_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::v2;

    #[test]
    fn step_metrics_by_hand() {
        let params = Params::default();
        // Three UAVs in a line along x, all heading +x except one heading +y.
        let mut states = vec![
            UavState::at(v2(0.0, 0.0)),
            UavState::at(v2(1.0, 0.0)),
            UavState::at(v2(3.0, 0.0)),
        ];
        states[2].dir = proto::v2(0.0, 1.0);
        let m = StepMetrics::compute(&states, v2(10.0, 0.0), &params, 2);
        assert_eq!(m.min_pair_distance, 1.0);
        assert_eq!(m.mean_consecutive_distance, 1.5);
        // |(1,0) + (1,0) + (0,1)| / 3 = sqrt(5) / 3
        assert!((m.order - 5f64.sqrt() / 3.0).abs() < 1e-12);
        assert_eq!(m.reconfiguration_active, 2);
        // Leader is slot 1 at (1, 0), at rest: heading towards the goal (+x).
        let s = 0.8 / 2f64.sqrt();
        let e0 = (v2(0.0, 0.0) - v2(1.0 - s, s)).norm();
        let e2 = (v2(3.0, 0.0) - v2(1.0 - s, -s)).norm();
        assert!((m.formation_error - (e0 + e2) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn collisions_count_onsets_after_the_start() {
        let params = Params::default();
        let world = World::new(vec![proto::Obstacle::Circle {
            center: v2(10.0, 0.0),
            radius: 1.0,
        }]);
        let mut acc = MetricsAccumulator::new(&params, 1.0);
        let close = vec![UavState::at(v2(0.0, 0.0)), UavState::at(v2(0.1, 0.0))];
        let apart = vec![UavState::at(v2(0.0, 0.0)), UavState::at(v2(1.0, 0.0))];
        let inside = vec![UavState::at(v2(0.0, 0.0)), UavState::at(v2(10.0, 0.0))];
        let mut feed = |t: f64, s: &Vec<UavState>| {
            let m = StepMetrics::compute(s, v2(5.0, 0.0), &params, 0);
            acc.add(t, s, &m, &world);
        };
        feed(0.0, &close); // during the start: not counted
        feed(1.0, &close); // still the same contact: not a new one
        feed(1.1, &apart);
        feed(1.2, &close); // new contact
        feed(1.3, &close);
        feed(1.4, &inside); // enters the obstacle
        feed(1.5, &inside);
        let s = acc.finish(&RunEnd {
            scenario: "t",
            seed: 0,
            n: 2,
            reached_goal: true,
            steps: 6,
            sim_time_s: 0.6,
            wall_time_s: 0.0,
        });
        assert_eq!(s.collisions, 2);
        assert!((s.min_pair_distance - 0.1).abs() < 1e-12);
        assert!((s.min_pair_distance_after_start - 0.1).abs() < 1e-12);
        assert_eq!(s.min_obstacle_clearance, -1.0);
    }

    #[test]
    fn table_error_is_the_published_statistic() {
        let params = Params {
            d: 1.0,
            ..Params::default()
        };
        let mut acc = MetricsAccumulator::new(&params, 1.0);
        let states = vec![UavState::at(v2(0.0, 0.0)), UavState::at(v2(0.96, 0.0))];
        for k in 0..1000 {
            let m = StepMetrics::compute(&states, v2(5.0, 0.0), &params, 0);
            acc.add(k as f64 * 0.02, &states, &m, &World::default());
        }
        let s = acc.finish(&RunEnd {
            scenario: "t",
            seed: 0,
            n: 2,
            reached_goal: true,
            steps: 999,
            sim_time_s: 19.98,
            wall_time_s: 0.0,
        });
        // 0.5 * (1000 * 0.96 / 4 - 1) / 1000 = 0.12 - 0.0005
        assert!((s.table_error - 0.1195).abs() < 1e-12, "{}", s.table_error);
        assert!((s.mean_consecutive_distance - 0.96).abs() < 1e-12);
    }
}
