//! Obstacles with true edges, their closest boundary points, and what a UAV can sense.

mod polygon;

pub use polygon::{Polygon, PolygonError, Sighting};

use crate::geom::{TINY, Vec2, direction_or, v2};

/// The closest boundary point of an obstacle, as seen from a UAV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Boundary {
    pub point: Vec2,
    /// Unsigned distance from the UAV to `point`.
    pub distance: f64,
    pub inside: bool,
    /// The UAV's position minus `point`, unnormalised: the behaviour stack folds the
    /// normalisation into its own division.
    pub offset: Vec2,
    /// The obstacle's outward surface normal at `point`: the direction at distance 0.
    pub normal: Vec2,
}

impl Boundary {
    fn from_closest(p: Vec2, point: Vec2, inside: bool, surface_normal: Vec2) -> Self {
        let offset = p - point;
        Self {
            point,
            distance: offset.norm(),
            inside,
            offset,
            normal: surface_normal,
        }
    }

    /// Unit vector pointing away from the obstacle at the UAV, defined even at distance 0.
    pub fn outward(&self) -> Vec2 {
        let away = direction_or(self.offset, self.normal);
        if self.inside && self.distance > TINY {
            -away
        } else {
            away
        }
    }

    /// Distance to the boundary, negative inside the obstacle.
    pub fn signed_distance(&self) -> f64 {
        if self.inside {
            -self.distance
        } else {
            self.distance
        }
    }
}

/// A static obstacle the formation must keep clear of.
#[derive(Clone, Debug, PartialEq)]
pub enum Obstacle {
    Polygon(Polygon),
    Circle { center: Vec2, radius: f64 },
}

impl Obstacle {
    pub fn closest(&self, p: Vec2) -> Boundary {
        match self {
            Obstacle::Polygon(poly) => poly.closest(p),
            Obstacle::Circle { center, radius } => {
                let dir = direction_or(p - center, v2(1.0, 0.0));
                let point = center + dir * *radius;
                let inside = (p - center).norm() < *radius;
                Boundary::from_closest(p, point, inside, dir)
            }
        }
    }

    pub fn contains(&self, p: Vec2) -> bool {
        match self {
            Obstacle::Polygon(poly) => poly.contains(p),
            Obstacle::Circle { center, radius } => (p - center).norm() < *radius,
        }
    }

    /// Whether every point of the obstacle is certainly farther than `range` from `p`: a
    /// cheap test that culls far obstacles ([`Polygon::surely_beyond`] for a polygon).
    fn surely_beyond(&self, p: Vec2, range: f64) -> bool {
        match self {
            Obstacle::Polygon(poly) => poly.surely_beyond(p, range),
            Obstacle::Circle { center, radius } => (p - center).norm() - radius > range,
        }
    }
}

/// How a range gate compares: the paper's strict `<`, or the published code's `<=`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Gate {
    #[default]
    Strict,
    Inclusive,
}

impl Gate {
    #[inline]
    pub fn admits(self, distance: f64, range: f64) -> bool {
        match self {
            Gate::Strict => distance < range,
            Gate::Inclusive => distance <= range,
        }
    }
}

/// The static environment: obstacles and the area drawn in plots (its edges are not walls).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct World {
    pub obstacles: Vec<Obstacle>,
    pub bounds: Option<(Vec2, Vec2)>,
}

impl World {
    pub fn new(obstacles: Vec<Obstacle>) -> Self {
        Self {
            obstacles,
            bounds: None,
        }
    }

    /// Calls `f` with the closest boundary point of every obstacle a UAV at `p` senses within `r_s`.
    /// A UAV inside an obstacle always senses it. With `seen`, the UAV's sightings of the
    /// polygons answer where they hold, with the same bits, and are kept up to date.
    #[inline]
    pub fn for_each_sensed(
        &self,
        p: Vec2,
        r_s: f64,
        gate: Gate,
        mut seen: Option<&mut Sightings>,
        mut f: impl FnMut(&Boundary),
    ) {
        for (k, o) in self.obstacles.iter().enumerate() {
            let b = match (o, seen.as_deref_mut()) {
                (Obstacle::Polygon(poly), Some(s)) => match s.sensed(k, poly, p, r_s) {
                    Some(b) => b,
                    None => continue,
                },
                _ if o.surely_beyond(p, r_s) => continue,
                _ => o.closest(p),
            };
            if b.inside || gate.admits(b.distance, r_s) {
                f(&b);
            }
        }
    }

    pub fn inside_any(&self, p: Vec2) -> bool {
        self.obstacles.iter().any(|o| o.contains(p))
    }

