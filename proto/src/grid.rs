//! Uniform-grid neighbour queries, so a control step stays near O(n) for large swarms.

use crate::geom::Vec2;
use crate::world::Gate;
use rustc_hash::FxHashMap;

/// Points bucketed into square cells at least as large as the query radius, so every
/// neighbour within the radius lies in the 3 x 3 block of cells around a point.
///
/// The points are kept sorted by cell, column-major, with their positions inline: the three
/// cells of a block's column are one contiguous run, so a query reads memory in order
/// instead of gathering scattered positions.
#[derive(Clone, Debug, Default)]
pub struct NeighbourGrid {
    cell: f64,
    /// Sorted by (key, index).
    entries: Vec<Entry>,
    /// Cell key to its range in `entries`.
    cells: FxHashMap<u64, (u32, u32)>,
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    key: u64,
    index: u32,
    p: Vec2,
}

#[inline]
fn cell_coord(v: f64, inv_cell: f64) -> i32 {
    // `as` saturates, and maps NaN to 0: a query is then merely slower, never wrong.
    (v * inv_cell).floor() as i32
}

/// Orders cells by column, then row, as signed numbers (biased, so -1 sorts before 0).
#[inline]
fn key(cx: i32, cy: i32) -> u64 {
    let bias = |c: i32| (c as i64 - i32::MIN as i64) as u64;
    (bias(cx) << 32) | bias(cy)
}

/// The cell of a [`key`].
#[inline]
fn unkey(k: u64) -> (i32, i32) {
    let unbias = |b: u64| (b as i64 + i32::MIN as i64) as i32;
    (unbias(k >> 32), unbias(k & 0xffff_ffff))
}

impl NeighbourGrid {
    /// A grid for queries up to `radius`. The cell is a hair larger than the radius so a
    /// rounding error in `floor` can never put a neighbour two cells away.
    pub fn new(radius: f64) -> Self {
        assert!(
            radius > 0.0 && radius.is_finite(),
            "grid radius must be positive"
        );
        Self {
            cell: radius * (1.0 + 1e-9) + 1e-12,
            ..Self::default()
        }
    }

    pub fn rebuild(&mut self, positions: &[Vec2]) {
        let inv = 1.0 / self.cell;
        self.entries.clear();
        self.entries
            .extend(positions.iter().enumerate().map(|(i, &p)| Entry {
                key: key(cell_coord(p.x, inv), cell_coord(p.y, inv)),
                index: i as u32,
                p,
            }));
        self.entries.sort_unstable_by_key(|e| (e.key, e.index));
        self.cells.clear();
        let mut start = 0usize;
        while start < self.entries.len() {
            let k = self.entries[start].key;
            let mut end = start + 1;
            while end < self.entries.len() && self.entries[end].key == k {
                end += 1;
            }
            self.cells.insert(k, (start as u32, end as u32));
            start = end;
        }
    }

    /// Indices `j != i` with `|p_j - p_i|` admitted by `gate` against `radius`, ascending.
    ///
    /// Ascending order makes every sum over neighbours add in the same order as a brute-force
    /// loop, so results are bit-identical to it. `radius` must not exceed the grid's.
    pub fn neighbours(
        &self,
        positions: &[Vec2],
        i: usize,
        radius: f64,
        gate: Gate,
        out: &mut Vec<usize>,
    ) {
        out.clear();
        let p = positions[i];
        let inv = 1.0 / self.cell;
        let cx = cell_coord(p.x, inv);
        let cy = cell_coord(p.y, inv);
        // Squared distances clearly beyond the radius are refused without a square root;
        // the rest get the exact test the brute force applies.
        let far = radius * radius * (1.0 + 1e-9);
        let mut last_column = None;
        for dx in -1..=1 {
            let column = cx.saturating_add(dx);
            if last_column == Some(column) {
                continue;
            }
            last_column = Some(column);
            let cell = |dy: i32| self.cells.get(&key(column, cy.saturating_add(dy)));
            let (below, at, above) = (cell(-1), cell(0), cell(1));
            let Some(&(start, _)) = below.or(at).or(above) else {
                continue;
            };
            let Some(&(_, end)) = above.or(at).or(below) else {
                continue;
            };
            for e in &self.entries[start as usize..end as usize] {
                let j = e.index as usize;
                let d = e.p - p;
                if j == i || d.x * d.x + d.y * d.y > far {
                    continue;
                }
                if gate.admits(d.norm(), radius) {
                    out.push(j);
                }
            }
        }
        out.sort_unstable();
    }

