//! A safety filter after the behaviour stack: each command is changed as little as it takes so
//! that no pair closes below `r_a + margin`, and no UAV closes on an obstacle below
//! `clearance`, faster than the gap can absorb.
//!
//! The paper's collision and reconfiguration terms are only repulsive near r_a, and with many
//! UAVs in a narrow space the sum of attractive terms wins: offline, 50 UAVs through the
//! narrow passage come to 0.25 m with 171 contacts. The filter is a discrete barrier: for a pair
//! at distance `d` along the unit vector `n` from j to i, the separation rate
//! `n . (u_i - u_j)` may not fall below `-(d - r_safe) / tau`; a UAV at clearance `c` from an
//! obstacle (outward normal `n`) may not approach faster than `(c - clearance) / tau`. A
//! violated pair constraint is split evenly between the two, an obstacle one is the UAV's own;
//! a few sweeps over all constraints settle them (Gauss-Seidel), then the speed limit applies.
//! Inactive constraints change nothing, so a formation that keeps its distances flies exactly
//! the paper's commands.

use crate::geom::{TINY, Vec2, pair_fallback, saturate};
use crate::grid::NearPairs;
use crate::world::{Gate, Sightings, World};

/// Sweeps over all constraints per step, at most; they stop once none is violated.
const SWEEPS: usize = 24;
/// The candidate pairs are those within the range plus this (m) when they were listed: at
/// 2 m/s no UAV moves half of it in less than a dozen 20 ms steps.
const NEAR_SKIN: f64 = 1.0;
/// A constraint violated by less than this (m/s) counts as met.
const SLACK: f64 = 1e-6;
/// `Safety::skip_slack` unless set (m/s). It changes no command, only the work: of 0.1 to
/// 0.8 m/s, 0.5 took the fewest instructions for the filter of a 250-vehicle flight (13 %
/// fewer than 0.2) and of a 100-vehicle one through the narrow passage (6 % fewer), and as
/// many offline.
const SKIP_SLACK: f64 = 0.5;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyFilter {
    /// Distance kept between two UAVs (m): r_a plus the profile's margin.
    pub r_safe: f64,
    /// Obstacle clearance kept (m).
    pub clearance: f64,
    /// Time in which a gap may be closed (s).
    pub tau: f64,
    pub v_max: f64,
}

impl SafetyFilter {
    /// The least separation rate (m/s) allowed at a gap `gap` from one to be kept at `kept`:
    /// what closes it no faster than in the time constant.
    fn least_rate(&self, gap: f64, kept: f64) -> f64 {
        -(gap - kept) / self.tau
    }
}

/// The filter with its scratch space.
#[derive(Clone, Debug)]
pub struct Safety {
    pub filter: SafetyFilter,
    /// The candidate pairs, kept across steps while the UAVs move little: a grid and a sort
    /// of every pair within the range at every step were most of a 250-vehicle flight's time.
    near: Option<NearPairs>,
    /// Each candidate pair's constraint: the positions hold during a step's sweeps, so each
    /// pair's direction and least separation rate (a root and two divisions) are found once,
    /// not at every sweep. With a flight's 2.5 s time constant a pair 10 m apart can be
    /// constrained, and 250 vehicles have tens of thousands of candidate pairs.
    constraints: Vec<PairConstraint>,
    /// Each UAV's sightings of the polygons: every sweep, and the next step, look from nearly
    /// the same place.
    sightings: Vec<Sightings>,
    sweeps: Sweeps,
    /// A constraint further than this (m/s) from its bound at a sweep over all of them is
    /// left out of the sweeps after, until some command has moved half of it: at n = 250
    /// most of a step's ten thousand constraints are far from their bounds, and a step takes
    /// a dozen sweeps or more. Whatever it is, the commands come out bit for bit the same.
    pub skip_slack: f64,
}

impl Safety {
    pub fn new(filter: SafetyFilter) -> Self {
        Self {
            filter,
            near: None,
            constraints: Vec::new(),
            sightings: Vec::new(),
            sweeps: Sweeps::default(),
            skip_slack: SKIP_SLACK,
        }
    }