    /// Signed distance to the nearest obstacle boundary (negative inside one); infinite without obstacles.
    pub fn clearance(&self, p: Vec2) -> f64 {
        self.clearance_seen(p, None)
    }

    /// [`World::clearance`] with a UAV's sightings of the polygons, if kept: the same bits,
    /// fewer edges looked at, for a caller that asks after every UAV at every step.
    pub fn clearance_seen(&self, p: Vec2, mut seen: Option<&mut Sightings>) -> f64 {
        self.obstacles
            .iter()
            .enumerate()
            .map(|(k, o)| closest(k, o, p, seen.as_deref_mut()).signed_distance())
            .fold(f64::INFINITY, f64::min)
    }
}

/// Obstacle `k`'s closest boundary point to `p`, from the UAV's sightings where kept.
#[inline]
fn closest(k: usize, o: &Obstacle, p: Vec2, seen: Option<&mut Sightings>) -> Boundary {
    match (o, seen) {
        (Obstacle::Polygon(poly), Some(s)) => s.closest(k, poly, p),
        _ => o.closest(p),
    }
}

/// One UAV's [`Sighting`]s of a world's obstacles, by obstacle index. A sighting names its
/// polygon, so one kept past a change of the world is searched again, never trusted.
#[derive(Clone, Debug, Default)]
pub struct Sightings {
    seen: Vec<Sighting>,
    /// Scratch space for a full search's edge distances.
    distances: Vec<f64>,
}

impl Sightings {
    /// `sightings`, grown to one per UAV for `n` UAVs at least.
    pub fn one_each(sightings: &mut Vec<Sightings>, n: usize) -> &mut [Sightings] {
        if sightings.len() < n {
            sightings.resize_with(n, Sightings::default);
        }
        sightings
    }

    /// What the UAV senses of polygon `obstacle` within `range` ([`Polygon::sensed_seen`]).
    #[inline]
    fn sensed(&mut self, obstacle: usize, poly: &Polygon, p: Vec2, range: f64) -> Option<Boundary> {
        let (seen, distances) = self.sighting(obstacle);
        poly.sensed_seen(p, range, seen, distances)
    }

    /// The sighting of polygon `obstacle`, made on first use, and the scratch space.
    #[inline]
    fn sighting(&mut self, obstacle: usize) -> (&mut Sighting, &mut Vec<f64>) {
        if self.seen.len() <= obstacle {
            self.seen.resize_with(obstacle + 1, Sighting::default);
        }
        (&mut self.seen[obstacle], &mut self.distances)
    }

    #[inline]
    fn closest(&mut self, obstacle: usize, poly: &Polygon, p: Vec2) -> Boundary {
        let (seen, distances) = self.sighting(obstacle);
        poly.closest_seen(p, seen, distances)
    }
}

/// The published narrow-passage map, with the corridor width as a parameter.
///
/// At `width = 0.7` this is exactly the published pair of polygons: a funnel from 5 m wide at
/// x = -10 into a corridor for x in [10, 15] centred on y = 3.5, then ramps opening out.
pub fn narrow_passage(width: f64) -> Vec<Obstacle> {
    let lo = 3.5 - width / 2.0;
    let hi = 3.5 + width / 2.0;
    let lower = [
        (-10.0, 0.0),
        (-10.0, 1.0),
        (0.0, lo),
        (15.0, lo),
        (20.0, 0.0),
    ];
    let upper = [
        (-10.0, 7.0),
        (-10.0, 6.0),
        (10.0, hi),
        (15.0, hi),
        (20.0, 7.0),
    ];
    [lower, upper]
        .into_iter()
        .map(|vs| {
            let poly = Polygon::new(vs.iter().map(|&(x, y)| v2(x, y)).collect())
                .expect("the narrow-passage polygons are valid for any width in (0, 5)");
            Obstacle::Polygon(poly)
        })
        .collect()
}

