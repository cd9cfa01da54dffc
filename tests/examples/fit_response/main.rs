//! Response figures and model fits for the CSVs that the `identify` example records (see
//! docs/identification.md).
//!
//! ```text
//! # figures, grid-search fits and residuals for every flavour found in the directory (markdown):
//! cargo run -p integration-tests --release --example fit_response -- [--dir docs/identification]
//! # one candidate model simulated on the given CSVs: RMS velocity error per file
//! cargo run -p integration-tests --release --example fit_response -- \
//!     --eval delay=0.1,kv=2,a_max=3 docs/identification/px4-a1.csv ...
//! # measured and simulated velocity and position at every sample of one CSV (CSV out)
//! cargo run -p integration-tests --release --example fit_response -- \
//!     --trace delay=0.1,kv=2,a_max=3 docs/identification/px4-d1.csv
//! ```
//!
//! The model (horizontal axes; a simulator can reproduce it step by step):
//!
//! 1. the set-point in force is the latest one sent at least `delay` seconds ago;
//! 2. the commanded velocity is its velocity, plus `kpos * (p_sp - p)` when it carries a
//!    position (norm limited to `v_max`);
//! 3. optionally (`shape_a`, `shape_j` finite) a jerk-limited kinematic shaper, ArduPilot's
//!    `shape_vel_accel_xy`, turns it into a reference `(p_r, v_r, a_r)`: a
//!    square-root controller of gain `shape_j / shape_a` on the velocity error, acceleration
//!    limited to `shape_a`, its rate of change to `shape_j`. Position targets are then shaped as
//!    in `shape_pos_vel_accel_xy` (4.5): `p` in step 2 is `p_r` and the
//!    correction goes through a square-root controller of gain `kpos`, limited to `shape_a / 2`.
//!    Without a shaper `v_r` is the command and `a_r` zero;
//! 4. a velocity loop asks for `a_r + kv * e + ki * integral(e)`, limited to `a_max`, with
//!    `e = v_r + kt * (p_r - p) - v` (`kt` only with a shaper), which the vehicle
//!    produces after a first-order lag `tau`;
//! 5. the vehicle accelerates by that minus a linear drag `drag * v`.
//!
//! The bundled SITL's current model is the special case `kv = 1/0.5, a_max = 3`, everything
//! else zero or off, `kpos = 1`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const DT: f64 = 0.005;
const INF: f64 = f64::INFINITY;

/// One LOCAL_POSITION_NED sample (autopilot time, s).
#[derive(Clone, Debug)]
struct Sample {
    t: f64,
    p: [f64; 3],
    v: [f64; 3],
}

/// One set-point sent (autopilot time, s); NaN for unused fields.
#[derive(Clone, Debug)]
struct SetPt {
    t: f64,
    seg: String,
    mask: u16,
    p: [f64; 3],
    v: [f64; 3],
}

impl SetPt {
    fn uses_pos(&self) -> bool {
        self.mask & 0x7 == 0
    }
    fn uses_vel(&self) -> bool {
        self.mask & 0x38 == 0
    }
}

struct Run {
    /// File stem, e.g. `px4-a1`.
    name: String,
    flavour: String,
    exp: String,
    samples: Vec<Sample>,
    sps: Vec<SetPt>,
    /// Mean arrival latency beyond the quickest sample (ms).
    latency_ms: f64,
}

