//! Grid-search fits and the model structures they are run on.

use crate::data::Run;
use crate::model::{INF, Model};
use crate::simulate::rms;
use sitl_sim::vehicle::response::Response;

/// A model structure: fixed parameters, those fitted on the velocity experiments, then those
/// fitted on the position experiments.
pub struct Family {
    pub name: &'static str,
    pub base: Model,
    pub free: Vec<(&'static str, Vec<f64>)>,
    pub pos_free: Vec<(&'static str, Vec<f64>)>,
}

/// The position gain's coarse grid, shared by every family.
pub fn kpos_grid() -> (&'static str, Vec<f64>) {
    ("kpos", vec![0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0])
}

/// First-order (the SITL's generic structure, refitted), PI loop on drag (PX4) and jerk-limited
/// shaper (ArduPilot).
pub fn families() -> Vec<Family> {
    let delay = vec![0.0, 0.04, 0.08, 0.12, 0.16, 0.2, 0.3];
    let kv = vec![0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0];
    let tau = vec![0.0, 0.05, 0.1, 0.2, 0.3];
    let off = Model::OFF;
    vec![
        Family {
            name: "first-order",
            base: off,
            free: vec![
                ("delay", delay.clone()),
                ("kv", kv.clone()),
                ("a_max", vec![1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 6.0, INF]),
            ],
            pos_free: vec![kpos_grid()],
        },
        Family {
            name: "PI-drag",
            base: Model {
                r: Response {
                    a_max: 10.0,
                    ..off.r
                },
                ..off
            },
            free: vec![
                ("delay", delay.clone()),
                ("kv", kv.clone()),
                ("ki", vec![0.0, 0.2, 0.4, 0.8, 1.5]),
                ("drag", vec![0.0, 0.25, 0.5, 1.0, 1.5]),
                ("tau", tau.clone()),
            ],
            pos_free: vec![kpos_grid()],
        },
        Family {
            name: "shaped",
            base: off,
            free: vec![
                ("delay", delay),
                ("shape_a", vec![1.5, 2.0, 2.5, 3.0, 4.0]),
                ("shape_j", vec![2.0, 3.0, 5.0, 8.0, 12.0]),
                ("kv", vec![1.0, 2.0, 3.0, 4.0, 6.0, 8.0]),
                ("tau", vec![0.0, 0.05, 0.1, 0.2, 0.3]),
            ],
            pos_free: vec![kpos_grid(), ("kt", vec![0.0, 0.5, 1.0, 1.5, 2.0])],
        },
    ]
}

/// Grid search over `free` (name, coarse grid), then four rounds of local 3^k refinement with
/// halving steps around the best point. Returns the best model and its RMS.
pub fn fit(base: Model, free: &[(&str, Vec<f64>)], runs: &[&Run]) -> (Model, f64) {
    let mut best = base;
    let mut best_e = INF;
    let mut idx = vec![0usize; free.len()];
    'grid: loop {
        let mut m = base;
        for (k, (name, grid)) in free.iter().enumerate() {
            m.set(name, grid[idx[k]]);
        }
        let e = rms(&m, runs);
        if e < best_e {
            best_e = e;
            best = m;
        }
        for k in 0..free.len() {
            idx[k] += 1;
            if idx[k] < free[k].1.len() {
                continue 'grid;
            }
            idx[k] = 0;
        }
        break;
    }
    // Local refinement: step = half the coarse spacing around the best value.
    let mut steps: Vec<f64> = free
        .iter()
        .map(|(name, grid)| {
            let b = best.get(name);
            if b.is_infinite() {
                return 0.0;
            }
            let finite: Vec<f64> = grid.iter().copied().filter(|x| x.is_finite()).collect();
            let mut d = INF;
            for w in finite.windows(2) {
                d = d.min((w[1] - w[0]).abs());
            }
            if d.is_finite() { d / 2.0 } else { 0.0 }
        })
        .collect();
    for _ in 0..4 {
        let center = best;
        let n = free.len();
        let total = 3usize.pow(n as u32);
        for code in 0..total {
            let mut m = center;
            let mut c = code;
            for (k, (name, _)) in free.iter().enumerate() {
                let off = (c % 3) as f64 - 1.0;
                c /= 3;
                let x = center.get(name) + off * steps[k];
                if x.is_finite() {
                    m.set(name, x.max(0.0));
                }
            }
            let e = rms(&m, runs);
            if e < best_e {
                best_e = e;
                best = m;
            }
        }
        for s in &mut steps {
            *s /= 2.0;
        }
    }
    (best, best_e)
}