    /// Beyond this distance a pair constraint cannot be active (speeds are at most v_max).
    fn pair_range(&self) -> f64 {
        self.filter.r_safe + 2.0 * self.filter.v_max * self.filter.tau
    }

    fn obstacle_range(&self) -> f64 {
        self.filter.clearance + self.filter.v_max * self.filter.tau
    }

    /// Filters every UAV's command `u[i]` for UAVs at `p[i]` moving at the same time.
    pub fn apply(&mut self, p: &[Vec2], u: &mut [Vec2], world: &World) {
        let f = self.filter;
        let clear = self.obstacle_range();
        let range = self.pair_range();
        let near = match &mut self.near {
            Some(near) if near.radius() == range => near,
            slot => slot.insert(NearPairs::new(range, NEAR_SKIN)),
        };
        // The pairs within the range, in ascending order: those `pairs_within` would give,
        // by the same distance.
        self.constraints.clear();
        for &(i, j) in near.candidates(p) {
            let diff = p[i] - p[j];
            let d = diff.norm();
            // The skin's pairs beyond the range need no direction.
            if d < range {
                self.constraints.push(PairConstraint {
                    i: i as u32,
                    j: j as u32,
                    n: direction(diff, d, i, j),
                    min: f.least_rate(d, f.r_safe),
                });
            }
        }
        let seen = Sightings::one_each(&mut self.sightings, p.len());
        let s = &mut self.sweeps;
        s.start(u.len());
        // The first sweep goes over every constraint, and so does any after the commands
        // have moved too far for those it left out to be sure of holding.
        let mut full = true;
        let mut sweeps = 0;
        while sweeps < SWEEPS {
            if !full {
                s.save(u);
            }
            let violated = if full {
                s.sweep_all(&self.constraints, self.skip_slack, u)
            } else {
                s.sweep_near(u)
            };
            let violated = s.keep_clear(f, clear, p, u, world, seen) | violated;
            let moved = 2.0 * s.drift.iter().fold(0.0_f64, |m, &d| m.max(d));
            if !full && moved >= self.skip_slack {
                // A constraint left out may have been crossed: this sweep again, over all.
                s.restore(u);
                s.redone += 1;
                full = true;
                continue;
            }
            sweeps += 1;
            if !violated {
                break;
            }
            full = moved >= self.skip_slack;
        }
        for ui in u.iter_mut() {
            *ui = saturate(*ui, f.v_max);
        }
    }

    /// Filters UAV `i`'s command alone, the others taken as standing at `p` (the sequential
    /// update, where the others have moved already or move later).
    pub fn apply_one(&mut self, i: usize, p: &[Vec2], mut u: Vec2, world: &World) -> Vec2 {
        let f = self.filter;
        let range = self.pair_range();
        let clear = self.obstacle_range();
        let seen = &mut Sightings::one_each(&mut self.sightings, p.len())[i];
        for _ in 0..SWEEPS {
            for j in 0..p.len() {
                let diff = p[i] - p[j];
                let d = diff.norm();
                if j == i || d >= range {
                    continue;
                }
                let n = direction(diff, d, i, j);
                let min = f.least_rate(d, f.r_safe);
                let s = n.dot(&u);
                if s < min {
                    u += n * (min - s);
                }
            }
            u = keep_clear(f, clear, p[i], u, world, seen);
        }
        saturate(u, f.v_max)
    }
}

/// UAVs `i` and `j` may not close along `n` (from j to i) faster than `-min`.
#[derive(Clone, Copy, Debug)]
struct PairConstraint {
    i: u32,
    j: u32,
    n: Vec2,
    min: f64,
}