fn load(path: &Path) -> Result<Run, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or("bad file name")?
        .to_owned();
    let (flavour, exp) = name
        .split_once('-')
        .ok_or("file name is not <flavour>-<exp>")?;
    let mut samples = Vec::new();
    let mut sps = Vec::new();
    let mut lat = Vec::new();
    let mut t0 = None;
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 11 {
            return Err(format!("{}:{}: {} fields", path.display(), i + 1, f.len()));
        }
        let num = |s: &str| -> f64 {
            if s.is_empty() {
                f64::NAN
            } else {
                s.parse().unwrap_or(f64::NAN)
            }
        };
        let host: f64 = num(f[2]);
        let boot: f64 = num(f[3]);
        let t0 = *t0.get_or_insert(boot);
        let t = (boot - t0) / 1000.0;
        let p = [num(f[5]), num(f[6]), num(f[7])];
        let v = [num(f[8]), num(f[9]), num(f[10])];
        match f[0] {
            "pos" => {
                lat.push(host - boot);
                samples.push(Sample { t, p, v });
            }
            "sp" => sps.push(SetPt {
                t,
                seg: f[1].to_owned(),
                mask: f[4]
                    .parse()
                    .map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))?,
                p,
                v,
            }),
            k => return Err(format!("{}:{}: kind {k}", path.display(), i + 1)),
        }
    }
    samples.sort_by(|a, b| a.t.total_cmp(&b.t));
    sps.sort_by(|a, b| a.t.total_cmp(&b.t));
    let min = lat.iter().copied().fold(INF, f64::min);
    let latency_ms = lat.iter().map(|l| l - min).sum::<f64>() / lat.len().max(1) as f64;
    if samples.len() < 10 || sps.is_empty() {
        return Err(format!("{}: too few rows", path.display()));
    }
    Ok(Run {
        name: name.clone(),
        flavour: flavour.to_owned(),
        exp: exp.to_owned(),
        samples,
        sps,
        latency_ms,
    })
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Model {
    delay: f64,
    kpos: f64,
    v_max: f64,
    shape_a: f64,
    shape_j: f64,
    kv: f64,
    ki: f64,
    a_max: f64,
    tau: f64,
    drag: f64,
    /// Shaped models: gain (1/s) of the vehicle's position loop around the shaped reference.
    kt: f64,
}

impl Model {
    /// The bundled SITL's model today (sitl-sim `ModelParams::default`).
    const SITL_NOW: Model = Model {
        delay: 0.0,
        kpos: 1.0,
        v_max: 10.0,
        shape_a: INF,
        shape_j: INF,
        kv: 2.0,
        ki: 0.0,
        a_max: 3.0,
        tau: 0.0,
        drag: 0.0,
        kt: 0.0,
    };

    /// No delay, shaper, integrator, limit, lag or drag: velocity loop gain 2, position gain 1.
    /// `--eval` starts from this.
    const OFF: Model = Model {
        delay: 0.0,
        kpos: 1.0,
        v_max: 10.0,
        shape_a: INF,
        shape_j: INF,
        kv: 2.0,
        ki: 0.0,
        a_max: INF,
        tau: 0.0,
        drag: 0.0,
        kt: 0.0,
    };

    const NAMES: [&'static str; 11] = [
        "delay", "kpos", "v_max", "shape_a", "shape_j", "kv", "ki", "a_max", "tau", "drag", "kt",
    ];

    fn get(&self, k: &str) -> f64 {
        match k {
            "delay" => self.delay,
            "kpos" => self.kpos,
            "v_max" => self.v_max,
            "shape_a" => self.shape_a,
            "shape_j" => self.shape_j,
            "kv" => self.kv,
            "ki" => self.ki,
            "a_max" => self.a_max,
            "tau" => self.tau,
            "drag" => self.drag,
            "kt" => self.kt,
            _ => panic!("no parameter {k}"),
        }
    }

    fn set(&mut self, k: &str, v: f64) {
        match k {
            "delay" => self.delay = v,
            "kpos" => self.kpos = v,
            "v_max" => self.v_max = v,
            "shape_a" => self.shape_a = v,
            "shape_j" => self.shape_j = v,
            "kv" => self.kv = v,
            "ki" => self.ki = v,
            "a_max" => self.a_max = v,
            "tau" => self.tau = v,
            "drag" => self.drag = v,
            "kt" => self.kt = v,
            _ => panic!("no parameter {k}"),
        }
    }

    /// The parameters that are in use (`off` ones left out: no shaper, zero gains, no limit).
    fn describe(&self) -> String {
        Self::NAMES
            .iter()
            .filter(|k| {
                let v = self.get(k);
                match **k {
                    "v_max" => v != 10.0,
                    "delay" | "kpos" | "kv" => true,
                    _ => v != 0.0 && v.is_finite(),
                }
            })
            .map(|k| format!("{k}={}", fmt_param(self.get(k))))
            .collect::<Vec<_>>()
            .join(",")
    }
}