/// The widest corridor for which [`narrow_passage`] keeps its shape.
pub const NARROW_PASSAGE_MAX_WIDTH: f64 = 5.0;

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Obstacle {
        Obstacle::Polygon(
            Polygon::new(vec![v2(0.0, 0.0), v2(2.0, 0.0), v2(2.0, 2.0), v2(0.0, 2.0)]).unwrap(),
        )
    }

    #[test]
    fn polygons_that_cross_themselves_are_refused() {
        // A symmetric bowtie has zero signed area; it is refused for crossing itself.
        let bowtie = vec![v2(0.0, 0.0), v2(1.0, 1.0), v2(1.0, 0.0), v2(0.0, 1.0)];
        assert_eq!(
            Polygon::new(bowtie),
            Err(PolygonError::SelfIntersecting(0, 2))
        );
        let lopsided = vec![v2(0.0, 0.0), v2(3.0, 0.0), v2(0.0, 2.0), v2(3.0, 3.0)];
        assert!(matches!(
            Polygon::new(lopsided),
            Err(PolygonError::SelfIntersecting(..))
        ));
        assert_eq!(
            Polygon::new(vec![v2(0.0, 0.0), v2(1.0, 0.0), v2(2.0, 0.0)]),
            Err(PolygonError::ZeroArea)
        );
        for o in narrow_passage(0.7) {
            assert!(matches!(o, Obstacle::Polygon(_)));
        }
    }

    #[test]
    fn polygon_closest_point_outside_and_inside() {
        let sq = square();
        let b = sq.closest(v2(3.0, 1.0));
        assert_eq!(b.point, v2(2.0, 1.0));
        assert!((b.distance - 1.0).abs() < 1e-12);
        assert!(!b.inside);
        assert_eq!(b.outward(), v2(1.0, 0.0));

        let b = sq.closest(v2(1.0, 0.5));
        assert!(b.inside);
        assert_eq!(b.point, v2(1.0, 0.0));
        assert!((b.distance - 0.5).abs() < 1e-12);
        // Inside, "away" is towards the nearest edge and out of the polygon.
        assert_eq!(b.outward(), v2(0.0, -1.0));
        assert!((b.signed_distance() + 0.5).abs() < 1e-12);
    }

    #[test]
    fn polygon_on_boundary_uses_edge_normal_for_both_windings() {
        let ccw = square();
        let cw = Obstacle::Polygon(
            Polygon::new(vec![v2(0.0, 0.0), v2(0.0, 2.0), v2(2.0, 2.0), v2(2.0, 0.0)]).unwrap(),
        );
        for o in [ccw, cw] {
            let b = o.closest(v2(1.0, 2.0));
            assert_eq!(b.distance, 0.0);
            assert_eq!(b.outward(), v2(0.0, 1.0));
        }
    }

    #[test]
    fn polygon_corner_is_closest_vertex() {
        let b = square().closest(v2(3.0, 3.0));
        assert_eq!(b.point, v2(2.0, 2.0));
        assert!((b.distance - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn circle_closest_point() {
        let c = Obstacle::Circle {
            center: v2(0.0, 0.0),
            radius: 1.0,
        };
        let b = c.closest(v2(3.0, 0.0));
        assert_eq!(b.point, v2(1.0, 0.0));
        assert!((b.distance - 2.0).abs() < 1e-12);
        let b = c.closest(v2(0.0, 0.0));
        assert!(b.inside);
        assert!((b.distance - 1.0).abs() < 1e-12);
        assert!((b.outward().norm() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn polygon_rejects_degenerate() {
        assert_eq!(
            Polygon::new(vec![v2(0.0, 0.0), v2(1.0, 0.0)]),
            Err(PolygonError::TooFewVertices(2))
        );
        assert_eq!(
            Polygon::new(vec![v2(0.0, 0.0), v2(1.0, 0.0), v2(2.0, 0.0)]),
            Err(PolygonError::ZeroArea)
        );
        assert_eq!(
            Polygon::new(vec![v2(0.0, f64::NAN), v2(1.0, 0.0), v2(2.0, 1.0)]),
            Err(PolygonError::NotFinite)
        );
    }

    /// A walk through the passage and into a wall, with a circle beside it: every clearance
    /// from kept sightings is the full search's, bit for bit.
    #[test]
    fn clearance_from_sightings_is_the_full_searchs() {
        let mut obstacles = narrow_passage(0.7);
        obstacles.push(Obstacle::Circle {
            center: v2(5.0, 5.0),
            radius: 0.5,
        });
        let w = World::new(obstacles);
        let mut seen = Sightings::default();
        for k in 0..4000 {
            let t = k as f64 * 0.01;
            let p = v2(-12.0 + t, 3.5 + 0.6 * (0.7 * t).sin());
            let full = w.clearance(p);
            assert_eq!(
                w.clearance_seen(p, Some(&mut seen)).to_bits(),
                full.to_bits(),
                "at {p:?}"
            );
        }
    }

    #[test]
    fn narrow_passage_matches_published_map() {
        let w = World::new(narrow_passage(0.7));
        // Corridor: 0.7 m wide between y = 3.15 and y = 3.85 for x in [10, 15].
        assert!((w.clearance(v2(12.0, 3.5)) - 0.35).abs() < 1e-12);
        assert!(w.inside_any(v2(12.0, 3.0)));
        assert!(w.inside_any(v2(12.0, 4.0)));
        // True edges: the exit ramp of the lower polygon runs from (15, 3.15) to (20, 0).
        assert!(w.inside_any(v2(17.0, 1.0)));
        assert!(!w.inside_any(v2(19.0, 3.0)));
        // Start and goal are clear.
        assert!(!w.inside_any(v2(-20.0, 3.5)));
        assert!(!w.inside_any(v2(22.0, 3.5)));
    }

    #[test]
    fn sensing_is_limited_to_range() {
        let w = World::new(vec![square()]);
        let mut seen = 0;
        w.for_each_sensed(v2(4.0, 1.0), 2.0, Gate::Strict, None, |_| seen += 1);
        assert_eq!(
            seen, 0,
            "exactly at r_s is not sensed under the strict gate"
        );
        w.for_each_sensed(v2(4.0, 1.0), 2.0, Gate::Inclusive, None, |_| seen += 1);
        assert_eq!(seen, 1);
        let mut seen = 0;
        w.for_each_sensed(v2(1.0, 1.0), 0.1, Gate::Strict, None, |_| seen += 1);
        assert_eq!(seen, 1, "a UAV inside an obstacle always senses it");
    }

    /// Culling by the bounding box's squared distance drops only obstacles the exact gate
    /// would drop: points on rings just inside and outside r_s of a polygon and a circle.
    #[test]
    fn culling_keeps_every_obstacle_the_gate_admits() {
        let w = World::new(vec![
            square(),
            Obstacle::Circle {
                center: v2(6.0, 1.0),
                radius: 0.5,
            },
        ]);
        let r_s = 2.0;
        let mut near_edge = 0;
        for k in 0..20_000 {
            let a = k as f64 * 0.618_033_988_749_895 * std::f64::consts::TAU;
            let c = if k % 2 == 0 {
                v2(1.0, 1.0)
            } else {
                v2(6.0, 1.0)
            };
            // Radii that put the point within a few ulp to a few micrometres of r_s.
            let r = 1.0 + r_s + ((k % 7) as f64 - 3.0) * 1e-6 * (k % 3) as f64;
            let p = c + v2(a.cos(), a.sin()) * r;
            for gate in [Gate::Strict, Gate::Inclusive] {
                let mut seen = Vec::new();
                w.for_each_sensed(p, r_s, gate, None, |b| seen.push(b.point));
                let exact: Vec<Vec2> = w
                    .obstacles
                    .iter()
                    .map(|o| o.closest(p))
                    .filter(|b| b.inside || gate.admits(b.distance, r_s))
                    .map(|b| b.point)
                    .collect();
                near_edge += usize::from(!exact.is_empty());
                assert_eq!(seen, exact, "{p:?} {gate:?}");
            }
        }
        assert!(near_edge > 1000, "the rings must straddle r_s: {near_edge}");
    }

    /// The even-odd test without divisions agrees with its textbook form (a division per
    /// crossing edge) off the boundary, for both windings and a reflex vertex.
    #[test]
    fn even_odd_rule_without_divisions_matches_textbook_form() {
        let textbook = |v: &[Vec2], p: Vec2| {
            let mut inside = false;
            for k in 0..v.len() {
                let (a, b) = (v[k], v[(k + 1) % v.len()]);
                if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y)
                {
                    inside = !inside;
                }
            }
            inside
        };
        let notch = vec![
            v2(0.0, 0.0),
            v2(4.0, 0.0),
            v2(4.0, 4.0),
            v2(2.0, 1.0),
            v2(0.0, 4.0),
        ];
        let mut shapes: Vec<Vec<Vec2>> = narrow_passage(0.7)
            .iter()
            .map(|o| match o {
                Obstacle::Polygon(p) => p.vertices().to_vec(),
                Obstacle::Circle { .. } => unreachable!(),
            })
            .collect();
        shapes.push(notch.iter().rev().copied().collect());
        shapes.push(notch);
        let mut checked = 0;
        for v in &shapes {
            let poly = Polygon::new(v.clone()).unwrap();
            for ix in -60..=260 {
                for iy in -20..=90 {
                    let p = v2(ix as f64 * 0.1 - 1.03, iy as f64 * 0.1 - 1.01);
                    if poly.closest(p).distance > 1e-9 {
                        assert_eq!(poly.contains(p), textbook(v, p), "{p:?} in {v:?}");
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 100_000, "{checked}");
    }
}