/// The sweeps' scratch space, and what lets a sweep leave out constraints and UAVs that
/// cannot change anything: a constraint `slack` m/s from its bound can only be crossed once
/// its two commands have moved `slack` between them, and an obstacle check that left a
/// command unchanged leaves it unchanged again.
#[derive(Clone, Debug, Default)]
struct Sweeps {
    /// How far each command has moved (m/s, summed over its changes) since the last sweep
    /// over all constraints began.
    drift: Vec<f64>,
    /// Whether the obstacles left each command as it is, and it has not changed since.
    settled: Vec<bool>,
    /// The constraints within the skip slack of their bounds at the last sweep over all.
    near: Vec<PairConstraint>,
    /// The commands, and which were settled, before a sweep over `near` alone, to sweep
    /// again over all if that one turns out to have moved too far.
    saved: Vec<Vec2>,
    saved_settled: Vec<bool>,
    /// Sweeps over `near` that were redone over all.
    redone: u64,
}

impl Sweeps {
    fn start(&mut self, n: usize) {
        self.drift.clear();
        self.drift.resize(n, 0.0);
        self.settled.clear();
        self.settled.resize(n, false);
    }

    fn save(&mut self, u: &[Vec2]) {
        self.saved.clear();
        self.saved.extend_from_slice(u);
        self.saved_settled.clone_from(&self.settled);
    }

    fn restore(&mut self, u: &mut [Vec2]) {
        u.copy_from_slice(&self.saved);
        self.settled.clone_from(&self.saved_settled);
    }

    /// Settles every constraint in turn, keeping those within `skip` of their bounds in
    /// `near`; whether any was violated.
    fn sweep_all(&mut self, all: &[PairConstraint], skip: f64, u: &mut [Vec2]) -> bool {
        self.drift.fill(0.0);
        // Borrowed apart, so that the stores through `u` and the slices do not make the
        // compiler reload `near`'s length and pointer for every constraint.
        let (drift, settled, near) = (&mut self.drift[..], &mut self.settled[..], &mut self.near);
        near.clear();
        let mut violated = false;
        for c in all {
            let slack = settle(c, u, drift, settled);
            violated |= slack == 0.0;
            if slack < skip {
                near.push(*c);
            }
        }
        violated
    }

    fn sweep_near(&mut self, u: &mut [Vec2]) -> bool {
        let (drift, settled) = (&mut self.drift[..], &mut self.settled[..]);
        let mut violated = false;
        for c in &self.near {
            violated |= settle(c, u, drift, settled) == 0.0;
        }
        violated
    }

    /// Keeps every UAV that is not settled clear of the obstacles; whether any moved.
    fn keep_clear(
        &mut self,
        f: SafetyFilter,
        range: f64,
        p: &[Vec2],
        u: &mut [Vec2],
        world: &World,
        seen: &mut [Sightings],
    ) -> bool {
        let mut moved = false;
        for (i, ui) in u.iter_mut().enumerate() {
            if self.settled[i] {
                continue;
            }
            let before = *ui;
            *ui = keep_clear(f, range, p[i], before, world, &mut seen[i]);
            if *ui != before {
                moved = true;
                self.drift[i] += (*ui - before).norm();
            } else {
                self.settled[i] = true;
            }
        }
        moved
    }
}

/// Meets constraint `c` if it is violated (then 0), else how far it is from its bound; a
/// correction moves both commands, which `drift` counts and `settled` forgets.
#[inline]
fn settle(c: &PairConstraint, u: &mut [Vec2], drift: &mut [f64], settled: &mut [bool]) -> f64 {
    let (i, j) = (c.i as usize, c.j as usize);
    let s = c.n.dot(&(u[i] - u[j]));
    if s < c.min - SLACK {
        let k = 0.5 * (c.min - s);
        let half = c.n * k;
        u[i] += half;
        u[j] -= half;
        drift[i] += k;
        drift[j] += k;
        settled[i] = false;
        settled[j] = false;
        0.0
    } else {
        // Never 0: met constraints are told from corrected ones.
        (s - c.min).max(f64::MIN_POSITIVE)
    }
}

/// `u` with every obstacle within `range` of `p` kept at the filter's clearance.
fn keep_clear(
    f: SafetyFilter,
    range: f64,
    p: Vec2,
    mut u: Vec2,
    world: &World,
    seen: &mut Sightings,
) -> Vec2 {
    world.for_each_sensed(p, range, Gate::Strict, Some(seen), |b| {
        let n = b.outward();
        let min = f.least_rate(b.signed_distance(), f.clearance);
        let s = n.dot(&u);
        if s < min {
            u += n * (min - s);
        }
    });
    u
}

