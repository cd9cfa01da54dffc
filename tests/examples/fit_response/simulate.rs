//! A model flown against a recorded run: the set-points as they were sent, the response's
//! step from the bundled simulator, and the velocity error against the telemetry.

use crate::data::{Run, SetPt};
use crate::model::Model;
use sitl_sim::vehicle::response::{Demand, ResponseState};

/// Integration step (s); shorter where a sample falls inside one, so that the state is
/// taken exactly at the sample times.
const DT: f64 = 0.005;

/// Simulated horizontal position and velocity at every sample time.
pub struct Trace {
    pub p: Vec<[f64; 2]>,
    pub v: Vec<[f64; 2]>,
}

/// What a set-point asks of the horizontal controller; unused fields (NaN in the CSV) count as
/// no position and zero velocity.
fn demand(sp: &SetPt) -> Demand {
    Demand {
        pos: sp.uses_pos().then(|| [sp.p[0], sp.p[1]]),
        vel: if sp.uses_vel() {
            [sp.v[0], sp.v[1]]
        } else {
            [0.0; 2]
        },
    }
}

/// Starts from the first sample's position and velocity, in equilibrium, and integrates up to
/// every later sample; the set-point in force is the latest one sent at least `delay` before.
pub fn simulate(m: &Model, run: &Run) -> Trace {
    let r = &m.r;
    let s0 = &run.samples[0];
    let mut p = [s0.p[0], s0.p[1]];
    let mut v = [s0.v[0], s0.v[1]];
    let mut state = ResponseState::settled(r, p, v);
    let mut out = Trace {
        p: Vec::with_capacity(run.samples.len()),
        v: Vec::with_capacity(run.samples.len()),
    };
    let mut isp = 0usize;
    let mut t = s0.t;
    for s in &run.samples {
        while t < s.t - 1e-9 {
            let h = DT.min(s.t - t);
            while isp + 1 < run.sps.len() && run.sps[isp + 1].t <= t - r.delay {
                isp += 1;
            }
            let a = state.step(r, demand(&run.sps[isp]), m.v_max, p, v, h);
            for i in 0..2 {
                v[i] += a[i] * h;
                p[i] += v[i] * h;
            }
            t += h;
        }
        out.p.push(p);
        out.v.push(v);
    }
    out
}

/// Sum of squared horizontal velocity errors and the number of samples.
fn sq_error(m: &Model, run: &Run) -> (f64, usize) {
    let tr = simulate(m, run);
    let se = run
        .samples
        .iter()
        .zip(&tr.v)
        .map(|(s, v)| (s.v[0] - v[0]).powi(2) + (s.v[1] - v[1]).powi(2))
        .sum();
    (se, run.samples.len())
}

/// RMS horizontal velocity error over all the samples of `runs` (m/s): what the fits minimise.
pub fn rms(m: &Model, runs: &[&Run]) -> f64 {
    let (se, n) = runs.iter().fold((0.0, 0), |(a, b), r| {
        let (s, k) = sq_error(m, r);
        (a + s, b + k)
    });
    (se / n.max(1) as f64).sqrt()
}
