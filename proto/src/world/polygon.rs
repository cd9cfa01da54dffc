//! Polygon obstacles: their validation, inside test and closest-point search.

mod sighting;

pub use sighting::Sighting;

use super::Boundary;
use crate::geom::{TINY, Vec2, closest_on_edge, direction_or, inverse_length2, v2};
use std::sync::atomic::{AtomicU64, Ordering};

/// A closed polygon obstacle; the last vertex connects back to the first.
#[derive(Clone, Debug)]
pub struct Polygon {
    /// Which polygon this is, for a [`Sighting`] of it: unique to each `Polygon::new` (a
    /// polygon cannot change after it), shared by its clones.
    id: u64,
    vertices: Vec<Vec2>,
    bbox_min: Vec2,
    bbox_max: Vec2,
    /// Each edge as the closest-point search needs it, computed once: the search runs for
    /// every UAV at every step.
    segments: Vec<Segment>,
}

/// Polygons are equal when their vertices are (the rest follows from them).
impl PartialEq for Polygon {
    fn eq(&self, other: &Self) -> bool {
        self.vertices == other.vertices
    }
}

#[derive(Clone, Debug, PartialEq)]
struct Segment {
    a: Vec2,
    ab: Vec2,
    b: Vec2,
    /// See [`inverse_length2`].
    inv_len2: f64,
    /// Unit outward normal (the winding decides which side is out).
    outward: Vec2,
}

/// Why a polygon cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolygonError {
    #[error("a polygon needs at least 3 vertices, got {0}")]
    TooFewVertices(usize),
    #[error("vertex coordinates must be finite")]
    NotFinite,
    #[error("the polygon has zero area (its vertices are collinear or repeated)")]
    ZeroArea,
    #[error(
        "the polygon crosses itself: edge {0} (from vertex {0}) meets edge {1} (from vertex {1})"
    )]
    SelfIntersecting(usize, usize),
}

/// Whether closed segments `p1-p2` and `q1-q2` share a point.
fn segments_meet(p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2) -> bool {
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a - o).perp(&(b - o));
    let on = |a: Vec2, b: Vec2, p: Vec2| {
        p.x >= a.x.min(b.x) - TINY
            && p.x <= a.x.max(b.x) + TINY
            && p.y >= a.y.min(b.y) - TINY
            && p.y <= a.y.max(b.y) + TINY
    };
    let (d1, d2) = (cross(q1, q2, p1), cross(q1, q2, p2));
    let (d3, d4) = (cross(p1, p2, q1), cross(p1, p2, q2));
    if ((d1 > TINY && d2 < -TINY) || (d1 < -TINY && d2 > TINY))
        && ((d3 > TINY && d4 < -TINY) || (d3 < -TINY && d4 > TINY))
    {
        return true;
    }
    (d1.abs() <= TINY && on(q1, q2, p1))
        || (d2.abs() <= TINY && on(q1, q2, p2))
        || (d3.abs() <= TINY && on(p1, p2, q1))
        || (d4.abs() <= TINY && on(p1, p2, q2))
}

/// The first pair of non-adjacent edges that meet, if the polygon crosses itself.
fn self_intersection(v: &[Vec2]) -> Option<(usize, usize)> {
    let n = v.len();
    for a in 0..n {
        for b in a + 1..n {
            // Adjacent edges share a vertex by construction.
            if b == a + 1 || (a == 0 && b == n - 1) {
                continue;
            }
            if segments_meet(v[a], v[(a + 1) % n], v[b], v[(b + 1) % n]) {
                return Some((a, b));
            }
        }
    }
    None
}

