//! V-shape geometry (eqs. 3-4 of the paper) and which UAVs share a wing.

use crate::geom::{Vec2, unit_at};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Slot of the leader among `n` UAVs, 0-based: the paper's l = ceil(n/2), 1-based.
///
/// Works for even `n` too (the published code's (n+1)/2 only works for odd `n`): with n = 4 the
/// leader is slot 1, one UAV on the left wing and two on the right.
#[inline]
pub fn leader_index(n: usize) -> usize {
    n.div_ceil(2).saturating_sub(1)
}

/// Desired position of slot `i` (eq. 4): `d |l - i|` from the leader along the bearing
/// `psi_l + alpha` for the left wing (`i < l`), `psi_l - alpha` for the right wing.
#[inline]
pub fn desired_position(
    i: usize,
    leader: usize,
    p_l: Vec2,
    psi_l: f64,
    d: f64,
    alpha: f64,
) -> Vec2 {
    WingBearings::new(psi_l, alpha).desired(i, leader, p_l, d)
}

/// The two wing bearings of a V as unit vectors, so a whole formation's slots cost two
/// `sin_cos` per step instead of one per UAV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WingBearings {
    /// psi_l + alpha, for slots left of the leader (i < l).
    pub left: Vec2,
    /// psi_l - alpha, for slots right of the leader (i > l).
    pub right: Vec2,
}

impl WingBearings {
    pub fn new(psi_l: f64, alpha: f64) -> Self {
        Self {
            left: unit_at(psi_l + alpha),
            right: unit_at(psi_l - alpha),
        }
    }

    /// The same bearings from the leader's heading as a unit vector and `(sin, cos)` of alpha:
    /// two rotations instead of an `atan2` and two `sin_cos` (a third of a small formation's
    /// step went to those).
    #[inline]
    pub fn of_direction(h: Vec2, (sa, ca): (f64, f64)) -> Self {
        Self {
            left: Vec2::new(h.x * ca - h.y * sa, h.y * ca + h.x * sa),
            right: Vec2::new(h.x * ca + h.y * sa, h.y * ca - h.x * sa),
        }
    }

    /// Desired position of slot `i` for a leader at `p_l` (eq. 4).
    #[inline]
    pub fn desired(&self, i: usize, leader: usize, p_l: Vec2, d: f64) -> Vec2 {
        let dir = if i < leader { self.left } else { self.right };
        if i == leader {
            p_l
        } else {
            p_l + dir * (d * i.abs_diff(leader) as f64)
        }
    }
}

/// Which pairs count as "the same wing", and so get the reconfiguration term instead of the
/// collision term.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WingRule {
    /// The leader belongs to both wings: every pair involving the leader is same-wing.
    #[default]
    Symmetric,
    /// The published code's rule: (i <= l and j <= l) or (i > l and j >= l). Followers treat
    /// the leader as same-wing, but the leader treats only the left wing so.
    Reference,
}

impl WingRule {
    #[inline]
    pub fn same_wing(self, i: usize, j: usize, leader: usize) -> bool {
        match self {
            WingRule::Symmetric => i == leader || j == leader || (i < leader) == (j < leader),
            WingRule::Reference => (i <= leader && j <= leader) || (i > leader && j >= leader),
        }
    }

    /// The slots `j` of a formation of `n` with `same_wing(i, j, leader)` (`i` itself among
    /// them), and the others: under either rule both are runs of consecutive slots, so a
    /// UAV's neighbours split by wing without asking the rule of each.
    #[inline]
    pub fn wings_of(self, i: usize, leader: usize, n: usize) -> (Range<usize>, Range<usize>) {
        let (l, past_l) = (leader.min(n), (leader + 1).min(n));
        match self {
            WingRule::Symmetric if i == leader => (0..n, n..n),
            _ if i <= leader => (0..past_l, past_l..n),
            _ => (l..n, 0..l),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::v2;
    use std::f64::consts::PI;

    #[test]
    fn wings_are_the_runs_the_rule_gives() {
        for rule in [WingRule::Symmetric, WingRule::Reference] {
            for n in 1..12 {
                let leader = leader_index(n);
                for i in 0..n {
                    let (same, cross) = rule.wings_of(i, leader, n);
                    for j in 0..n {
                        let want = rule.same_wing(i, j, leader);
                        assert_eq!(same.contains(&j), want, "{rule:?} n {n} i {i} j {j}");
                        assert_eq!(cross.contains(&j), !want, "{rule:?} n {n} i {i} j {j}");
                    }
                }
            }
        }
    }

    #[test]
    fn leader_is_ceil_half() {
        assert_eq!(leader_index(2), 0);
        assert_eq!(leader_index(3), 1);
        assert_eq!(leader_index(4), 1);
        assert_eq!(leader_index(5), 2);
        assert_eq!(leader_index(6), 2);
    }

    #[test]
    fn desired_positions_trail_behind_the_leader() {
        // n = 5, heading +x, d = 0.8, alpha = 3 pi / 4.
        let p_l = v2(1.0, 2.0);
        let a = 3.0 * PI / 4.0;
        let s = 0.8 / 2f64.sqrt();
        let p0 = desired_position(0, 2, p_l, 0.0, 0.8, a);
        let p1 = desired_position(1, 2, p_l, 0.0, 0.8, a);
        let p3 = desired_position(3, 2, p_l, 0.0, 0.8, a);
        let p4 = desired_position(4, 2, p_l, 0.0, 0.8, a);
        assert!((p1 - v2(1.0 - s, 2.0 + s)).norm() < 1e-12);
        assert!((p0 - v2(1.0 - 2.0 * s, 2.0 + 2.0 * s)).norm() < 1e-12);
        assert!((p3 - v2(1.0 - s, 2.0 - s)).norm() < 1e-12);
        assert!((p4 - v2(1.0 - 2.0 * s, 2.0 - 2.0 * s)).norm() < 1e-12);
        assert_eq!(desired_position(2, 2, p_l, 0.3, 0.8, a), p_l);
        // Heading +y rotates the V: the left wing moves to -x.
        let q1 = desired_position(1, 2, v2(0.0, 0.0), PI / 2.0, 0.8, a);
        assert!((q1 - v2(-s, -s)).norm() < 1e-12);
    }

    #[test]
    fn wing_rules() {
        let l = 2;
        let sym = WingRule::Symmetric;
        let rf = WingRule::Reference;
        // Same side, and leader with everyone, under the symmetric rule.
        assert!(sym.same_wing(0, 1, l) && sym.same_wing(3, 4, l));
        assert!(sym.same_wing(2, 4, l) && sym.same_wing(4, 2, l) && sym.same_wing(2, 0, l));
        assert!(!sym.same_wing(1, 3, l));
        // Published rule: the leader sees only the left wing as same-wing.
        assert!(rf.same_wing(2, 0, l) && rf.same_wing(2, 1, l));
        assert!(!rf.same_wing(2, 3, l) && !rf.same_wing(2, 4, l));
        assert!(rf.same_wing(3, 2, l) && rf.same_wing(4, 3, l) && rf.same_wing(1, 2, l));
        assert!(!rf.same_wing(0, 4, l));
    }
}
