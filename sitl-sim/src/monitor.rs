//! Collisions as a referee sees them: every vehicle sampled at one instant, a vehicle inside
//! an obstacle or two closer than r_a opening an event that lasts until the condition clears.

use proto::{World, v2};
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

#[derive(Debug)]
pub struct Monitor {
    events: Vec<CollisionEvent>,
    /// Index into `events` of the ongoing event per pair (row-major a < b) and per vehicle.
    open_pairs: rustc_hash::FxHashMap<(usize, usize), usize>,
    open_obstacles: rustc_hash::FxHashMap<usize, usize>,
    min_pair: f64,
    min_clearance: f64,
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
        for (i, p) in pos.iter().enumerate() {
            let c = if world.obstacles.is_empty() {
                f64::INFINITY
            } else {
                world.clearance(v2(p[0], p[1]))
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
        for a in 0..pos.len() {
            for b in a + 1..pos.len() {
                let d = ((pos[a][0] - pos[b][0]).powi(2)
                    + (pos[a][1] - pos[b][1]).powi(2)
                    + (pos[a][2] - pos[b][2]).powi(2))
                .sqrt();
                self.min_pair = self.min_pair.min(d);
                Self::track(
                    &mut self.events,
                    &mut self.open_pairs,
                    (a, b),
                    d < r_a,
                    CollisionKind::Pair { a, b },
                    ts,
                    d,
                );
            }
        }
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
