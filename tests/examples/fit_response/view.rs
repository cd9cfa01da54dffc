//! One run seen through the measurement or through a model's simulation, and the queries the
//! figures are made of.

use crate::data::{Run, SetPt};
use crate::model::Model;
use crate::simulate::simulate;

/// A view of one run with velocities and positions from the measurement or from a model.
pub struct View<'a> {
    pub run: &'a Run,
    /// Horizontal position and velocity at each sample.
    pub p: Vec<[f64; 2]>,
    pub v: Vec<[f64; 2]>,
}

impl<'a> View<'a> {
    pub fn measured(run: &'a Run) -> Self {
        View {
            run,
            p: run.samples.iter().map(|s| [s.p[0], s.p[1]]).collect(),
            v: run.samples.iter().map(|s| [s.v[0], s.v[1]]).collect(),
        }
    }

    pub fn model(run: &'a Run, m: &Model) -> Self {
        let tr = simulate(m, run);
        View {
            run,
            p: tr.p,
            v: tr.v,
        }
    }

    /// Time of sample `i`.
    pub fn t(&self, i: usize) -> f64 {
        self.run.samples[i].t
    }

    /// Time of the first set-point of phase `seg`.
    pub fn seg_start(&self, seg: &str) -> Option<f64> {
        self.run.sps.iter().find(|s| s.seg == seg).map(|s| s.t)
    }

    /// The first set-point of phase `seg`.
    pub fn first_sp(&self, seg: &str) -> Option<&SetPt> {
        self.run.sps.iter().find(|s| s.seg == seg)
    }

    /// First sample time at or after `from` where `pred(v)` holds, relative to `from`.
    pub fn first_after(&self, from: f64, pred: impl Fn(&[f64; 2]) -> bool) -> Option<f64> {
        (0..self.v.len())
            .find(|&i| self.t(i) >= from && pred(&self.v[i]))
            .map(|i| self.t(i) - from)
    }

    /// Velocity component `axis` at time `t` (latest sample at or before).
    pub fn v_at(&self, t: f64, axis: usize) -> f64 {
        let i = self
            .run
            .samples
            .partition_point(|s| s.t <= t)
            .saturating_sub(1);
        self.v[i][axis]
    }

    /// Largest |dv/dt| (m/s^2, over +-2 samples) of component `axis` in [a, b).
    pub fn peak_acc(&self, a: f64, b: f64, axis: usize) -> f64 {
        let mut best: f64 = 0.0;
        for i in 2..self.v.len().saturating_sub(2) {
            let t = self.t(i);
            if t < a || t >= b {
                continue;
            }
            let dt = self.t(i + 2) - self.t(i - 2);
            if dt > 0.0 {
                best = best.max(((self.v[i + 2][axis] - self.v[i - 2][axis]) / dt).abs());
            }
        }
        best
    }

    /// Reference position at time `t`: the latest set-point, advanced by its velocity.
    pub fn p_ref(&self, t: f64) -> Option<[f64; 2]> {
        let k = self.run.sps.partition_point(|s| s.t <= t);
        let sp = &self.run.sps[k.checked_sub(1)?];
        if !sp.uses_pos() {
            return None;
        }
        let dt = t - sp.t;
        let ff = |i: usize| if sp.uses_vel() { sp.v[i] * dt } else { 0.0 };
        Some([sp.p[0] + ff(0), sp.p[1] + ff(1)])
    }

    /// Tracking error |p - p_ref| statistics (mean, p95, max) over [a, b).
    pub fn tracking(&self, a: f64, b: f64) -> Stats {
        let e: Vec<f64> = (0..self.p.len())
            .filter(|&i| self.t(i) >= a && self.t(i) < b)
            .filter_map(|i| {
                let r = self.p_ref(self.t(i))?;
                Some((self.p[i][0] - r[0]).hypot(self.p[i][1] - r[1]))
            })
            .collect();
        Stats::of(e)
    }

    /// Mean signed error p - p_ref on `axis` over [a, b).
    pub fn mean_offset(&self, a: f64, b: f64, axis: usize) -> f64 {
        let e: Vec<f64> = (0..self.p.len())
            .filter(|&i| self.t(i) >= a && self.t(i) < b)
            .filter_map(|i| Some(self.p[i][axis] - self.p_ref(self.t(i))?[axis]))
            .collect();
        e.iter().sum::<f64>() / e.len().max(1) as f64
    }
}

#[derive(Clone, Copy, Debug, Default)]
pub struct Stats {
    pub mean: f64,
    pub p95: f64,
    pub max: f64,
}

impl Stats {
    /// Of the values in `e` (zeros if there are none).
    pub fn of(mut e: Vec<f64>) -> Stats {
        if e.is_empty() {
            return Stats::default();
        }
        e.sort_by(f64::total_cmp);
        let n = e.len();
        Stats {
            mean: e.iter().sum::<f64>() / n as f64,
            p95: e[((n as f64 * 0.95) as usize).min(n - 1)],
            max: e[n - 1],
        }
    }
}
