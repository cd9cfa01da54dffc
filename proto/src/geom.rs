//! Planar vector helpers that every behaviour relies on to stay finite.

use nalgebra::Vector2;

/// A point or velocity in the formation's 2D plane (metres, metres per second).
pub type Vec2 = Vector2<f64>;

/// Below this norm a vector has no usable direction.
pub const TINY: f64 = 1e-12;

/// Builds a vector from coordinates.
#[inline]
pub fn v2(x: f64, y: f64) -> Vec2 {
    Vec2::new(x, y)
}

/// Unit vector at angle `theta` (radians, counter-clockwise from +x).
#[inline]
pub fn unit_at(theta: f64) -> Vec2 {
    let (s, c) = theta.sin_cos();
    v2(c, s)
}

/// Direction of `v`, or `fallback` when `v` is too short to have one.
///
/// Coincident UAVs or a UAV exactly on a boundary point would otherwise divide by zero.
#[inline]
pub fn direction_or(v: Vec2, fallback: Vec2) -> Vec2 {
    let n = v.norm();
    if n > TINY && n.is_finite() {
        v / n
    } else {
        fallback
    }
}

/// `magnitude_num / magnitude_den` along the direction of `v` (whose norm the caller has as
/// `n`), or along `fallback` when `v` is too short to have one, as [`direction_or`] decides.
///
/// The behaviour terms are a magnitude over a denominator times a direction; folding the
/// direction's `1 / n` into the one division leaves a single division where there were three
/// (the magnitude's and the direction's two): roots and divisions share one unit, which the
/// behaviour stack keeps busy. The result differs from the term computed in that order only
/// in its last bits.
///
/// The fallback is out of line and cold: otherwise the compiler selects between the two
/// cases with masks, paying both on every term for a case that arises only for coincident
/// UAVs.
#[inline]
pub fn along(v: Vec2, n: f64, magnitude_num: f64, magnitude_den: f64, fallback: Vec2) -> Vec2 {
    if n > TINY && n.is_finite() {
        v * (magnitude_num / (magnitude_den * n))
    } else {
        along_fallback(fallback, magnitude_num, magnitude_den)
    }
}

#[cold]
#[inline(never)]
fn along_fallback(fallback: Vec2, magnitude_num: f64, magnitude_den: f64) -> Vec2 {
    fallback * (magnitude_num / magnitude_den)
}

/// Deterministic, antisymmetric direction that separates two coincident UAVs `i` and `j`:
/// `pair_fallback(i, j) == -pair_fallback(j, i)`, so the pair pushes itself apart.
pub fn pair_fallback(i: usize, j: usize) -> Vec2 {
    let (lo, hi) = if i < j { (i, j) } else { (j, i) };
    // Golden-angle spread so different pairs split along different directions.
    let theta = 2.399_963_229_728_653 * (lo as f64 + 1.0) + 0.618_033_988_749_895 * (hi as f64);
    let u = unit_at(theta);
    if i < j { u } else { -u }
}

/// A squared norm below `v_max^2 SURELY_WITHIN` (as computed) has a root below `v_max` by
/// more than the root's rounding, whatever the rounding of the squares: so its vector is
/// returned as the full test would return it, bit for bit.
const SURELY_WITHIN: f64 = 1.0 - 1e-12;

/// Clips `v` to norm `v_max` and guarantees a finite result.
///
/// Finite input is clipped by norm. Non-finite input (an unguarded singular term) keeps the
/// sign of its infinite components and becomes a full-speed command along them; NaN
/// components count as zero. This is the last line that keeps NaN out of every set-point.
#[inline]
pub fn saturate(v: Vec2, v_max: f64) -> Vec2 {
    // Surely within v_max: the root, which ends the chain from one UAV's command to the next
    // one's in a sequential update, would only confirm it (see `SURELY_WITHIN`). Not a
    // number, infinities and overflow fail the test and take the full path.
    if v_max > 0.0 && v.norm_squared() < v_max * v_max * SURELY_WITHIN {
        return v;
    }
    clip(v, v_max)
}

/// [`saturate`] without its shortcut.
#[inline]
fn clip(v: Vec2, v_max: f64) -> Vec2 {
    if v.x.is_finite() && v.y.is_finite() {
        let n = v.norm();
        if n > v_max && n.is_finite() {
            return v * (v_max / n);
        }
        if n.is_finite() {
            return v;
        }
        // Both components finite but the norm overflowed: scale first.
        let m = v.x.abs().max(v.y.abs());
        return direction_or(v / m, Vec2::zeros()) * v_max;
    }
    let pick = |c: f64| {
        if c.is_infinite() { c.signum() } else { 0.0 }
    };
    let d = v2(pick(v.x), pick(v.y));
    direction_or(d, Vec2::zeros()) * v_max
}

/// Closest point to `p` on the segment `a`-`b`.
#[inline]
pub fn closest_on_segment(p: Vec2, a: Vec2, b: Vec2) -> Vec2 {
    let ab = b - a;
    closest_on_edge(p, a, ab, inverse_length2(ab))
}

