//! The behaviour stack over a whole formation: which behaviours act on each UAV, their sum
//! and the speed limit. Pure: positions in, velocity commands out.

use crate::behaviour;
use crate::geom::{MIN_HEADING_SPEED, TINY, Vec2, pair_fallback, saturate};
use crate::grid::NeighbourGrid;
use crate::params::{Params, ReconfigurationRange};
use crate::vshape::{WingBearings, leader_index};
use crate::world::{Sightings, World};

/// What the controller knows of one UAV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UavState {
    pub p: Vec2,
    /// Last applied (saturated) velocity.
    pub v: Vec2,
    /// The last applied velocity that had a heading, not normalised: the behaviour stack
    /// reads a follower's heading never and the leader's from `v`, so only the outputs and
    /// the order metric need it as a unit vector ([`UavState::unit_dir`]), and no step pays
    /// a root and a division per UAV for it. Any non-zero vector along the heading will do.
    pub dir: Vec2,
}

impl Default for UavState {
    fn default() -> Self {
        Self {
            p: Vec2::zeros(),
            v: Vec2::zeros(),
            dir: Vec2::new(1.0, 0.0),
        }
    }
}

impl UavState {
    pub fn at(p: Vec2) -> Self {
        Self {
            p,
            ..Self::default()
        }
    }

    /// A UAV heading at `theta` (rad).
    pub fn with_heading(p: Vec2, v: Vec2, theta: f64) -> Self {
        Self {
            p,
            v,
            dir: crate::geom::unit_at(theta),
        }
    }

    /// Heading (rad) of the last applied velocity that had one (eq. 2).
    pub fn heading(&self) -> f64 {
        heading_along(self.dir)
    }

    /// The heading as a unit vector.
    pub fn unit_dir(&self) -> Vec2 {
        unit_along(self.dir)
    }

    /// Single-integrator step (eq. 1) with the heading of eq. 2; a UAV at rest keeps its heading.
    #[inline]
    pub fn advance(&mut self, u: Vec2, dt: f64) {
        self.p += u * dt;
        self.v = u;
        if has_heading(u) {
            self.dir = u;
        }
    }
}

/// A behaviour counts as active when its term exceeds this norm (m/s). It reproduces the
/// pattern of the paper's "number of UAVs activating reconfiguration" figure.
pub const ACTIVE_THRESHOLD: f64 = 1e-4;

/// An unguarded singular term (infinite or NaN) counts as active.
#[inline]
fn is_active(term: Vec2) -> bool {
    let n = term.norm();
    n > ACTIVE_THRESHOLD || n.is_nan()
}

/// Each behaviour's contribution to one UAV's command, before the speed limit.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Terms {
    pub formation: Vec2,
    pub goal: Vec2,
    pub obstacle: Vec2,
    pub collision: Vec2,
    pub reconfiguration: Vec2,
}

impl Terms {
    pub fn sum(&self) -> Vec2 {
        self.formation + self.goal + self.obstacle + self.collision + self.reconfiguration
    }

    /// Which behaviours are active, as a set small enough to copy into a trajectory row and
    /// spell later (on the thread that writes the rows).
    pub fn active(&self) -> ActiveSet {
        let mut bits = 0u8;
        for (k, t) in [
            self.formation,
            self.goal,
            self.obstacle,
            self.collision,
            self.reconfiguration,
        ]
        .into_iter()
        .enumerate()
        {
            if is_active(t) {
                bits |= 1 << k;
            }
        }
        ActiveSet(bits)
    }

    pub fn reconfiguration_active(&self) -> bool {
        is_active(self.reconfiguration)
    }
}

/// The active behaviours of one command ([`Terms::active`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ActiveSet(u8);

impl ActiveSet {
    /// Appends the letters of the active behaviours to `out`, in the fixed order f, g, o, c, r
    /// (e.g. "for"): into the trajectory row itself, with no string of its own per UAV and step.
    pub fn push_letters(self, out: &mut String) {
        for (k, c) in ['f', 'g', 'o', 'c', 'r'].into_iter().enumerate() {
            if self.0 & (1 << k) != 0 {
                out.push(c);
            }
        }
    }
}

/// One UAV's command: the saturated velocity and the terms that made it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Command {
    pub u: Vec2,
    pub terms: Terms,
}

/// Where the V is anchored this step: the leader's slot, position, velocity and heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FormationFrame {
    pub leader: usize,
    pub p_l: Vec2,
    pub u_l: Vec2,
    /// The leader's heading as a unit vector.
    pub heading: Vec2,
    wings: WingBearings,
}