    /// Calls `f(i, j, distance)` once for every pair `i < j` closer than `radius` (strictly),
    /// in no particular order. Each cell meets itself and the four cells after it (one above,
    /// three in the next column), so a pair is looked at once, where a query per point looks
    /// at it twice and sorts. The distance is the brute force's `|p_i - p_j|`, bit for bit.
    /// `radius` must not exceed the grid's.
    pub fn for_each_pair(&self, radius: f64, mut f: impl FnMut(usize, usize, f64)) {
        let far = radius * radius * (1.0 + 1e-9);
        let mut meet = |a: &Entry, b: &Entry| {
            let d = b.p - a.p;
            if d.x * d.x + d.y * d.y > far {
                return;
            }
            let n = d.norm();
            if n < radius {
                let (i, j) = (a.index as usize, b.index as usize);
                f(i.min(j), i.max(j), n);
            }
        };
        let run = |column: i32, rows: std::ops::RangeInclusive<i32>| {
            let mut cells = rows.filter_map(|cy| self.cells.get(&key(column, cy)));
            let first = cells.next()?;
            let last = cells.next_back().unwrap_or(first);
            Some(&self.entries[first.0 as usize..last.1 as usize])
        };
        let mut start = 0;
        while start < self.entries.len() {
            let k = self.entries[start].key;
            let end = self.entries[start..]
                .iter()
                .position(|e| e.key != k)
                .map_or(self.entries.len(), |n| start + n);
            let here = &self.entries[start..end];
            let (cx, cy) = unkey(k);
            for (n, a) in here.iter().enumerate() {
                for b in &here[n + 1..] {
                    meet(a, b);
                }
            }
            let above = run(cx, cy.saturating_add(1)..=cy.saturating_add(1));
            // A saturated coordinate is its own neighbour: that cell was met above already.
            let next = (cx != i32::MAX)
                .then(|| run(cx + 1, cy.saturating_sub(1)..=cy.saturating_add(1)))
                .flatten();
            for other in [above, next].into_iter().flatten() {
                if std::ptr::eq(other.as_ptr(), here.as_ptr()) {
                    continue;
                }
                for a in here {
                    for b in other {
                        meet(a, b);
                    }
                }
            }
            start = end;
        }
    }
}

/// The brute-force reference the grid must agree with.
pub fn neighbours_brute_force(positions: &[Vec2], i: usize, radius: f64, gate: Gate) -> Vec<usize> {
    let p = positions[i];
    (0..positions.len())
        .filter(|&j| j != i && gate.admits((positions[j] - p).norm(), radius))
        .collect()
}

/// Every pair `(i, j)`, `i < j`, closer than `radius` (strictly), in ascending order.
///
/// Collision detection in the simulator and in run metrics; a grid keeps it near O(n).
pub fn pairs_within(positions: &[Vec2], radius: f64, out: &mut Vec<(usize, usize)>) {
    out.clear();
    if positions.len() <= BRUTE_FORCE_MAX {
        for i in 0..positions.len() {
            for j in i + 1..positions.len() {
                if (positions[i] - positions[j]).norm() < radius {
                    out.push((i, j));
                }
            }
        }
        return;
    }
    let mut grid = NeighbourGrid::new(radius);
    grid.rebuild(positions);
    grid.for_each_pair(radius, |i, j, _| out.push((i, j)));
    out.sort_unstable();
}