/// `1 / |ab|^2`, or 0 for an edge too short to have a direction (whose closest point is then
/// always `a`).
#[inline]
pub fn inverse_length2(ab: Vec2) -> f64 {
    let len2 = ab.norm_squared();
    if len2 > TINY { 1.0 / len2 } else { 0.0 }
}

/// [`closest_on_segment`] for a segment from `a` along `ab`, with `inv_len2` from
/// [`inverse_length2`]: a caller searching the same edges again and again computes it once,
/// and the search multiplies where it would divide (the division was most of its cost).
#[inline]
pub fn closest_on_edge(p: Vec2, a: Vec2, ab: Vec2, inv_len2: f64) -> Vec2 {
    let t = ((p - a).dot(&ab) * inv_len2).clamp(0.0, 1.0);
    a + ab * t
}

/// Below this speed (m/s) a velocity has no heading.
pub const MIN_HEADING_SPEED: f64 = 1e-9;

/// Heading (radians) of a velocity, or `None` when the velocity is too small to define one.
#[inline]
pub fn heading_of(v: Vec2) -> Option<f64> {
    if v.norm() > MIN_HEADING_SPEED {
        Some(v.y.atan2(v.x))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturate_clips_by_norm() {
        let v = saturate(v2(3.0, 4.0), 2.0);
        assert!((v.norm() - 2.0).abs() < 1e-12);
        assert!((v.x - 1.2).abs() < 1e-12 && (v.y - 1.6).abs() < 1e-12);
        assert_eq!(saturate(v2(0.3, 0.4), 2.0), v2(0.3, 0.4));
    }

    #[test]
    fn saturate_never_returns_nan() {
        for v in [
            v2(f64::INFINITY, 1.0),
            v2(f64::NAN, 1.0),
            v2(f64::NAN, f64::NAN),
            v2(f64::NEG_INFINITY, f64::INFINITY),
            v2(1e308, 1e308),
        ] {
            let s = saturate(v, 2.0);
            assert!(s.x.is_finite() && s.y.is_finite(), "{v:?} -> {s:?}");
            assert!(s.norm() <= 2.0 + 1e-12);
        }
        assert_eq!(saturate(v2(f64::INFINITY, 1.0), 2.0), v2(2.0, 0.0));
        assert_eq!(saturate(v2(f64::NAN, f64::NAN), 2.0), v2(0.0, 0.0));
    }

    /// Around the limit, from far inside to just past it, for limits of every scale: the
    /// shortcut returns what the full test does, bit for bit.
    #[test]
    fn saturate_shortcut_is_the_full_test() {
        let (mut checked, mut short) = (0, 0);
        for v_max in [2.0, 1.0, 0.3, 1e-3, 7.25, 1e6, 3.0f64.sqrt()] {
            for k in 0..4000 {
                let theta = k as f64 * 0.618_033_988_749_895;
                // Ulp by ulp around the limit and around the shortcut's edge, then from
                // v_max (1 - 2e-9) to v_max (1 + 2e-9).
                let scale = match k {
                    0..1500 => 1.0 + (k as f64 - 750.0) * f64::EPSILON,
                    1500..3000 => 1.0 - 5e-13 + (k as f64 - 2250.0) * f64::EPSILON,
                    _ => 1.0 + (k as f64 - 3500.0) * 4e-12,
                };
                let v = unit_at(theta) * (v_max * scale);
                let (a, b) = (saturate(v, v_max), clip(v, v_max));
                assert_eq!(
                    (a.x.to_bits(), a.y.to_bits()),
                    (b.x.to_bits(), b.y.to_bits())
                );
                short += usize::from(v.norm_squared() < v_max * v_max * SURELY_WITHIN);
                checked += 1;
            }
        }
        assert_eq!(checked, 28_000);
        // Both ways are taken, each many times.
        assert!(
            (7_000..21_000).contains(&short),
            "{short} of {checked} cut short"
        );
        assert_eq!(saturate(v2(0.3, 0.4), -2.0), clip(v2(0.3, 0.4), -2.0));
    }

    #[test]
    fn pair_fallback_is_antisymmetric_unit() {
        for (i, j) in [(0, 1), (3, 7), (10, 2)] {
            let a = pair_fallback(i, j);
            let b = pair_fallback(j, i);
            assert!((a + b).norm() < 1e-15);
            assert!((a.norm() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn closest_on_segment_clamps() {
        let a = v2(0.0, 0.0);
        let b = v2(2.0, 0.0);
        assert_eq!(closest_on_segment(v2(1.0, 1.0), a, b), v2(1.0, 0.0));
        assert_eq!(closest_on_segment(v2(-1.0, 1.0), a, b), a);
        assert_eq!(closest_on_segment(v2(5.0, -1.0), a, b), b);
        assert_eq!(closest_on_segment(v2(5.0, -1.0), a, a), a);
    }
}
