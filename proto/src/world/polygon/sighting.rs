//! What a UAV's last full search of a polygon proved, so that its searches from nearby
//! positions look at the few edges that can be nearest there, and skip the inside test.
//!
//! From `from`, the nearest edge was at distance `d1`. Within `reach` of `from` (at most
//! `d1`, and [`MAX_REACH`]), a UAV is at most `d1 + reach` from that edge, and at least
//! `d - reach` from an edge that was at `d`: so only the edges that were within
//! `d1 + 2 reach` (the candidates) can be nearest, and, having moved by less than `d1`, the
//! UAV crossed no edge and is on the same side. A margin far above the rounding of the
//! distances keeps every other edge strictly behind: the candidates, searched in the same
//! order and by the same expressions, give bit for bit what the full search would, and the
//! inside test, exact away from the boundary, would give the same answer.

use super::{Polygon, Search, surely_farther};
use crate::geom::Vec2;
use crate::world::Boundary;

/// How far a sighting holds at most (m): a UAV at 2 m/s crosses it in twelve 20 ms periods,
/// and the candidates are the edges within a metre more than the nearest. Of 0.12, 0.25, 0.5
/// and 1 m, 0.5 ran the published map and one with 80-edge walls fastest.
const MAX_REACH: f64 = 0.5;

/// Distances this much (relative to the coordinates) apart or less are not trusted to be
/// ordered as computed.
const MARGIN: f64 = 1e-9;

/// A polygon as seen from a point: which of its edges can be nearest within a reach of that
/// point, and the point's side of the boundary.
#[derive(Clone, Debug, PartialEq)]
pub struct Sighting {
    polygon: u64,
    from: Vec2,
    /// Squared radius around `from` within which the sighting holds; negative: nowhere.
    reach2: f64,
    /// Below the distance to the boundary from anywhere the sighting holds (`d1 - reach`,
    /// less the margin): a UAV that far out senses nothing of the polygon, and its search
    /// is skipped.
    lower: f64,
    inside: bool,
    /// Ascending edge indices.
    candidates: Vec<usize>,
}

impl Default for Sighting {
    fn default() -> Self {
        Self {
            polygon: 0,
            from: Vec2::zeros(),
            reach2: -1.0,
            lower: f64::NEG_INFINITY,
            inside: false,
            candidates: Vec::new(),
        }
    }
}

impl Sighting {
    fn holds(&self, polygon: &Polygon, p: Vec2) -> bool {
        self.polygon == polygon.id && (p - self.from).norm_squared() < self.reach2
    }

    /// Whether, where the sighting holds, the polygon is outside and farther than `range`
    /// from its boundary (so that no gate, strict or inclusive, admits it).
    #[inline]
    fn beyond(&self, range: f64) -> bool {
        !self.inside && self.lower > range
    }
}

impl Polygon {
    /// [`Polygon::closest`], bit for bit, through `seen`, a sighting of this polygon or of
    /// another: its candidate edges while it holds, else a full search that replaces it.
    /// `distances` is scratch space.
    #[inline(always)]
    pub(in crate::world) fn closest_seen(
        &self,
        p: Vec2,
        seen: &mut Sighting,
        distances: &mut Vec<f64>,
    ) -> Boundary {
        if seen.holds(self, p) {
            return self.closest_held(p, seen);
        }
        self.sight(p, seen, distances)
    }

    /// What a UAV at `p` may sense of this polygon within `range`: [`Polygon::closest`], bit
    /// for bit, through `seen` as [`Polygon::closest_seen`] does, or `None` where the
    /// sighting or the bounding box proves the polygon out of range (outside and farther,
    /// so that no gate admits it). A holding sighting answers first, which spares most calls
    /// the bounding box.
    #[inline(always)]
    pub(in crate::world) fn sensed_seen(
        &self,
        p: Vec2,
        range: f64,
        seen: &mut Sighting,
        distances: &mut Vec<f64>,
    ) -> Option<Boundary> {
        if seen.holds(self, p) {
            if seen.beyond(range) {
                return None;
            }
            let s = self.search_held(p, seen);
            // Outside and surely farther than the range: the distance's root is not needed.
            if !seen.inside && surely_farther(s.best, range) {
                return None;
            }
            return Some(s.boundary(p, seen.inside));
        }
        if self.surely_beyond(p, range) {
            return None;
        }
        Some(self.sight(p, seen, distances))
    }