fn fmt_param(v: f64) -> String {
    if v.is_infinite() {
        "inf".into()
    } else {
        let s = format!("{v:.3}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_owned()
    }
}

fn norm(v: [f64; 2]) -> f64 {
    v[0].hypot(v[1])
}

fn limit(v: [f64; 2], max: f64) -> [f64; 2] {
    let n = norm(v);
    if n > max && n > 0.0 {
        [v[0] * max / n, v[1] * max / n]
    } else {
        v
    }
}

/// ArduPilot's square-root controller on a 2D error (AP_Math `sqrt_controller`).
fn sqrt_controller(err: [f64; 2], p: f64, second_ord_lim: f64, dt: f64) -> [f64; 2] {
    let e = norm(err);
    if e <= 0.0 {
        return [0.0; 2];
    }
    let linear = second_ord_lim / (p * p);
    let mut rate = if e > linear {
        (2.0 * second_ord_lim * (e - linear / 2.0)).sqrt()
    } else {
        e * p
    };
    // Do not overshoot the error in one step.
    rate = rate.min(e / dt);
    [err[0] / e * rate, err[1] / e * rate]
}

/// Simulated horizontal position and velocity at every sample time.
struct Trace {
    p: Vec<[f64; 2]>,
    v: Vec<[f64; 2]>,
}

fn simulate(m: &Model, run: &Run) -> Trace {
    let s0 = &run.samples[0];
    let mut p = [s0.p[0], s0.p[1]];
    let mut v = [s0.v[0], s0.v[1]];
    // Start in equilibrium: the vehicle produces what holds its velocity against the drag.
    let mut a = [m.drag * v[0], m.drag * v[1]];
    let mut integ = a;
    // Shaped models: the kinematic reference (position, velocity, acceleration).
    let mut ps = p;
    let mut vs = v;
    let mut as_ = [0.0; 2];
    let shaped = m.shape_a.is_finite() && m.shape_j.is_finite();
    let mut out = Trace {
        p: Vec::with_capacity(run.samples.len()),
        v: Vec::with_capacity(run.samples.len()),
    };
    let mut isp = 0usize;
    let mut t = s0.t;
    for s in &run.samples {
        while t < s.t - 1e-9 {
            let h = DT.min(s.t - t);
            // The set-point in force.
            while isp + 1 < run.sps.len() && run.sps[isp + 1].t <= t - m.delay {
                isp += 1;
            }
            let sp = &run.sps[isp];
            let ff = |i: usize| if sp.uses_vel() { sp.v[i] } else { 0.0 };
            let mut track = [0.0; 2];
            if shaped {
                for i in 0..2 {
                    ps[i] += vs[i] * h + 0.5 * as_[i] * h * h;
                    vs[i] += as_[i] * h;
                }
                // Position targets are shaped too: the reference closes on them through a
                // square-root controller limited to half the acceleration (ArduPilot 4.5:
                // gain 0.5 * jerk / accel, which is 1.0 at its defaults).
                let u = if sp.uses_pos() {
                    let c = sqrt_controller(
                        [sp.p[0] - ps[0], sp.p[1] - ps[1]],
                        m.kpos,
                        0.5 * m.shape_a,
                        h,
                    );
                    [ff(0) + c[0], ff(1) + c[1]]
                } else {
                    [ff(0), ff(1)]
                };
                let u = limit(u, m.v_max);
                let kpa = m.shape_j / m.shape_a;
                let err = [u[0] - vs[0], u[1] - vs[1]];
                let acc_t = limit(sqrt_controller(err, kpa, m.shape_j, h), m.shape_a);
                let da = limit([acc_t[0] - as_[0], acc_t[1] - as_[1]], m.shape_j * h);
                as_ = [as_[0] + da[0], as_[1] + da[1]];
                track = [m.kt * (ps[0] - p[0]), m.kt * (ps[1] - p[1])];
            } else {
                let mut u = [0.0; 2];
                for (i, ui) in u.iter_mut().enumerate() {
                    *ui = if sp.uses_pos() {
                        ff(i) + m.kpos * (sp.p[i] - p[i])
                    } else {
                        ff(i)
                    };
                }
                vs = limit(u, m.v_max);
            }
            let e = [vs[0] + track[0] - v[0], vs[1] + track[1] - v[1]];
            integ = [integ[0] + m.ki * e[0] * h, integ[1] + m.ki * e[1] * h];
            let cmd = limit(
                [
                    as_[0] + m.kv * e[0] + integ[0],
                    as_[1] + m.kv * e[1] + integ[1],
                ],
                m.a_max,
            );
            if m.tau > 0.0 {
                let k = (h / m.tau).min(1.0);
                a = [a[0] + (cmd[0] - a[0]) * k, a[1] + (cmd[1] - a[1]) * k];
            } else {
                a = cmd;
            }
            for i in 0..2 {
                v[i] += (a[i] - m.drag * v[i]) * h;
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

fn rms(m: &Model, runs: &[&Run]) -> f64 {
    let (se, n) = runs.iter().fold((0.0, 0), |(a, b), r| {
        let (s, k) = sq_error(m, r);
        (a + s, b + k)
    });
    (se / n.max(1) as f64).sqrt()
}

/// Grid search over `free` (name, coarse grid), then three rounds of local 3^k refinement with
/// halving steps around the best point. Returns the best model and its RMS.
fn fit(base: Model, free: &[(&str, Vec<f64>)], runs: &[&Run]) -> (Model, f64) {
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

// ---------------------------------------------------------------------------------------
// Figures

/// A view of one run with velocities and positions from the measurement or from a model.
struct View<'a> {
    run: &'a Run,
    p: Vec<[f64; 2]>,
    v: Vec<[f64; 2]>,
}

impl<'a> View<'a> {
    fn measured(run: &'a Run) -> Self {
        View {
            run,
            p: run.samples.iter().map(|s| [s.p[0], s.p[1]]).collect(),
            v: run.samples.iter().map(|s| [s.v[0], s.v[1]]).collect(),
        }
    }

    fn model(run: &'a Run, m: &Model) -> Self {
        let tr = simulate(m, run);
        View {
            run,
            p: tr.p,
            v: tr.v,
        }
    }

    fn t(&self, i: usize) -> f64 {
        self.run.samples[i].t
    }

    /// Time of the first set-point of phase `seg`.
    fn seg_start(&self, seg: &str) -> Option<f64> {
        self.run.sps.iter().find(|s| s.seg == seg).map(|s| s.t)
    }

    fn first_sp(&self, seg: &str) -> Option<&SetPt> {
        self.run.sps.iter().find(|s| s.seg == seg)
    }

    /// First sample time at or after `from` where `pred(v)` holds, relative to `from`.
    fn first_after(&self, from: f64, pred: impl Fn(&[f64; 2]) -> bool) -> Option<f64> {
        (0..self.v.len())
            .find(|&i| self.t(i) >= from && pred(&self.v[i]))
            .map(|i| self.t(i) - from)
    }

    /// Velocity component `axis` at time `t` (latest sample at or before).
    fn v_at(&self, t: f64, axis: usize) -> f64 {
        let i = self
            .run
            .samples
            .partition_point(|s| s.t <= t)
            .saturating_sub(1);
        self.v[i][axis]
    }

    /// Largest |dv/dt| (m/s^2, over +-2 samples) of component `axis` in [a, b).
    fn peak_acc(&self, a: f64, b: f64, axis: usize) -> f64 {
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
    fn p_ref(&self, t: f64) -> Option<[f64; 2]> {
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
    fn tracking(&self, a: f64, b: f64) -> Stats {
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
    fn mean_offset(&self, a: f64, b: f64, axis: usize) -> f64 {
        let e: Vec<f64> = (0..self.p.len())
            .filter(|&i| self.t(i) >= a && self.t(i) < b)
            .filter_map(|i| Some(self.p[i][axis] - self.p_ref(self.t(i))?[axis]))
            .collect();
        e.iter().sum::<f64>() / e.len().max(1) as f64
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Stats {
    mean: f64,
    p95: f64,
    max: f64,
}

impl Stats {
    fn of(mut e: Vec<f64>) -> Stats {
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

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("n/a".into(), |v| format!("{v:.digits$}"))
}

/// Step figures: (amplitude, t10, t90, rise 10-90, overshoot %, value at the end of the hold
/// / amplitude, peak acceleration, stop time to 10 %).
struct StepFig {
    amp: f64,
    t10: Option<f64>,
    t90: Option<f64>,
    overshoot: f64,
    end_ratio: f64,
    peak_acc: f64,
    stop90: Option<f64>,
}

fn step_fig(w: &View) -> Option<StepFig> {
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
struct RevFig {
    before: f64,
    cross: Option<f64>,
    to_m18: Option<f64>,
    min: f64,
    peak_acc: f64,
    end: f64,
}

fn reversal_fig(w: &View) -> Option<RevFig> {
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
fn sine_fig(w: &View, seg: &str, period: f64) -> Option<(f64, f64)> {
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
struct PosStepFig {
    dist: f64,
    t10: Option<f64>,
    t90: Option<f64>,
    overshoot: f64,
    settle: Option<f64>,
}

fn pos_step_fig(w: &View, seg: &str) -> Option<PosStepFig> {
    let k = w.run.sps.iter().position(|s| s.seg == seg)?;
    let ts = w.run.sps[k].t;
    let target = [w.run.sps[k].p[0], w.run.sps[k].p[1]];
    let prev = if k > 0 {
        [w.run.sps[k - 1].p[0], w.run.sps[k - 1].p[1]]
    } else {
        return None;
    };
    let d = [target[0] - prev[0], target[1] - prev[1]];
    let dist = norm(d);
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

// ---------------------------------------------------------------------------------------
// Report

/// A model structure: fixed parameters, those fitted on the velocity experiments, then those
/// fitted on the position experiments.
struct Family {
    name: &'static str,
    base: Model,
    free: Vec<(&'static str, Vec<f64>)>,
    pos_free: Vec<(&'static str, Vec<f64>)>,
}

fn kpos_grid() -> (&'static str, Vec<f64>) {
    ("kpos", vec![0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0])
}

fn families() -> Vec<Family> {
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
            base: Model { a_max: 10.0, ..off },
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

const VEL_EXPS: [&str; 4] = ["a1", "a2", "b", "c"];
const POS_EXPS: [&str; 3] = ["d1", "d2", "e"];

fn report(dir: &Path) -> Result<(), String> {
    let mut by_flavour: BTreeMap<String, Vec<Run>> = BTreeMap::new();
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "csv")
                && !p.to_string_lossy().ends_with("-params.csv")
        })
        .collect();
    paths.sort();
    for p in paths {
        let r = load(&p)?;
        by_flavour.entry(r.flavour.clone()).or_default().push(r);
    }
    for (flavour, runs) in &by_flavour {
        println!("# {flavour}\n");
        let get = |e: &str| runs.iter().find(|r| r.exp == e);
        println!("Telemetry: ");
        for r in runs {
            let span = r.samples.last().unwrap().t - r.samples[0].t;
            println!(
                "- {}: {} samples, {:.1} Hz, mean arrival latency beyond the quickest {:.1} ms",
                r.name,
                r.samples.len(),
                (r.samples.len() - 1) as f64 / span,
                r.latency_ms
            );
        }
        println!();

        // Fits on the velocity experiments, then kpos on the position ones.
        let vel_runs: Vec<&Run> = VEL_EXPS.iter().filter_map(|e| get(e)).collect();
        let pos_runs: Vec<&Run> = POS_EXPS.iter().filter_map(|e| get(e)).collect();
        let mut models: Vec<(String, Model)> = vec![("sitl-sim now".into(), Model::SITL_NOW)];
        for fam in families() {
            let (m, _) = fit(fam.base, &fam.free, &vel_runs);
            let (m, _) = fit(m, &fam.pos_free, &pos_runs);
            models.push((fam.name.into(), m));
            if fam.name == "PI-drag" {
                // The integrator refitted with the position loop, for position set-points.
                let (mp, _) = fit(
                    m,
                    &[kpos_grid(), ("ki", vec![0.2, 0.4, 0.6, 0.8, 1.0, 1.5])],
                    &pos_runs,
                );
                models.push(("PI-drag, ki refit on position set-points".into(), mp));
            }
        }
        println!("## Fitted models (grid search)\n");
        println!(
            "| model | parameters | RMS vel. error, velocity exps (m/s) | RMS, pos+vel/pos exps (m/s) |"
        );
        println!("|---|---|---|---|");
        for (name, m) in &models {
            println!(
                "| {name} | `{}` | {:.3} | {:.3} |",
                m.describe(),
                rms(m, &vel_runs),
                rms(m, &pos_runs)
            );
        }
        println!();
        print!("| model |");
        for r in runs {
            print!(" {} |", r.exp);
        }
        println!();
        print!("|---|");
        for _ in runs {
            print!("---|");
        }
        println!();
        for (name, m) in &models {
            print!("| {name} |");
            for r in runs {
                print!(" {:.3} |", rms(m, &[r]));
            }
            println!();
        }
        println!();

        // Figures: the measurement, today's SITL model, the refitted first-order model and the
        // best model (lowest RMS) for velocity and for position set-points.
        let best = |runs: &[&Run], names: &[&str]| {
            models
                .iter()
                .filter(|(n, _)| names.contains(&n.as_str()))
                .min_by(|a, b| rms(&a.1, runs).total_cmp(&rms(&b.1, runs)))
                .cloned()
        };
        let pick = |extra: Option<(String, Model)>| {
            let mut v: Vec<(String, Model)> = models[..2].to_vec();
            v.extend(extra);
            v
        };
        let vel_models = pick(best(&vel_runs, &["PI-drag", "shaped"]));
        let pos_models = pick(best(
            &pos_runs,
            &[
                "PI-drag",
                "shaped",
                "PI-drag, ki refit on position set-points",
            ],
        ));
        figures(runs, &vel_models, &pos_models);
    }
    Ok(())
}

fn figures(runs: &[Run], vel_models: &[(String, Model)], pos_models: &[(String, Model)]) {
    let get = |e: &str| runs.iter().find(|r| r.exp == e);
    fn views<'r>(r: &'r Run, models: &[(String, Model)]) -> Vec<(String, View<'r>)> {
        let mut v = vec![("measured".to_owned(), View::measured(r))];
        for (n, m) in models {
            v.push((n.clone(), View::model(r, m)));
        }
        v
    }
    println!("## Velocity steps (a)\n");
    println!(
        "| step | source | t10 (s) | t90 (s) | rise 10-90 (s) | overshoot (%) | v(end of hold)/v_sp | peak acc (m/s²) | stop to 10 % (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for e in ["a1", "a2"] {
        let Some(r) = get(e) else { continue };
        for (n, w) in views(r, vel_models) {
            if let Some(f) = step_fig(&w) {
                let rise = match (f.t10, f.t90) {
                    (Some(a), Some(b)) => Some(b - a),
                    _ => None,
                };
                println!(
                    "| 0 -> {} m/s | {n} | {} | {} | {} | {:.1} | {:.3} | {:.2} | {} |",
                    f.amp,
                    opt(f.t10, 2),
                    opt(f.t90, 2),
                    opt(rise, 2),
                    f.overshoot,
                    f.end_ratio,
                    f.peak_acc,
                    opt(f.stop90, 2)
                );
            }
        }
    }
    println!();
    println!("## Velocity reversal +2 -> -2 m/s east (b) and as a moving pos+vel reference (d2)\n");
    println!(
        "| experiment | source | v before (m/s) | to cross 0 (s) | to -1.8 (s) | min v (m/s) | peak acc (m/s²) | v at end (m/s) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for e in ["b", "d2"] {
        let Some(r) = get(e) else { continue };
        let models = if e == "b" { vel_models } else { pos_models };
        for (n, w) in views(r, models) {
            if let Some(f) = reversal_fig(&w) {
                println!(
                    "| {e} | {n} | {:.2} | {} | {} | {:.2} | {:.2} | {:.2} |",
                    f.before,
                    opt(f.cross, 2),
                    opt(f.to_m18, 2),
                    f.min,
                    f.peak_acc,
                    f.end
                );
            }
        }
    }
    println!();
    if let Some(r) = get("c") {
        println!("## Lateral sine, 1 m/s amplitude, while cruising 1 m/s north (c)\n");
        println!(
            "| source | gain 4 s | lag 4 s (deg / ms) | gain 2 s | lag 2 s (deg / ms) | gain 1 s | lag 1 s (deg / ms) |"
        );
        println!("|---|---|---|---|---|---|---|");
        for (n, w) in views(r, vel_models) {
            print!("| {n} |");
            for (seg, period) in [("sine4", 4.0), ("sine2", 2.0), ("sine1", 1.0)] {
                match sine_fig(&w, seg, period) {
                    Some((g, lag)) => print!(
                        " {g:.2} | {lag:.0} / {:.0} |",
                        lag / 360.0 * period * 1000.0
                    ),
                    None => print!(" n/a | n/a |"),
                }
            }
            println!();
        }
        println!();
    }
    println!("## Position + velocity set-points: tracking error |p - p_ref| (m)\n");
    println!("| window | source | mean | p95 | max |");
    println!("|---|---|---|---|---|");
    let windows: [(&str, &str, f64, f64); 5] = [
        (
            "d1",
            "steady cruise 1.5 m/s (6-12 s after the reference starts)",
            8.0,
            14.0,
        ),
        ("d1", "after the 0.5 m lateral step (6 s)", 14.0, 20.0),
        ("d1", "after the stop (7 s)", 20.0, 27.0),
        ("d2", "reversal, +2 m/s phase (4 s)", 2.0, 6.0),
        ("d2", "reversal, -2 m/s phase and stop (10 s)", 6.0, 16.0),
    ];
    for (e, label, a, b) in windows {
        let Some(r) = get(e) else { continue };
        for (n, w) in views(r, pos_models) {
            let t0 = w.seg_start("hover").unwrap_or(0.0);
            let s = w.tracking(t0 + a, t0 + b);
            println!(
                "| {e}: {label} | {n} | {:.3} | {:.3} | {:.3} |",
                s.mean, s.p95, s.max
            );
        }
    }
    if let Some(r) = get("d1") {
        println!();
        for (n, w) in views(r, pos_models) {
            let t0 = w.seg_start("hover").unwrap_or(0.0);
            println!(
                "- d1 {n}: mean along-track offset in steady cruise {:.3} m (negative: behind the reference)",
                w.mean_offset(t0 + 8.0, t0 + 14.0, 0)
            );
        }
    }
    println!();
    if let Some(r) = get("e") {
        println!("## Position-only steps of 1 m (e)\n");
        println!(
            "| step | source | distance (m) | t10 (s) | t90 (s) | overshoot (%) | settle within 0.1 m (s) |"
        );
        println!("|---|---|---|---|---|---|---|");
        for seg in ["north", "east", "back"] {
            for (n, w) in views(r, pos_models) {
                if let Some(f) = pos_step_fig(&w, seg) {
                    println!(
                        "| {seg} | {n} | {:.2} | {} | {} | {:.1} | {} |",
                        f.dist,
                        opt(f.t10, 2),
                        opt(f.t90, 2),
                        f.overshoot,
                        opt(f.settle, 2)
                    );
                }
            }
        }
        println!();
    }
}

fn parse_model(s: &str) -> Result<Model, String> {
    let mut m = Model::OFF;
    for kv in s.split(',').filter(|x| !x.is_empty()) {
        let (k, v) = kv.split_once('=').ok_or(format!("bad parameter {kv}"))?;
        if !Model::NAMES.contains(&k) {
            return Err(format!("unknown parameter {k} (known: {:?})", Model::NAMES));
        }
        let v: f64 = if v == "inf" {
            INF
        } else {
            v.parse().map_err(|e| format!("{k}: {e}"))?
        };
        m.set(k, v);
    }
    Ok(m)
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("--eval") => (|| {
            let m = parse_model(args.get(1).ok_or("--eval needs a model")?)?;
            println!("model {}", m.describe());
            let runs: Vec<Run> = args[2..]
                .iter()
                .map(|p| load(Path::new(p)))
                .collect::<Result<_, _>>()?;
            for r in &runs {
                println!(
                    "{}: RMS horizontal velocity error {:.3} m/s",
                    r.name,
                    rms(&m, &[r])
                );
            }
            let all: Vec<&Run> = runs.iter().collect();
            println!("all: {:.3} m/s", rms(&m, &all));
            Ok(())
        })(),
        Some("--trace") => (|| {
            let m = parse_model(args.get(1).ok_or("--trace needs a model")?)?;
            let r = load(Path::new(args.get(2).ok_or("--trace needs a CSV")?))?;
            let tr = simulate(&m, &r);
            let w = View::measured(&r);
            println!("t,vx,vy,model_vx,model_vy,x,y,model_x,model_y,ref_x,ref_y");
            for (i, s) in r.samples.iter().enumerate() {
                let rf = w.p_ref(s.t).unwrap_or([f64::NAN; 2]);
                println!(
                    "{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}",
                    s.t,
                    s.v[0],
                    s.v[1],
                    tr.v[i][0],
                    tr.v[i][1],
                    s.p[0],
                    s.p[1],
                    tr.p[i][0],
                    tr.p[i][1],
                    rf[0],
                    rf[1]
                );
            }
            Ok(())
        })(),
        Some("--dir") => match args.get(1) {
            Some(d) => report(Path::new(d)),
            None => Err("--dir needs a directory".into()),
        },
        None => report(&integration_tests::repo_path("docs/identification")),
        Some(a) => Err(format!("unknown argument {a}")),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fit_response: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