/// Smallest distance between any two points (infinite for fewer than two).
pub fn min_pair_distance(positions: &[Vec2], hint_radius: f64) -> f64 {
    let brute = |ps: &[Vec2]| {
        let mut m = f64::INFINITY;
        for i in 0..ps.len() {
            for j in i + 1..ps.len() {
                m = m.min((ps[i] - ps[j]).norm());
            }
        }
        m
    };
    if positions.len() <= BRUTE_FORCE_MAX {
        return brute(positions);
    }
    // The closest pair is usually within the hint (the sensing range): search the grid,
    // and fall back to brute force only when no pair is that close.
    let mut grid = NeighbourGrid::new(hint_radius);
    grid.rebuild(positions);
    let mut m = f64::INFINITY;
    grid.for_each_pair(hint_radius, |_, _, d| m = m.min(d));
    if m.is_finite() { m } else { brute(positions) }
}

/// A superset of the pairs closer than `radius`, kept across calls while the points move
/// little (a Verlet list): the pairs within `radius + skin` when the list was built stay a
/// superset until some point has moved `skin / 2` from where it was then, since two points
/// closer than `radius` now were closer than `radius + skin` at the build. A referee that looks
/// at slowly moving points often (the SITL's collision monitor, 100 times a second) builds a
/// grid every few dozen looks instead of every look.
#[derive(Clone, Debug)]
pub struct NearPairs {
    radius: f64,
    skin: f64,
    /// Where the points were when `pairs` was built.
    reference: Vec<Vec2>,
    pairs: Vec<(usize, usize)>,
    builds: u64,
}

impl NearPairs {
    pub fn new(radius: f64, skin: f64) -> Self {
        assert!(
            radius > 0.0 && radius.is_finite() && skin >= 0.0 && skin.is_finite(),
            "near-pair radius must be positive and the skin finite"
        );
        Self {
            radius,
            skin,
            reference: Vec::new(),
            pairs: Vec::new(),
            builds: 0,
        }
    }

    /// Pairs `(i, j)`, `i < j`, ascending, among which is every pair of `positions` closer
    /// than the radius (the caller measures them).
    pub fn candidates(&mut self, positions: &[Vec2]) -> &[(usize, usize)] {
        // A hair under half the skin, so rounding in the distances cannot lose a pair.
        let half = 0.5 * self.skin * (1.0 - 1e-9);
        let moved_far = |(p, r): (&Vec2, &Vec2)| {
            let d = p - r;
            let m2 = d.x * d.x + d.y * d.y;
            // A NaN position counts as moved, and rebuilds.
            m2 > half * half || m2.is_nan()
        };
        if positions.len() != self.reference.len()
            || positions.iter().zip(&self.reference).any(moved_far)
        {
            self.reference.clear();
            self.reference.extend_from_slice(positions);
            pairs_within(positions, self.radius + self.skin, &mut self.pairs);
            self.builds += 1;
        }
        &self.pairs
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// How many times the list was built.
    pub fn builds(&self) -> u64 {
        self.builds
    }
}

/// Below this many points a double loop beats building a grid.
const BRUTE_FORCE_MAX: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::v2;
    use proptest::prelude::*;

    #[test]
    fn finds_exactly_at_radius_with_inclusive_gate() {
        let ps = vec![
            v2(0.0, 0.0),
            v2(2.0, 0.0),
            v2(0.0, -2.0),
            v2(2.0000001, 0.0),
        ];
        let mut g = NeighbourGrid::new(2.0);
        g.rebuild(&ps);
        let mut out = Vec::new();
        g.neighbours(&ps, 0, 2.0, Gate::Inclusive, &mut out);
        assert_eq!(out, vec![1, 2]);
        g.neighbours(&ps, 0, 2.0, Gate::Strict, &mut out);
        assert!(out.is_empty());
    }

    /// Every pair closer than `radius`, ascending, and the closest distance, by a double loop.
    fn brute_pairs(ps: &[Vec2], radius: f64) -> (Vec<(usize, usize)>, f64) {
        let (mut pairs, mut m) = (Vec::new(), f64::INFINITY);
        for i in 0..ps.len() {
            for j in i + 1..ps.len() {
                let d = (ps[i] - ps[j]).norm();
                m = m.min(d);
                if d < radius {
                    pairs.push((i, j));
                }
            }
        }
        (pairs, m)
    }