    /// The answer of a sighting that holds at `p`: its candidate edges alone.
    #[inline(always)]
    fn closest_held(&self, p: Vec2, seen: &Sighting) -> Boundary {
        self.search_held(p, seen).boundary(p, seen.inside)
    }

    /// The search of a sighting's candidate edges alone.
    #[inline(always)]
    fn search_held(&self, p: Vec2, seen: &Sighting) -> Search {
        self.search(p, seen.candidates.iter().copied(), |_| {})
    }

    /// A full search from `p` that replaces the sighting: out of line, so that the answers
    /// from a sighting, most of them, inline into the behaviour stack.
    #[inline(never)]
    fn sight(&self, p: Vec2, seen: &mut Sighting, distances: &mut Vec<f64>) -> Boundary {
        distances.clear();
        let s = self.search(p, 0..self.segments.len(), |d| distances.push(d));
        let inside = self.contains(p);
        let d1 = s.best.sqrt();
        let margin = MARGIN * (1.0 + p.x.abs().max(p.y.abs()) + d1);
        let reach = MAX_REACH.min(d1 - margin);
        // Edges within d1 + 2 reach + margin, compared squared; a reach that is not
        // positive (or not a number) holds nowhere.
        let within = d1 + 2.0 * reach + margin;
        let within2 = within * within;
        seen.polygon = self.id;
        seen.from = p;
        seen.reach2 = if reach > 0.0 { reach * reach } else { -1.0 };
        seen.lower = if reach > 0.0 {
            d1 - reach - margin
        } else {
            f64::NEG_INFINITY
        };
        seen.inside = inside;
        seen.candidates.clear();
        seen.candidates.extend(
            distances
                .iter()
                .enumerate()
                .filter(|&(_, &d)| d < within2)
                .map(|(k, _)| k),
        );
        s.boundary(p, inside)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::v2;

    /// A square, the published map's concave upper wall (clockwise), a notched square, a
    /// 64-gon circle and the same square with every edge cut into 16 collinear pieces.
    fn polygons() -> Vec<Polygon> {
        let square = vec![v2(0.0, 0.0), v2(4.0, 0.0), v2(4.0, 3.0), v2(0.0, 3.0)];
        let cut: Vec<Vec2> = (0..4)
            .flat_map(|k| {
                let (a, b) = (square[k], square[(k + 1) % 4]);
                (0..16).map(move |j| a + (b - a) * (j as f64 / 16.0))
            })
            .collect();
        let circle = (0..64)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 64.0;
                v2(3.0 * t.cos(), 3.0 * t.sin())
            })
            .collect();
        [
            square,
            vec![
                v2(-10.0, 7.0),
                v2(-10.0, 6.0),
                v2(10.0, 3.85),
                v2(15.0, 3.85),
                v2(20.0, 7.0),
            ],
            vec![
                v2(0.0, 0.0),
                v2(3.0, 0.0),
                v2(3.0, 3.0),
                v2(1.5, 1.0),
                v2(0.0, 3.0),
            ],
            circle,
            cut,
        ]
        .into_iter()
        .map(|v| Polygon::new(v).unwrap())
        .collect()
    }

    /// Walks that cross edges, pass corners and go through the polygons, in steps from a
    /// millimetre to a metre, each point searched through the sighting left by the one
    /// before: every answer is the full search's, bit for bit. Where the steps are a UAV's in
    /// a control period, most answers come from the sighting, and from under a third of the
    /// edges of a many-edged polygon. Where a sighting proves a point out of range, the full
    /// search agrees.
    #[test]
    fn a_sighting_answers_as_the_full_search_does() {
        for poly in polygons() {
            let (mut held, mut searched, mut looked_at, mut proved) = (0, 0, 0, 0);
            let mut skipped = 0;
            for (k, step) in [0.001, 0.02, 0.1, 1.0].into_iter().enumerate() {
                let (mut seen, mut scratch) = (Sighting::default(), Vec::new());
                // A second sighting, kept by what a UAV sensing 2 m around it asks.
                let mut sensing = Sighting::default();
                // A Lissajous figure over the polygon and a margin around it.
                let (lo, hi) = (poly.bbox_min, poly.bbox_max);
                let (c, half) = ((lo + hi) * 0.5, (hi - lo) * 0.5 + v2(2.0, 2.0));
                for n in 0..4000 {
                    let t = n as f64 * step / half.x.max(half.y) + k as f64;
                    let p = c + v2(half.x * t.sin(), half.y * (1.37 * t).sin());
                    let before = seen.clone();
                    let want = poly.closest(p);
                    // What the sighting proves beyond a range, the full search confirms.
                    for range in [0.5, 1.0, 2.0] {
                        if seen.holds(&poly, p) && seen.beyond(range) {
                            proved += 1;
                            assert!(!want.inside && want.distance > range, "{p:?} {range}");
                        }
                    }
                    match poly.sensed_seen(p, 2.0, &mut sensing, &mut scratch) {
                        Some(b) => assert_eq!(b, want, "{p:?}"),
                        None => {
                            assert!(!want.inside && want.distance > 2.0, "{p:?}");
                            skipped += 1;
                        }
                    }
                    let got = poly.closest_seen(p, &mut seen, &mut scratch);
                    assert_eq!(got.point.x.to_bits(), want.point.x.to_bits(), "{p:?}");
                    assert_eq!(got.point.y.to_bits(), want.point.y.to_bits(), "{p:?}");
                    assert_eq!(got, want, "{p:?}");
                    // A UAV at 2 m/s moves 4 cm in a 20 ms period.
                    if step <= 0.02 {
                        if seen == before {
                            held += 1;
                            looked_at += seen.candidates.len();
                        } else {
                            searched += 1;
                        }
                    }
                }
            }
            let n = poly.segments.len();
            // The walks go up to 2 m outside: some of their points are proved far.
            assert!(proved > 1000, "{n} edges: {proved} proved beyond");
            assert!(skipped > 1000, "{n} edges: {skipped} sensed nothing");
            assert!(
                held > 4 * searched,
                "{n} edges: held {held}, searched {searched}"
            );
            let mean = looked_at as f64 / held as f64;
            assert!(
                n < 16 || mean < n as f64 / 3.0,
                "{n} edges: {mean} looked at"
            );
        }
    }

    /// A sighting of one polygon never answers for another, even one with the same
    /// vertices; a point off in the distance or not finite is searched in full.
    #[test]
    fn a_sighting_is_of_one_polygon_and_one_neighbourhood() {
        let ps = polygons();
        let twin = Polygon::new(ps[0].vertices().to_vec()).unwrap();
        let p = v2(2.0, -1.0);
        let (mut seen, mut scratch) = (Sighting::default(), Vec::new());
        assert!(!seen.holds(&ps[0], p));
        ps[0].closest_seen(p, &mut seen, &mut scratch);
        assert!(seen.holds(&ps[0], p));
        assert!(seen.holds(&ps[0].clone(), p));
        assert!(!seen.holds(&twin, p));
        assert!(!seen.holds(&ps[1], p));
        assert!(!seen.holds(&ps[0], v2(2.0, -1.0 - MAX_REACH)));
        assert!(!seen.holds(&ps[0], v2(f64::NAN, -1.0)));
        let b = ps[0].closest_seen(v2(f64::NAN, 0.0), &mut seen, &mut scratch);
        assert!(b.distance.is_nan());
        assert!(!seen.holds(&ps[0], v2(f64::NAN, 0.0)));
        assert!(!seen.holds(&ps[0], p));
    }
}