impl Polygon {
    pub fn new(vertices: Vec<Vec2>) -> Result<Self, PolygonError> {
        if vertices.len() < 3 {
            return Err(PolygonError::TooFewVertices(vertices.len()));
        }
        if vertices
            .iter()
            .any(|v| !v.x.is_finite() || !v.y.is_finite())
        {
            return Err(PolygonError::NotFinite);
        }
        if let Some((a, b)) = self_intersection(&vertices) {
            return Err(PolygonError::SelfIntersecting(a, b));
        }
        let area2: f64 = (0..vertices.len())
            .map(|k| {
                let a = vertices[k];
                let b = vertices[(k + 1) % vertices.len()];
                a.x * b.y - b.x * a.y
            })
            .sum();
        if area2.abs() <= TINY {
            return Err(PolygonError::ZeroArea);
        }
        let mut bbox_min = vertices[0];
        let mut bbox_max = vertices[0];
        for v in &vertices {
            bbox_min = bbox_min.inf(v);
            bbox_max = bbox_max.sup(v);
        }
        // Counter-clockwise winding decides which side of an edge is outside.
        let ccw = area2 > 0.0;
        let n = vertices.len();
        let segments: Vec<Segment> = (0..n)
            .map(|k| {
                let (a, b) = (vertices[k], vertices[(k + 1) % n]);
                let ab = b - a;
                let outward = if ccw {
                    v2(ab.y, -ab.x)
                } else {
                    v2(-ab.y, ab.x)
                };
                Segment {
                    a,
                    ab,
                    b,
                    inv_len2: inverse_length2(ab),
                    outward: direction_or(outward, v2(1.0, 0.0)),
                }
            })
            .collect();
        static NEXT_ID: AtomicU64 = AtomicU64::new(0);
        Ok(Self {
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            vertices,
            bbox_min,
            bbox_max,
            segments,
        })
    }

    pub fn vertices(&self) -> &[Vec2] {
        &self.vertices
    }

    /// Even-odd rule; points exactly on an edge may fall either way (their distance is 0).
    pub fn contains(&self, p: Vec2) -> bool {
        if p.x < self.bbox_min.x
            || p.x > self.bbox_max.x
            || p.y < self.bbox_min.y
            || p.y > self.bbox_max.y
        {
            return false;
        }
        let mut inside = false;
        for e in &self.segments {
            let (a, ab) = (e.a, e.ab);
            if (a.y > p.y) != (e.b.y > p.y) {
                // p.x < a.x + (p.y - a.y) ab.x / ab.y, multiplied out by ab.y (whose sign
                // flips the comparison) so that no edge costs a division.
                let lhs = (p.x - a.x) * ab.y;
                let rhs = (p.y - a.y) * ab.x;
                if (ab.y > 0.0 && lhs < rhs) || (ab.y < 0.0 && lhs > rhs) {
                    inside = !inside;
                }
            }
        }
        inside
    }

    pub(super) fn closest(&self, p: Vec2) -> Boundary {
        self.search(p, 0..self.segments.len(), |_| {})
            .boundary(p, self.contains(p))
    }

    /// The closest point to `p` of the edges `edges` (ascending); the first edge nearest
    /// wins. `each` hears every edge's squared distance, in turn.
    #[inline(always)]
    fn search(
        &self,
        p: Vec2,
        edges: impl Iterator<Item = usize>,
        mut each: impl FnMut(f64),
    ) -> Search {
        let mut s = Search {
            best: f64::INFINITY,
            point: self.vertices[0],
            normal: v2(1.0, 0.0),
        };
        for k in edges {
            let e = &self.segments[k];
            let c = closest_on_edge(p, e.a, e.ab, e.inv_len2);
            let d = (p - c).norm_squared();
            each(d);
            if d < s.best {
                s.best = d;
                s.point = c;
                s.normal = e.outward;
            }
        }
        s
    }

    /// Whether every point of the polygon is certainly farther than `range` from `p`. It
    /// compares squared distances to the bounding box, with a margin far above the rounding
    /// of the exact search, so that the test needs no square root (roots and divisions share
    /// one unit, which the behaviour stack keeps busy).
    #[inline]
    pub(super) fn surely_beyond(&self, p: Vec2, range: f64) -> bool {
        surely_farther(self.bbox_distance2(p), range)
    }

    /// Squared distance from `p` to the bounding box: a cheap lower bound of the squared
    /// distance to the polygon.
    #[inline]
    pub(super) fn bbox_distance2(&self, p: Vec2) -> f64 {
        let dx = (self.bbox_min.x - p.x).max(0.0).max(p.x - self.bbox_max.x);
        let dy = (self.bbox_min.y - p.y).max(0.0).max(p.y - self.bbox_max.y);
        dx * dx + dy * dy
    }
}

/// Whether a squared distance `d2`, as computed, is certainly of a distance beyond `range`:
/// compared with a margin far above the rounding of the squares, so no root is taken.
#[inline]
fn surely_farther(d2: f64, range: f64) -> bool {
    d2 > range * range * (1.0 + 1e-9)
}

/// What [`Polygon::search`] found.
struct Search {
    /// Squared distance to the nearest edge.
    best: f64,
    point: Vec2,
    normal: Vec2,
}

impl Search {
    #[inline]
    fn boundary(&self, p: Vec2, inside: bool) -> Boundary {
        Boundary::from_closest(p, self.point, inside, self.normal)
    }
}
