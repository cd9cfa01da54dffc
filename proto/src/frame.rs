//! Mapping between the 2D formation frame and each vehicle's own local NED frame.
//!
//! The formation plane's x axis is north and its y axis east; a formation point (x, y) flown
//! at height h is NED (x, y, -h) in a frame whose origin is the vehicle's `origin` in the
//! formation frame. Every vehicle has its own local origin (where its estimator started), so
//! the companion and the simulated autopilots must agree on this one mapping.

use crate::geom::{Vec2, v2};

/// Local NED position (north, east, down) of formation point `p` at height `h` for a vehicle
/// whose local origin sits at `origin` in the formation frame.
#[inline]
pub fn formation_to_ned(p: Vec2, h: f64, origin: Vec2) -> [f64; 3] {
    let rel = p - origin;
    [rel.x, rel.y, -h]
}

/// Formation point of a local NED position, and its height.
#[inline]
pub fn ned_to_formation(ned: [f64; 3], origin: Vec2) -> (Vec2, f64) {
    (origin + v2(ned[0], ned[1]), -ned[2])
}

/// A formation-frame velocity as NED north/east components (the frames share their axes).
#[inline]
pub fn velocity_to_ned(u: Vec2) -> [f64; 2] {
    [u.x, u.y]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let o = v2(-20.0, 3.0);
        let ned = formation_to_ned(v2(-19.0, 4.5), 5.0, o);
        assert_eq!(ned, [1.0, 1.5, -5.0]);
        let (p, h) = ned_to_formation(ned, o);
        assert_eq!(p, v2(-19.0, 4.5));
        assert_eq!(h, 5.0);
    }
}