/// Unit vector from UAV j to UAV i along `diff = p_i - p_j` of norm `d` (a fixed direction
/// when they coincide).
fn direction(diff: Vec2, d: f64, i: usize, j: usize) -> Vec2 {
    if d > TINY {
        diff / d
    } else {
        pair_fallback(i, j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::v2;
    use crate::world::narrow_passage;

    fn filter() -> Safety {
        Safety::new(SafetyFilter {
            r_safe: 0.35,
            clearance: 0.1,
            tau: 0.25,
            v_max: 2.0,
        })
    }

    #[test]
    fn far_apart_commands_pass_unchanged() {
        let mut s = filter();
        let p = [v2(0.0, 0.0), v2(5.0, 0.0)];
        let mut u = [v2(1.0, 0.2), v2(-1.0, 0.3)];
        let before = u;
        s.apply(&p, &mut u, &World::default());
        assert_eq!(u, before);
    }

    #[test]
    fn a_head_on_pair_stops_closing_at_the_barrier() {
        let mut s = filter();
        let p = [v2(0.0, 0.0), v2(0.45, 0.0)];
        let mut u = [v2(2.0, 0.0), v2(-2.0, 0.0)];
        s.apply(&p, &mut u, &World::default());
        // At 0.45 m they may close at (0.45 - 0.35) / 0.25 = 0.4 m/s, shared.
        let closing = u[0].x - u[1].x;
        assert!((closing - 0.4).abs() < 1e-9, "{u:?}");
        assert!((u[0].x - 0.2).abs() < 1e-9 && (u[1].x + 0.2).abs() < 1e-9);
        // Inside the barrier they separate.
        let p = [v2(0.0, 0.0), v2(0.25, 0.0)];
        let mut u = [Vec2::zeros(); 2];
        s.apply(&p, &mut u, &World::default());
        assert!(u[1].x - u[0].x > 0.0, "{u:?}");
    }

    #[test]
    fn no_pair_ever_closes_below_the_barrier_in_a_crowd() {
        // Forty UAVs all driven at one point: integrated at 20 ms, no pair gets below r_safe
        // (less what one step of the v_max clip can take).
        let mut s = filter();
        let mut p: Vec<Vec2> = (0..40)
            .map(|k| v2((k % 8) as f64 * 0.6, (k / 8) as f64 * 0.6))
            .collect();
        let w = World::default();
        let target = v2(2.0, 1.2);
        let mut worst = f64::INFINITY;
        for _ in 0..400 {
            let mut u: Vec<Vec2> = p
                .iter()
                .map(|q| saturate((target - q) * 2.0, 2.0))
                .collect();
            s.apply(&p, &mut u, &w);
            for (q, v) in p.iter_mut().zip(&u) {
                *q += v * 0.02;
            }
            for i in 0..p.len() {
                for j in i + 1..p.len() {
                    worst = worst.min((p[i] - p[j]).norm());
                }
            }
        }
        assert!(worst > 0.3, "closest pair {worst}");
    }

    #[test]
    fn a_uav_flying_at_a_wall_stops_short_of_it() {
        let mut s = filter();
        let w = World::new(narrow_passage(0.7));
        // In the corridor (y from 3.15 to 3.85), flying straight at the lower wall.
        let mut p = v2(12.0, 3.5);
        for _ in 0..200 {
            let u = s.apply_one(0, &[p], v2(0.5, -2.0), &w);
            p += u * 0.02;
        }
        let c = w.clearance(p);
        assert!(c > 0.09, "clearance {c}");
        assert!(p.x > 13.0, "still moving along the corridor: {p:?}");
    }

    /// A command's exact bits, to compare filters that must agree bit for bit.
    fn bits(v: &Vec2) -> (u64, u64) {
        (v.x.to_bits(), v.y.to_bits())
    }

    /// A filter kept across steps, whose candidate pairs are listed only now and then, gives
    /// bit for bit what a filter that lists them afresh at every step gives: 150 UAVs
    /// crowding a 12 m square at full speed, with a flight's 2.5 s time constant (pairs 10 m
    /// apart constrained), for 60 steps.
    #[test]
    fn kept_candidates_filter_as_fresh_ones_do() {
        let f = SafetyFilter {
            tau: 2.5,
            ..filter().filter
        };
        let mut kept = Safety::new(f);
        let mut p: Vec<Vec2> = (0..150)
            .map(|k| {
                let t = k as f64;
                v2(6.0 * (0.37 * t).sin(), 6.0 * (0.73 * t).cos())
            })
            .collect();
        for step in 0..60 {
            let mut u: Vec<Vec2> = p
                .iter()
                .enumerate()
                .map(|(k, &q)| {
                    let to = v2((k as f64 + step as f64).sin(), (k as f64 * 1.3).cos()) - q * 0.3;
                    saturate(to * 4.0, f.v_max)
                })
                .collect();
            let mut fresh = u.clone();
            kept.apply(&p, &mut u, &World::default());
            Safety::new(f).apply(&p, &mut fresh, &World::default());
            for (a, b) in u.iter().zip(&fresh) {
                assert_eq!(bits(a), bits(b));
            }
            for (q, v) in p.iter_mut().zip(&u) {
                *q += v * 0.02;
            }
        }
        assert!(kept.near.as_ref().unwrap().builds() < 20);
    }

    /// Leaving constraints out of the sweeps changes nothing: with no skipping (every sweep
    /// over all, the plain Gauss-Seidel), the default, a slack so small that sweeps are
    /// often redone, and none left out, two crowds of 60 UAVs flying head-on into each other
    /// in the narrow passage's funnel come out bit for bit the same for 100 steps, at the
    /// offline and the flights' time constants.
    #[test]
    fn constraints_left_out_change_no_command() {
        let w = World::new(narrow_passage(0.7));
        for tau in [0.25, 2.5] {
            let f = SafetyFilter {
                tau,
                ..filter().filter
            };
            let mut filters: Vec<Safety> = [0.0, SKIP_SLACK, 0.01, 1.0, f64::INFINITY]
                .into_iter()
                .map(|skip| Safety {
                    skip_slack: skip,
                    ..Safety::new(f)
                })
                .collect();
            let mut p: Vec<Vec2> = (0..120)
                .map(|k| {
                    let side = if k < 60 { -1.0 } else { 1.0 };
                    let m = k % 60;
                    v2(side * (1.0 + 0.45 * (m % 6) as f64), 0.45 * (m / 6) as f64)
                })
                .collect();
            let mut changed = 0;
            for step in 0..100 {
                let u0: Vec<Vec2> = p
                    .iter()
                    .enumerate()
                    .map(|(k, &q)| {
                        let to = if k < 60 { v2(6.0, 2.0) } else { v2(-6.0, 2.0) };
                        let wobble = v2((k as f64 + step as f64).sin(), (k as f64 * 1.3).cos());
                        saturate((to - q) * 2.0 + wobble * 0.5, f.v_max)
                    })
                    .collect();
                let outs: Vec<Vec<Vec2>> = filters
                    .iter_mut()
                    .map(|s| {
                        let mut u = u0.clone();
                        s.apply(&p, &mut u, &w);
                        u
                    })
                    .collect();
                for o in &outs[1..] {
                    let differ = o.iter().zip(&outs[0]).position(|(a, b)| bits(a) != bits(b));
                    assert_eq!(differ, None, "tau {tau}, step {step}: first UAV to differ");
                }
                changed += outs[0].iter().zip(&u0).filter(|(a, b)| a != b).count();
                for (q, v) in p.iter_mut().zip(&outs[0]) {
                    *q += v * 0.02;
                }
            }
            // The filter had work to do, and sweeps left constraints out and were redone.
            assert!(changed > 1000, "{changed} commands changed");
            assert!(filters[3].sweeps.redone > 0);
        }
    }
}
