//! The five behaviours of the paper, each a pure function callable on its own.
//!
//! Every function returns a finite vector for finite input when its guard is on; with the
//! guard off the singular formulas are reproduced as published and only the final
//! [`saturate`](crate::geom::saturate) keeps the sum finite.

use crate::geom::{Vec2, along};
use crate::world::{Boundary, Gate};

/// Formation behaviour (eq. 5): steer towards the desired slot and move with the leader.
#[inline]
pub fn formation(p: Vec2, p_desired: Vec2, u_leader: Vec2, k_f: f64) -> Vec2 {
    -k_f * (p - p_desired) + u_leader
}

/// Goal-reaching behaviour (eq. 6), with the optional norm limit and dead band of the profile.
#[inline]
pub fn goal(p: Vec2, p_goal: Vec2, k_g: f64, speed_limit: Option<f64>, deadband: f64) -> Vec2 {
    let e = p - p_goal;
    if e.norm() <= deadband {
        return Vec2::zeros();
    }
    let u = -k_g * e;
    match speed_limit {
        Some(limit) if u.norm() > limit => u * (limit / u.norm()),
        _ => u,
    }
}

/// Obstacle-avoidance thrust from one sensed obstacle (eq. 7, sign corrected so it pushes away).
///
/// `k_o` is the effective gain (k_o times the profile's factor). With a guard, the distance is
/// clamped to it and a UAV inside an obstacle is pushed out as hard as the guard allows; without
/// it the published formula applies, including its inward push from inside.
#[inline(always)]
pub fn obstacle(b: &Boundary, k_o: f64, r_s: f64, gate: Gate, guard: Option<f64>) -> Vec2 {
    // k_o (1/d^2 - 1/r_s^2) along the direction, as k_o (r_s^2 - d^2) / (r_s^2 d^2) over one
    // division with the direction's norm (`along`).
    let push = |d: f64, from_point: Vec2, fallback: Vec2| {
        let (r2, d2) = (r_s * r_s, d * d);
        along(from_point, b.distance, k_o * (r2 - d2), r2 * d2, fallback)
    };
    match guard {
        Some(eps) => {
            if !b.inside && !gate.admits(b.distance, r_s) {
                return Vec2::zeros();
            }
            let d = if b.inside { eps } else { b.distance.max(eps) };
            // Out of the obstacle: away from the boundary point outside, towards it inside.
            let out = if b.inside { -b.offset } else { b.offset };
            push(d, out, b.normal)
        }
        None => {
            if !gate.admits(b.distance, r_s) {
                return Vec2::zeros();
            }
            // (p - p_o) / |p - p_o|: points into the obstacle when inside, as published.
            let on_edge = if b.inside { -b.normal } else { b.normal };
            push(b.distance, b.offset, on_edge)
        }
    }
}

/// Collision avoidance between cross-wing UAVs `i` and `j` (eq. 8), pushing `i` away from `j`.
///
/// `p_ij = p_i - p_j` and `dist = |p_ij|` (which the caller has for its range gate);
/// `fallback` is the direction used when the two coincide. With a guard,
/// `|p_ij| - r_a` is clamped to it, so the term stays repulsive inside r_a instead of turning
/// attractive as the published formula does.
#[inline]
pub fn collision(
    p_ij: Vec2,
    dist: f64,
    fallback: Vec2,
    r_a: f64,
    k_c: f64,
    beta_c: f64,
    guard: Option<f64>,
) -> Vec2 {
    let mut delta = dist - r_a;
    if let Some(eps) = guard {
        delta = delta.max(eps);
    }
    along(p_ij, dist, k_c * (-beta_c * delta).exp(), delta, fallback)
}

/// Reconfiguration between same-wing UAVs (eq. 10): always repulsive, strongest when the pair
/// is far from its desired distance `d_ij` and close to r_a.
#[inline]
pub fn reconfiguration(
    p_ij: Vec2,
    fallback: Vec2,
    d_ij: f64,
    r_a: f64,
    k_r: f64,
    beta_r: f64,
    guard: Option<f64>,
) -> Vec2 {
    let dist = p_ij.norm();
    let mut delta = dist - r_a;
    if let Some(eps) = guard {
        delta = delta.max(eps);
    }
    along(
        p_ij,
        dist,
        k_r * pow_beta((dist - d_ij).abs(), beta_r),
        delta * delta,
        fallback,
    )
}