/// The largest squared norm whose root is at most [`MIN_HEADING_SPEED`]: `|v|^2 > this`
/// exactly when `|v| > MIN_HEADING_SPEED` (the root is correctly rounded, so monotonic), and
/// the test needs no root. Checked by `heading_threshold_is_exact`.
const MAX_HEADINGLESS_NORM2: f64 = 1.000_000_000_000_000_3e-18;

/// Whether `v` is long enough to have a heading: `v.norm() > MIN_HEADING_SPEED`, exactly.
#[inline]
fn has_heading(v: Vec2) -> bool {
    v.norm_squared() > MAX_HEADINGLESS_NORM2
}

/// The unit vector along a [`UavState::dir`].
fn unit_along(dir: Vec2) -> Vec2 {
    unit_heading(dir).unwrap_or(Vec2::new(1.0, 0.0))
}

/// The heading (rad) of a [`UavState::dir`]: the angle of its unit vector, so that it does
/// not depend on the speed the direction was kept at.
pub fn heading_along(dir: Vec2) -> f64 {
    let d = unit_along(dir);
    d.y.atan2(d.x)
}

/// The unit vector along `v`, when `v` is long enough to have a heading.
#[inline]
fn unit_heading(v: Vec2) -> Option<Vec2> {
    let n = v.norm();
    (n > MIN_HEADING_SPEED).then(|| v / n)
}

impl FormationFrame {
    /// The leader's heading is that of its last applied velocity; a leader at rest points the
    /// V at the goal instead (and keeps its old heading when it sits on the goal).
    pub fn of(states: &[UavState], goal: Vec2, alpha: f64) -> Self {
        Self::with_wings(states, goal, alpha.sin_cos())
    }

    /// [`FormationFrame::of`] with `(sin, cos)` of alpha computed once by the caller.
    pub fn with_wings(states: &[UavState], goal: Vec2, alpha_sin_cos: (f64, f64)) -> Self {
        let leader = leader_index(states.len());
        let s = states[leader];
        let heading = unit_heading(s.v)
            .or_else(|| unit_heading(goal - s.p))
            .unwrap_or_else(|| s.unit_dir());
        Self {
            leader,
            p_l: s.p,
            u_l: s.v,
            heading,
            wings: WingBearings::of_direction(heading, alpha_sin_cos),
        }
    }

    /// The leader's heading (radians).
    pub fn psi_l(&self) -> f64 {
        self.heading.y.atan2(self.heading.x)
    }

    /// Desired position of slot `i` (eq. 4).
    pub fn desired(&self, i: usize, params: &Params) -> Vec2 {
        self.wings.desired(i, self.leader, self.p_l, params.d)
    }
}

/// Up to this many UAVs, neighbours come from a double loop rather than the grid.
const GRID_MIN_UAVS: usize = 32;

/// The behaviour stack with its reusable scratch space.
#[derive(Clone, Debug)]
pub struct Controller {
    params: Params,
    /// `(sin, cos)` of the wing angle alpha.
    alpha_sin_cos: (f64, f64),
    grid: NeighbourGrid,
    positions: Vec<Vec2>,
    neighbours: Vec<usize>,
    /// Each UAV's sightings of the polygons for [`Controller::commands`], by UAV index: most
    /// steps then look at a few edges of each polygon in range instead of all of them.
    sightings: Vec<Sightings>,
}

