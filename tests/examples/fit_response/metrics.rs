//! The figures of each experiment's response, computed the same way on the measurement and
//! on a model.

use crate::model::INF;
use crate::view::View;

/// Step figures: (amplitude, t10, t90, rise 10-90, overshoot %, value at the end of the hold
/// / amplitude, peak acceleration, stop time to 10 %).
pub struct StepFig {
    pub amp: f64,
    pub t10: Option<f64>,
    pub t90: Option<f64>,
    pub overshoot: f64,
    pub end_ratio: f64,
    pub peak_acc: f64,
    pub stop90: Option<f64>,
}

pub fn step_fig(w: &View) -> Option<StepFig> {
    let sp = w.first_sp("step")?;
    let ts = sp.t;
    let amp = sp.v[0];
    let tstop = w.seg_start("stop")?;
    let t10 = w.first_after(ts, |v| v[0] >= 0.1 * amp);
    let t90 = w.first_after(ts, |v| v[0] >= 0.9 * amp);
    let max = (0..w.v.len())
        .filter(|&i| w.t(i) >= ts && w.t(i) < tstop + 0.5)
        .map(|i| w.v[i][0])
        .fold(f64::MIN, f64::max);
    Some(StepFig {
        amp,
        t10,
        t90,
        overshoot: (max / amp - 1.0) * 100.0,
        end_ratio: w.v_at(tstop, 0) / amp,
        peak_acc: w.peak_acc(ts, ts + 3.0, 0),
        stop90: w.first_after(tstop, |v| v[0] <= 0.1 * amp),
    })
}

/// Reversal figures: (speed before, time to cross 0, time to -1.8, min speed, peak decel,
/// speed at the end of the -2 phase).
pub struct RevFig {
    pub before: f64,
    pub cross: Option<f64>,
    pub to_m18: Option<f64>,
    pub min: f64,
    pub peak_acc: f64,
    pub end: f64,
}

pub fn reversal_fig(w: &View) -> Option<RevFig> {
    let tr = w.seg_start("west")?;
    let tstop = w.seg_start("stop")?;
    let min = (0..w.v.len())
        .filter(|&i| w.t(i) >= tr && w.t(i) < tstop)
        .map(|i| w.v[i][1])
        .fold(f64::MAX, f64::min);
    Some(RevFig {
        before: w.v_at(tr, 1),
        cross: w.first_after(tr, |v| v[1] <= 0.0),
        to_m18: w.first_after(tr, |v| v[1] <= -1.8),
        min,
        peak_acc: w.peak_acc(tr, tr + 3.0, 1),
        end: w.v_at(tstop, 1),
    })
}

/// Gain and phase lag (deg) of the lateral velocity for the sine phase `seg` of `period` s,
/// skipping the first period.
pub fn sine_fig(w: &View, seg: &str, period: f64) -> Option<(f64, f64)> {
    let t0 = w.seg_start(seg)?;
    let t1 = w.run.sps.iter().rev().find(|s| s.seg == seg).map(|s| s.t)?;
    let om = 2.0 * std::f64::consts::PI / period;
    // Least squares of vy on [sin, cos, 1].
    let mut ata = [[0.0; 3]; 3];
    let mut atb = [0.0; 3];
    for i in 0..w.v.len() {
        let t = w.t(i);
        if t < t0 + period || t > t1 {
            continue;
        }
        let x = [(om * (t - t0)).sin(), (om * (t - t0)).cos(), 1.0];
        for r in 0..3 {
            for c in 0..3 {
                ata[r][c] += x[r] * x[c];
            }
            atb[r] += x[r] * w.v[i][1];
        }
    }
    let s = solve3(ata, atb)?;
    let amp = w
        .run
        .sps
        .iter()
        .filter(|s| s.seg == seg)
        .map(|s| s.v[1].abs())
        .fold(0.0, f64::max);
    let gain = s[0].hypot(s[1]) / amp;
    let mut lag = -s[1].atan2(s[0]).to_degrees();
    if lag < -90.0 {
        lag += 360.0;
    }
    Some((gain, lag))
}

/// Solves `a x = b` (Gauss-Jordan with partial pivoting); `None` if `a` is singular.
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    for c in 0..3 {
        let piv = (c..3).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, piv);
        b.swap(c, piv);
        for r in 0..3 {
            if r != c {
                let f = a[r][c] / a[c][c];
                let pivot_row = a[c];
                for (x, p) in a[r].iter_mut().zip(pivot_row) {
                    *x -= f * p;
                }
                b[r] -= f * b[c];
            }
        }
    }
    Some([b[0] / a[0][0], b[1] / a[1][1], b[2] / a[2][2]])
}

/// Position step figures: distance (m), times to 10 % and 90 % of it and to settle within
/// 0.1 m of the target (s), overshoot (%).
pub struct PosStepFig {
    pub dist: f64,
    pub t10: Option<f64>,
    pub t90: Option<f64>,
    pub overshoot: f64,
    pub settle: Option<f64>,
}

pub fn pos_step_fig(w: &View, seg: &str) -> Option<PosStepFig> {
    let k = w.run.sps.iter().position(|s| s.seg == seg)?;
    let ts = w.run.sps[k].t;
    let target = [w.run.sps[k].p[0], w.run.sps[k].p[1]];
    let prev = if k > 0 {
        [w.run.sps[k - 1].p[0], w.run.sps[k - 1].p[1]]
    } else {
        return None;
    };
    let d = [target[0] - prev[0], target[1] - prev[1]];
    let dist = d[0].hypot(d[1]);
    let u = [d[0] / dist, d[1] / dist];
    let tend = w
        .run
        .sps
        .iter()
        .skip(k)
        .find(|s| s.seg != seg)
        .map_or(INF, |s| s.t);
    let idx: Vec<usize> = (0..w.p.len())
        .filter(|&i| w.t(i) >= ts && w.t(i) < tend)
        .collect();
    let prog = |i: usize| ((w.p[i][0] - prev[0]) * u[0] + (w.p[i][1] - prev[1]) * u[1]) / dist;
    let t10 = idx.iter().find(|&&i| prog(i) >= 0.1).map(|&i| w.t(i) - ts);
    let t90 = idx.iter().find(|&&i| prog(i) >= 0.9).map(|&i| w.t(i) - ts);
    let over = idx.iter().map(|&i| prog(i)).fold(f64::MIN, f64::max);
    let err = |i: usize| (w.p[i][0] - target[0]).hypot(w.p[i][1] - target[1]);
    let last_out = idx.iter().rev().find(|&&i| err(i) > 0.1);
    let settle = match last_out {
        None => Some(0.0),
        Some(&i) if i == *idx.last()? => None,
        Some(&i) => Some(w.t(i + 1) - ts),
    };
    Some(PosStepFig {
        dist,
        t10,
        t90,
        overshoot: (over - 1.0) * 100.0,
        settle,
    })
}
