//! The key moments of a run drawn on the map (as in the paper's trajectory figure): start,
//! V formed, entering the passage, inside it, re-formed, goal.
//!
//! They are found from the run's own samples and the scenario's geometry, so a flight gets
//! the same moments as a simulation.

use super::data::RunData;
use proto::{Vec2, World};

/// The V counts as formed when the mean follower distance to its slot is at most this
/// fraction of `d`.
pub const FORMED_FRACTION_OF_D: f64 = 0.1;

/// Gap widths within this factor of the narrowest one belong to the passage.
const PASSAGE_WIDTH_TOLERANCE: f64 = 1.05;

/// Sampling step along the start-goal line when looking for the passage (m).
const PASSAGE_PROBE_STEP: f64 = 0.05;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MomentKind {
    Start,
    Formed,
    Entering,
    Inside,
    Reformed,
    End,
}

impl MomentKind {
    pub fn label(self, reached_goal: bool) -> &'static str {
        match self {
            MomentKind::Start => "start",
            MomentKind::Formed => "V formed",
            MomentKind::Entering => "entering the passage",
            MomentKind::Inside => "inside the passage",
            MomentKind::Reformed => "V re-formed",
            MomentKind::End if reached_goal => "goal",
            MomentKind::End => "end (goal not reached)",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moment {
    pub kind: MomentKind,
    /// Index into the run's samples.
    pub sample: usize,
    pub step: u64,
    pub t: f64,
}

/// The narrowest part of the way, as distances along the start-goal line (m from the start).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Passage {
    pub s_in: f64,
    pub s_out: f64,
    /// Width of the narrowest gap (m).
    pub width: f64,
}

/// Finds the passage on the straight line from `start` to `goal`: where the gap between the
/// two nearest obstacles (the sum of the distances to them) is within 5 % of its minimum.
///
/// Gap, not clearance: next to a single flat wall the clearance is already minimal far before
/// the corridor begins. `None` with fewer than two obstacles.
pub fn find_passage(world: &World, start: Vec2, goal: Vec2) -> Option<Passage> {
    if world.obstacles.len() < 2 {
        return None;
    }
    let length = (goal - start).norm();
    if length <= 0.0 {
        return None;
    }
    let dir = (goal - start) / length;
    let probes = (length / PASSAGE_PROBE_STEP).ceil() as usize;
    let gaps: Vec<(f64, f64)> = (0..=probes)
        .filter_map(|k| {
            let s = (k as f64 * PASSAGE_PROBE_STEP).min(length);
            let p = start + dir * s;
            if world.inside_any(p) {
                return None;
            }
            let mut d: Vec<f64> = world
                .obstacles
                .iter()
                .map(|o| o.closest(p).distance)
                .collect();
            d.sort_by(f64::total_cmp);
            Some((s, d[0] + d[1]))
        })
        .collect();
    let (k_min, &(_, width)) = gaps
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.1.total_cmp(&b.1.1))?;
    let within = |k: usize| gaps[k].1 <= width * PASSAGE_WIDTH_TOLERANCE + 1e-9;
    let mut lo = k_min;
    while lo > 0 && within(lo - 1) {
        lo -= 1;
    }
    let mut hi = k_min;
    while hi + 1 < gaps.len() && within(hi + 1) {
        hi += 1;
    }
    Some(Passage {
        s_in: gaps[lo].0,
        s_out: gaps[hi].0,
        width,
    })
}

/// The key moments of `run`, in time order; a moment that did not happen is left out.
pub fn key_moments(run: &RunData) -> Vec<Moment> {
    let sc = &run.scenario;
    let last = run.metrics.len().saturating_sub(1);
    let at = |kind, sample: usize| Moment {
        kind,
        sample,
        step: run.metrics[sample].step,
        t: run.metrics[sample].t,
    };
    let formed_tol = FORMED_FRACTION_OF_D * sc.params.d;
    let formed =
        |from: usize, to: usize| (from..to).find(|&k| run.metrics[k].formation_error <= formed_tol);

    let mut out = vec![at(MomentKind::Start, 0)];
    let axis_start = sc.start_center;
    let dir = (sc.goal - axis_start).try_normalize(1e-12);
    let passage = find_passage(&sc.world, axis_start, sc.goal);
    match (passage, dir) {
        (Some(p), Some(dir)) => {
            let along = |q: Vec2| (q - axis_start).dot(&dir);
            let entering = (0..=last).find(|&k| run.leader(k).is_some_and(|q| along(q) >= p.s_in));
            if let Some(f) = formed(1, entering.unwrap_or(last + 1)) {
                out.push(at(MomentKind::Formed, f));
            }
            if let Some(e) = entering {
                out.push(at(MomentKind::Entering, e));
                let middle = 0.5 * (p.s_in + p.s_out);
                if let Some(i) =
                    (e..=last).find(|&k| run.leader(k).is_some_and(|q| along(q) >= middle))
                {
                    out.push(at(MomentKind::Inside, i));
                }
                // Re-formed: the whole formation is out of the passage and back in its V.
                if let Some(clear) =
                    (e..=last).find(|&k| run.formation(k).iter().all(|&(_, q)| along(q) > p.s_out))
                    && let Some(r) = formed(clear, last + 1)
                {
                    out.push(at(MomentKind::Reformed, r));
                }
            }
        }
        _ => {
            if let Some(f) = formed(1, last + 1) {
                out.push(at(MomentKind::Formed, f));
            }
        }
    }
    if last > 0 && out.last().is_some_and(|m| m.sample < last) {
        out.push(at(MomentKind::End, last));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::v2;
    use proto::world::narrow_passage;

    #[test]
    fn the_published_corridor_is_found_where_it_is() {
        let world = World::new(narrow_passage(0.7));
        let p = find_passage(&world, v2(-20.0, 3.5), v2(22.0, 3.5)).unwrap();
        // The corridor spans x in [10, 15], i.e. 30..35 m from the start; the sloped upper
        // wall comes within 5 % of the width a little before x = 10, and the corners at x = 15
        // keep the gap within 5 % a few centimetres past it.
        assert!((p.width - 0.7).abs() < 1e-9, "{p:?}");
        assert!(p.s_in > 29.0 && p.s_in <= 30.0, "{p:?}");
        assert!((p.s_out - 35.0).abs() < 0.2, "{p:?}");
    }

    #[test]
    fn a_wider_corridor_moves_nothing_but_the_width() {
        let world = World::new(narrow_passage(1.2));
        let p = find_passage(&world, v2(-20.0, 3.5), v2(22.0, 3.5)).unwrap();
        assert!((p.width - 1.2).abs() < 1e-9, "{p:?}");
        assert!(p.s_in > 28.0 && p.s_in <= 30.0, "{p:?}");
        assert!((p.s_out - 35.0).abs() < 0.2, "{p:?}");
    }

    #[test]
    fn no_passage_without_two_obstacles() {
        let world = World::new(vec![proto::Obstacle::Circle {
            center: v2(0.0, 0.0),
            radius: 1.0,
        }]);
        assert_eq!(find_passage(&world, v2(-5.0, 0.5), v2(5.0, 0.5)), None);
    }
}