impl Controller {
    pub fn new(params: Params) -> Self {
        Self {
            grid: NeighbourGrid::new(params.r_s),
            alpha_sin_cos: params.alpha.sin_cos(),
            params,
            positions: Vec::new(),
            neighbours: Vec::new(),
            sightings: Vec::new(),
        }
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Commands for every UAV from one snapshot (the synchronous update).
    pub fn commands(
        &mut self,
        states: &[UavState],
        world: &World,
        goal: Vec2,
        out: &mut Vec<Command>,
    ) {
        out.clear();
        if states.is_empty() {
            return;
        }
        let frame = self.frame(states, goal);
        // Small formations: a double loop is cheaper than the grid and gives the same bits.
        let gated = self.params.profile.reconfiguration_range == ReconfigurationRange::Sensing
            && states.len() > GRID_MIN_UAVS;
        if gated {
            self.positions.clear();
            self.positions.extend(states.iter().map(|s| s.p));
            self.grid.rebuild(&self.positions);
        }
        let mut nb = std::mem::take(&mut self.neighbours);
        let mut seen = std::mem::take(&mut self.sightings);
        for (i, seen) in Sightings::one_each(&mut seen, states.len())
            .iter_mut()
            .enumerate()
            .take(states.len())
        {
            if gated {
                self.grid.neighbours(
                    &self.positions,
                    i,
                    self.params.r_s,
                    self.params.profile.gate,
                    &mut nb,
                );
                let rule = self.params.profile.wing_rule;
                let same = |j: &usize| rule.same_wing(i, *j, frame.leader);
                out.push(self.command_from(
                    i,
                    states,
                    &frame,
                    (world, Some(seen)),
                    goal,
                    (
                        nb.iter().copied().filter(same),
                        nb.iter().copied().filter(|j| !same(j)),
                    ),
                ));
            } else {
                out.push(self.command_in(i, states, &frame, world, goal, Some(seen)));
            }
        }
        self.neighbours = nb;
        self.sightings = seen;
    }

    /// Command for UAV `i` alone, looking at every other UAV: for the sequential update, where
    /// positions change between UAVs and a grid would go stale.
    pub fn command(&self, i: usize, states: &[UavState], world: &World, goal: Vec2) -> Command {
        self.command_in(i, states, &self.frame(states, goal), world, goal, None)
    }

    /// Where the V is anchored for these states (the leader's state and the goal alone).
    pub fn frame(&self, states: &[UavState], goal: Vec2) -> FormationFrame {
        FormationFrame::with_wings(states, goal, self.alpha_sin_cos)
    }

    /// [`Controller::command`] in a frame the caller keeps: the sequential update needs a new
    /// one only after the leader moves. With `seen`, UAV `i`'s sightings of the polygons,
    /// which the caller keeps from one step to the next (the same bits, fewer edges looked at).
    pub fn command_in(
        &self,
        i: usize,
        states: &[UavState],
        frame: &FormationFrame,
        world: &World,
        goal: Vec2,
        seen: Option<&mut Sightings>,
    ) -> Command {
        let (same, cross) = self
            .params
            .profile
            .wing_rule
            .wings_of(i, frame.leader, states.len());
        self.command_from(
            i,
            states,
            frame,
            (world, seen),
            goal,
            (same.filter(move |&j| j != i), cross),
        )
    }

    /// Command for UAV `i` given the candidate UAVs it may interact with, those of its wing
    /// and the others (`WingRule::same_wing`), each in ascending order. Range gates are
    /// applied here, so passing every UAV is always correct. The world comes with UAV `i`'s
    /// sightings of it, if kept.
    fn command_from(
        &self,
        i: usize,
        states: &[UavState],
        frame: &FormationFrame,
        (world, seen): (&World, Option<&mut Sightings>),
        goal: Vec2,
        (same_wing, cross_wing): (impl Iterator<Item = usize>, impl Iterator<Item = usize>),
    ) -> Command {
        let p = &self.params;
        let prof = &p.profile;
        let g = &p.gains;
        let guard = prof.guard();
        let p_i = states[i].p;
        let mut t = Terms::default();

        if i == frame.leader {
            t.goal = behaviour::goal(p_i, goal, g.k_g, prof.goal_speed_limit, prof.goal_deadband);
        } else {
            t.formation = behaviour::formation(p_i, frame.desired(i, p), frame.u_l, g.k_f);
        }

        // Same-wing pairs first, then cross-wing ones: each sum takes its terms in candidate
        // order as one loop over both would, and the loop of reconfiguration terms has no
        // call to `exp` (which clobbers every vector register) to keep its sum out of them.
        let gated = prof.reconfiguration_range == ReconfigurationRange::Sensing;
        // Only coincident UAVs need the fallback direction (and its trigonometry).
        let fallback = |j: usize, dist: f64| {
            if dist > TINY {
                Vec2::zeros()
            } else {
                pair_fallback(i, j)
            }
        };
        for j in same_wing {
            let p_ij = p_i - states[j].p;
            let dist = p_ij.norm();
            if !gated || prof.gate.admits(dist, p.r_s) {
                let d_ij = p.d * i.abs_diff(j) as f64;
                t.reconfiguration += behaviour::reconfiguration(
                    p_ij,
                    fallback(j, dist),
                    d_ij,
                    p.r_a,
                    g.k_r,
                    g.beta_r,
                    guard,
                );
            }
        }
        for j in cross_wing {
            let p_ij = p_i - states[j].p;
            let dist = p_ij.norm();
            if prof.gate.admits(dist, p.r_s) {
                t.collision += behaviour::collision(
                    p_ij,
                    dist,
                    fallback(j, dist),
                    p.r_a,
                    g.k_c,
                    g.beta_c,
                    guard,
                );
            }
        }

        let k_o = g.k_o * prof.obstacle_gain_factor;
        world.for_each_sensed(p_i, p.r_s, prof.gate, seen, |b| {
            t.obstacle += behaviour::obstacle(b, k_o, p.r_s, prof.gate, guard);
        });

        Command {
            u: saturate(t.sum(), p.v_max),
            terms: t,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::v2;
    use crate::params::Profile;
    use crate::world::narrow_passage;

    use crate::vshape::desired_position;

    fn formed_v(n: usize, params: &Params, p_l: Vec2) -> Vec<UavState> {
        let l = leader_index(n);
        (0..n)
            .map(|i| {
                let mut s = UavState::at(desired_position(i, l, p_l, 0.0, params.d, params.alpha));
                s.v = v2(1.0, 0.0);
                s
            })
            .collect()
    }

    #[test]
    fn formed_v_in_open_space_moves_as_one() {
        let params = Params::default();
        let states = formed_v(5, &params, v2(0.0, 0.0));
        let mut c = Controller::new(params);
        let mut out = Vec::new();
        c.commands(&states, &World::default(), v2(100.0, 0.0), &mut out);
        // Followers on their slots: formation term is exactly the leader's velocity.
        for (i, cmd) in out.iter().enumerate() {
            if i != 2 {
                assert!((cmd.terms.formation - v2(1.0, 0.0)).norm() < 1e-12, "{i}");
                // At the desired spacing, same-wing reconfiguration is negligible.
                assert!(!cmd.terms.reconfiguration_active(), "{i}: {:?}", cmd.terms);
            }
        }
        // Leader: goal term clipped to the default cruise limit, 1.5 m/s.
        assert!((out[2].u - v2(1.5, 0.0)).norm() < 1e-9);
        assert_eq!(out[2].terms.formation, Vec2::zeros());
    }

    #[test]
    fn grid_and_brute_force_commands_are_identical() {
        let params = Params::default();
        let states: Vec<UavState> = (0..40)
            .map(|k| {
                UavState::at(v2(
                    (k as f64 * 0.37).sin() * 4.0,
                    (k as f64 * 0.73).cos() * 3.0 + 3.5,
                ))
            })
            .collect();
        let world = World::new(narrow_passage(0.7));
        let goal = v2(22.0, 3.5);
        let mut c = Controller::new(params);
        let mut out = Vec::new();
        c.commands(&states, &world, goal, &mut out);
        for (i, cmd) in out.iter().enumerate() {
            assert_eq!(*cmd, c.command(i, &states, &world, goal), "uav {i}");
        }
    }

    #[test]
    fn heading_threshold_is_exact() {
        let t = MAX_HEADINGLESS_NORM2;
        assert!(t.sqrt() <= MIN_HEADING_SPEED);
        assert!(f64::from_bits(t.to_bits() + 1).sqrt() > MIN_HEADING_SPEED);
        // Around the threshold, the test without a root agrees with the norm.
        for k in -1000i64..1000 {
            let x = f64::from_bits((MIN_HEADING_SPEED.to_bits() as i64 + k) as u64);
            for v in [
                v2(x, 0.0),
                v2(0.0, -x),
                v2(x * 0.6, x * 0.8),
                v2(x, x * 1e-5),
            ] {
                assert_eq!(has_heading(v), v.norm() > MIN_HEADING_SPEED, "{v:?}");
            }
        }
    }

    #[test]
    fn advance_keeps_the_heading_at_rest() {
        let mut s = UavState::at(v2(0.0, 0.0));
        s.advance(v2(0.0, 2.0), 0.02);
        s.advance(v2(1e-10, 0.0), 0.02);
        assert_eq!(s.unit_dir(), v2(0.0, 1.0));
        assert!((s.heading() - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        s.advance(v2(-3.0, 0.0), 0.02);
        assert_eq!(s.unit_dir(), v2(-1.0, 0.0));
    }

    #[test]
    fn leader_at_rest_points_at_goal() {
        let states = vec![UavState::at(v2(0.0, 0.0)), UavState::at(v2(1.0, 1.0))];
        let f = FormationFrame::of(&states, v2(0.0, 5.0), 0.5);
        assert_eq!(f.leader, 0);
        assert!((f.psi_l() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn reference_profile_leader_sees_right_wing_as_cross_wing() {
        let params = Params {
            profile: Profile::reference(),
            ..Params::default()
        };
        let mut states = formed_v(5, &params, v2(0.0, 3.5));
        // Push UAV 3 (right wing) close to the leader: the leader feels a collision term.
        states[3].p = v2(-0.2, 3.0);
        let c = Controller::new(params);
        let cmd = c.command(2, &states, &World::default(), v2(22.0, 3.5));
        assert!(cmd.terms.collision.norm() > 0.0);
        let sym = Controller::new(Params::default());
        let cmd = sym.command(2, &states, &World::default(), v2(22.0, 3.5));
        assert_eq!(cmd.terms.collision, Vec2::zeros());
        assert!(cmd.terms.reconfiguration.norm() > 0.0);
    }
}
