//! Collisions as a referee sees them: every vehicle sampled at one instant, a vehicle inside
//! an obstacle or two closer than r_a opening an event that lasts until the condition clears.

use proto::grid::NearPairs;
use proto::{Vec2, World, v2};
use std::time::Duration;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CollisionKind {
    /// A vehicle inside an obstacle.
    Obstacle { vehicle: usize },
    /// Two vehicles closer than r_a.
    Pair { a: usize, b: usize },
}

/// One collision, from the sample it began to the sample it ended.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CollisionEvent {
    #[serde(flatten)]
    pub kind: CollisionKind,
    /// Sim time (s) of the first colliding sample.
    pub start_s: f64,
    /// Sim time (s) of the last colliding sample (equal to start for a one-sample touch).
    pub end_s: f64,
    /// Smallest pair distance (pairs) or most negative clearance (obstacles) seen, in m.
    pub worst_m: f64,
}

/// How far (m) the monitor's candidate pairs reach beyond its pair radius: a vehicle may move
/// half of it before they are searched again (at 2 m/s, 12 checks).
const NEAR_SKIN: f64 = 0.5;

#[derive(Debug)]
pub struct Monitor {
    events: Vec<CollisionEvent>,
    /// Index into `events` of the ongoing event per pair (row-major a < b) and per vehicle.
    open_pairs: rustc_hash::FxHashMap<(usize, usize), usize>,
    open_obstacles: rustc_hash::FxHashMap<usize, usize>,
    min_pair: f64,
    min_clearance: f64,
    /// Candidate pairs, kept while the vehicles move little.
    near: Option<NearPairs>,
    /// Scratch: the positions in the plane.
    flat: Vec<Vec2>,
    /// Each vehicle's sightings of the polygons, for its clearance at every check.
    sightings: Vec<proto::Sightings>,
}

impl Default for Monitor {
    fn default() -> Self {
        Self::new()
    }
}

impl Monitor {
    pub fn new() -> Self {
        Self {
            events: Vec::new(),
            open_pairs: Default::default(),
            open_obstacles: Default::default(),
            min_pair: f64::INFINITY,
            min_clearance: f64::INFINITY,
            near: None,
            flat: Vec::new(),
            sightings: Vec::new(),
        }
    }

    pub fn events(&self) -> &[CollisionEvent] {
        &self.events
    }

    /// Smallest 3D distance between two vehicles so far (m).
    pub fn min_pair(&self) -> f64 {
        self.min_pair
    }

    /// Smallest obstacle clearance of any vehicle so far (m; negative inside).
    pub fn min_clearance(&self) -> f64 {
        self.min_clearance
    }

    /// Looks at every vehicle's formation-frame position `(x, y, height)` at time `t`.
    pub fn check(&mut self, t: Duration, pos: &[[f64; 3]], world: &World, r_a: f64) {
        let ts = t.as_secs_f64();
        let seen = proto::Sightings::one_each(&mut self.sightings, pos.len());
        for (i, (p, seen)) in pos.iter().zip(seen).enumerate() {
            let c = if world.obstacles.is_empty() {
                f64::INFINITY
            } else {
                world.clearance_seen(v2(p[0], p[1]), Some(seen))
            };
            self.min_clearance = self.min_clearance.min(c);
            let inside = world.inside_any(v2(p[0], p[1]));
            Self::track(
                &mut self.events,
                &mut self.open_obstacles,
                i,
                inside,
                CollisionKind::Obstacle { vehicle: i },
                ts,
                c.min(0.0),
            );
        }
        self.check_pairs(ts, pos, r_a);
    }