/// `x^beta` for `x >= 0`: the published exponent 2.5 as `x^2 sqrt(x)`, a square and a root
/// instead of `powf` (which was a seventh of a small formation's step); within 2 ulp of it.
#[inline]
fn pow_beta(x: f64, beta: f64) -> f64 {
    if beta == 2.5 {
        x * x * x.sqrt()
    } else if beta == 2.0 {
        x * x
    } else {
        x.powf(beta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::v2;

    fn close(a: Vec2, b: Vec2) -> bool {
        (a - b).norm() < 1e-12
    }

    #[test]
    fn formation_by_hand() {
        // -0.8 * ((1, 2) - (0, 1)) + (0.5, 0) = (-0.3, -0.8)
        let u = formation(v2(1.0, 2.0), v2(0.0, 1.0), v2(0.5, 0.0), 0.8);
        assert!(close(u, v2(-0.3, -0.8)));
    }

    #[test]
    fn goal_by_hand() {
        assert!(close(
            goal(v2(0.0, 0.0), v2(1.0, 0.0), 0.6, None, 0.0),
            v2(0.6, 0.0)
        ));
        // 42 m away: -0.6 * (-42, 0) = (25.2, 0), clipped to 1 m/s.
        assert!(close(
            goal(v2(-20.0, 3.5), v2(22.0, 3.5), 0.6, Some(1.0), 0.1),
            v2(1.0, 0.0)
        ));
        assert!(close(
            goal(v2(0.05, 0.0), v2(0.0, 0.0), 0.6, Some(1.0), 0.1),
            v2(0.0, 0.0)
        ));
    }

    #[test]
    fn obstacle_by_hand() {
        // 1 m from the boundary, r_s = 2: 1 * (1/1 - 1/4) = 0.75, pushing away (+x).
        let b = Boundary {
            point: v2(0.0, 0.0),
            distance: 1.0,
            inside: false,
            offset: v2(1.0, 0.0),
            normal: v2(1.0, 0.0),
        };
        assert!(close(
            obstacle(&b, 1.0, 2.0, Gate::Strict, Some(0.01)),
            v2(0.75, 0.0)
        ));
        assert!(close(
            obstacle(&b, 0.5, 2.0, Gate::Strict, None),
            v2(0.375, 0.0)
        ));
        let far = Boundary {
            distance: 2.0,
            offset: v2(2.0, 0.0),
            ..b
        };
        assert_eq!(obstacle(&far, 1.0, 2.0, Gate::Strict, None), v2(0.0, 0.0));
        // Exactly at r_s under the inclusive gate: 1/4 - 1/4 = 0 anyway.
        assert!(close(
            obstacle(&far, 1.0, 2.0, Gate::Inclusive, None),
            v2(0.0, 0.0)
        ));
    }

    #[test]
    fn obstacle_inside_pushes_out_only_with_guard() {
        // Inside, 0.5 m from the edge; outward is +x.
        let b = Boundary {
            point: v2(1.0, 0.0),
            distance: 0.5,
            inside: true,
            offset: v2(-0.5, 0.0),
            normal: v2(1.0, 0.0),
        };
        let guarded = obstacle(&b, 1.0, 2.0, Gate::Strict, Some(0.01));
        assert!(guarded.x > 1000.0 && guarded.y == 0.0);
        let raw = obstacle(&b, 1.0, 2.0, Gate::Strict, None);
        // Published: 1 * (4 - 0.25) along (p - p_o) / |p - p_o| = -x.
        assert!(close(raw, v2(-3.75, 0.0)));
    }

    #[test]
    fn collision_by_hand() {
        // |p_ij| = 1, r_a = 0.3: 0.12 * exp(-2.5 * 0.7) / 0.7 along +x.
        let expect = 0.12 * (-2.5f64 * 0.7).exp() / 0.7;
        let u = collision(v2(1.0, 0.0), 1.0, v2(0.0, 1.0), 0.3, 0.12, 2.5, None);
        assert!(close(u, v2(expect, 0.0)));
    }

    #[test]
    fn collision_inside_alert_radius() {
        // |p_ij| = 0.2 < r_a: the published term attracts, the guarded one repels.
        let raw = collision(v2(0.2, 0.0), 0.2, v2(0.0, 1.0), 0.3, 0.12, 2.5, None);
        assert!(raw.x < 0.0);
        let guarded = collision(v2(0.2, 0.0), 0.2, v2(0.0, 1.0), 0.3, 0.12, 2.5, Some(0.01));
        let expect = 0.12 * (-2.5f64 * 0.01).exp() / 0.01;
        assert!(close(guarded, v2(expect, 0.0)));
        // Coincident: the fallback direction.
        let c = collision(v2(0.0, 0.0), 0.0, v2(0.0, 1.0), 0.3, 0.12, 2.5, Some(0.01));
        assert!(c.x == 0.0 && c.y > 0.0);
    }

    #[test]
    fn reconfiguration_by_hand() {
        // |p_ij| = 1.3, d_ij = 0.8, r_a = 0.3: 0.12 * 0.5^2.5 / 1.0^2 along +y.
        let u = reconfiguration(v2(0.0, 1.3), v2(1.0, 0.0), 0.8, 0.3, 0.12, 2.5, None);
        assert!(close(u, v2(0.0, 0.12 * 0.5f64.powf(2.5))));
        // At the desired distance it vanishes.
        let z = reconfiguration(v2(0.0, 0.8), v2(1.0, 0.0), 0.8, 0.3, 0.12, 2.5, None);
        assert!(z.norm() < 1e-15);
        // Exactly at r_a: infinite without the guard, finite with it.
        let raw = reconfiguration(v2(0.3, 0.0), v2(1.0, 0.0), 0.8, 0.3, 0.12, 2.5, None);
        assert!(raw.x.is_infinite());
        let g = reconfiguration(v2(0.3, 0.0), v2(1.0, 0.0), 0.8, 0.3, 0.12, 2.5, Some(0.01));
        assert!(g.x.is_finite() && g.x > 0.0);
    }
}