    #[test]
    fn pairs_and_min_distance_agree_with_brute_force_for_large_n() {
        let ps: Vec<Vec2> = (0..300)
            .map(|k| {
                v2(
                    (k as f64 * 1.618).fract() * 40.0,
                    (k as f64 * 2.9).fract() * 40.0,
                )
            })
            .collect();
        let mut pairs = Vec::new();
        pairs_within(&ps, 0.5, &mut pairs);
        let (brute, m) = brute_pairs(&ps, 0.5);
        assert_eq!(pairs, brute);
        assert_eq!(min_pair_distance(&ps, 2.0), m);
        assert_eq!(min_pair_distance(&ps, 1e-6), m);
    }

    proptest! {
        #[test]
        fn grid_equals_brute_force(
            pts in prop::collection::vec((-30.0f64..30.0, -30.0f64..30.0), 1..120),
            snap in any::<bool>(),
            inclusive in any::<bool>(),
        ) {
            // Snapping to a 0.5 m lattice produces many pairs at exactly the radius.
            let ps: Vec<Vec2> = pts
                .iter()
                .map(|&(x, y)| if snap { v2((x * 2.0).round() / 2.0, (y * 2.0).round() / 2.0) } else { v2(x, y) })
                .collect();
            let gate = if inclusive { Gate::Inclusive } else { Gate::Strict };
            let mut g = NeighbourGrid::new(2.0);
            g.rebuild(&ps);
            let mut out = Vec::new();
            for i in 0..ps.len() {
                g.neighbours(&ps, i, 2.0, gate, &mut out);
                prop_assert_eq!(&out, &neighbours_brute_force(&ps, i, 2.0, gate));
            }
        }

        /// Pairs from the grid's half stencil are the brute force's, in its order, with its
        /// closest distance bit for bit: crowded clusters, lattices with pairs at exactly the
        /// radius, and far-apart points in cells at the ends of the coordinate range.
        #[test]
        fn grid_pairs_equal_brute_force(
            pts in prop::collection::vec((-12.0f64..12.0, -12.0f64..12.0), 65..160),
            snap in any::<bool>(),
            far in any::<bool>(),
        ) {
            let mut ps: Vec<Vec2> = pts
                .iter()
                .map(|&(x, y)| if snap { v2((x * 2.0).round() / 2.0, (y * 2.0).round() / 2.0) } else { v2(x, y) })
                .collect();
            if far {
                ps[0] = v2(1e300, -1e300);
                ps[1] = v2(1e300, 1e300);
                ps[2] = v2(-1e300, 1e300);
            }
            let (brute, m) = brute_pairs(&ps, 2.0);
            let mut pairs = Vec::new();
            pairs_within(&ps, 2.0, &mut pairs);
            prop_assert_eq!(&pairs, &brute);
            prop_assert_eq!(min_pair_distance(&ps, 2.0).to_bits(), m.to_bits());
        }
    }

    proptest! {
        /// Points drifting at random constant velocities: the candidates always hold every
        /// pair closer than the radius, and the list is rebuilt far less often than asked.
        #[test]
        fn near_pairs_hold_every_close_pair(
            start in prop::collection::vec((-5.0f64..5.0, -5.0f64..5.0, -0.03f64..0.03, -0.03f64..0.03), 70..120),
        ) {
            let mut ps: Vec<Vec2> = start.iter().map(|&(x, y, _, _)| v2(x, y)).collect();
            let mut near = NearPairs::new(1.0, 0.5);
            let steps = 60;
            for _ in 0..steps {
                for (p, &(_, _, dx, dy)) in ps.iter_mut().zip(&start) {
                    *p += v2(dx, dy);
                }
                let (want, _) = brute_pairs(&ps, 1.0);
                let got = near.candidates(&ps).to_vec();
                prop_assert!(got.windows(2).all(|w| w[0] < w[1]));
                for pair in &want {
                    prop_assert!(got.binary_search(pair).is_ok(), "{:?} missing", pair);
                }
            }
            // At most 0.03 * sqrt(2) m a step: at least 5 steps between builds.
            prop_assert!(near.builds() <= 1 + steps / 5, "{} builds", near.builds());
        }
    }
}