    /// Pairs closer than r_a, and the closest pair. The candidates come from a grid in the
    /// plane (a 3D distance is never below the planar one), so the cost stays near O(n).
    fn check_pairs(&mut self, ts: f64, pos: &[[f64; 3]], r_a: f64) {
        let d3 = |a: usize, b: usize| {
            ((pos[a][0] - pos[b][0]).powi(2)
                + (pos[a][1] - pos[b][1]).powi(2)
                + (pos[a][2] - pos[b][2]).powi(2))
            .sqrt()
        };
        let radius = (4.0 * r_a).max(1.0);
        self.flat.clear();
        self.flat.extend(pos.iter().map(|p| v2(p[0], p[1])));
        let near = match &mut self.near {
            Some(n) if n.radius() == radius => n,
            slot => slot.insert(NearPairs::new(radius, NEAR_SKIN)),
        };
        // A superset of the pairs within `radius`, ascending: the pairs closer than r_a and
        // the closest one below `radius` are the same as from exactly those pairs.
        let candidates = near.candidates(&self.flat);
        let mut closest = f64::INFINITY;
        let mut colliding = rustc_hash::FxHashSet::default();
        for &(a, b) in candidates {
            let d = d3(a, b);
            closest = closest.min(d);
            if d < r_a {
                colliding.insert((a, b));
                Self::track(
                    &mut self.events,
                    &mut self.open_pairs,
                    (a, b),
                    true,
                    CollisionKind::Pair { a, b },
                    ts,
                    d,
                );
            }
        }
        // Any pair outside the candidates is at least `radius` apart.
        if closest >= radius {
            for a in 0..pos.len() {
                for b in a + 1..pos.len() {
                    closest = closest.min(d3(a, b));
                }
            }
        }
        self.min_pair = self.min_pair.min(closest);
        self.open_pairs.retain(|k, _| colliding.contains(k));
    }

    fn track<K: std::hash::Hash + Eq + Copy>(
        events: &mut Vec<CollisionEvent>,
        open: &mut rustc_hash::FxHashMap<K, usize>,
        key: K,
        colliding: bool,
        kind: CollisionKind,
        ts: f64,
        worst: f64,
    ) {
        match (colliding, open.get(&key).copied()) {
            (true, Some(e)) => {
                events[e].end_s = ts;
                events[e].worst_m = events[e].worst_m.min(worst);
            }
            (true, None) => {
                tracing::warn!(?kind, t = ts, distance = worst, "collision");
                open.insert(key, events.len());
                events.push(CollisionEvent {
                    kind,
                    start_s: ts,
                    end_s: ts,
                    worst_m: worst,
                });
            }
            (false, Some(_)) => {
                open.remove(&key);
            }
            (false, None) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The grid's answer is the double loop's: the closest pair and the pairs within r_a.
    #[test]
    fn pairs_from_the_grid_match_every_pair() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let world = World::default();
        for n in [2, 10, 40, 300] {
            let mut m = Monitor::new();
            for k in 0..5 {
                let pos: Vec<[f64; 3]> = (0..n)
                    .map(|_| {
                        [
                            rng.random_range(0.0..12.0),
                            rng.random_range(0.0..12.0),
                            rng.random_range(4.0..6.0),
                        ]
                    })
                    .collect();
                m.check(Duration::from_millis(10 * k), &pos, &world, 0.3);
                let mut closest = f64::INFINITY;
                let mut open = std::collections::BTreeSet::new();
                for a in 0..n {
                    for b in a + 1..n {
                        let d = ((pos[a][0] - pos[b][0]).powi(2)
                            + (pos[a][1] - pos[b][1]).powi(2)
                            + (pos[a][2] - pos[b][2]).powi(2))
                        .sqrt();
                        closest = closest.min(d);
                        if d < 0.3 {
                            open.insert((a, b));
                        }
                    }
                }
                assert!(m.min_pair() <= closest, "n = {n}");
                let ours: std::collections::BTreeSet<_> = m.open_pairs.keys().copied().collect();
                assert_eq!(ours, open, "n = {n}, check {k}");
            }
        }
        // One check alone: the minimum is exact.
        let pos = [[0.0, 0.0, 5.0], [30.0, 0.0, 5.0], [30.0, 0.5, 5.2]];
        let mut m = Monitor::new();
        m.check(Duration::ZERO, &pos, &world, 0.3);
        assert!((m.min_pair() - (0.25f64 + 0.04).sqrt()).abs() < 1e-12);
    }
}
