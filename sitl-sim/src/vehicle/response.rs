//! How a vehicle's horizontal velocity answers its set-points, as identified on the real
//! autopilots (`docs/identification.md`): a delay, an optional jerk-limited kinematic shaper
//! (ArduPilot's), a PI velocity loop with an acceleration limit and an actuation lag, and
//! linear drag.
//!
//! Per step of `h` seconds:
//! 1. the commanded velocity is the set-point's velocity, plus `kpos (p_sp - p)` when it
//!    carries a position, limited to `v_max`;
//! 2. with a shaper (`shape_accel`, `shape_jerk` finite) a kinematic reference `(p_r, v_r, a_r)`
//!    follows it: a square-root controller of gain `shape_jerk / shape_accel` on the velocity
//!    error, acceleration limited to `shape_accel`, its rate of change to `shape_jerk`; position
//!    targets close on `p_r` through a square-root controller of gain `kpos` limited to
//!    `shape_accel / 2` (ArduPilot 4.5's `shape_pos_vel_accel_xy`). Without one `v_r` is the
//!    command and `a_r` zero;
//! 3. the velocity loop asks for `a_r + kv e + ki integral(e)`, `e = v_r + kt (p_r - p) - v`,
//!    limited to `a_max`, which the vehicle produces after a first-order lag `lag`;
//! 4. the vehicle accelerates by that minus `drag v`.

/// Parameters of the horizontal response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Response {
    /// From a set-point's arrival to its first effect (s).
    pub delay: f64,
    /// Position gain (1/s) of position targets.
    pub kpos: f64,
    pub shape_accel: f64,
    pub shape_jerk: f64,
    pub kv: f64,
    pub ki: f64,
    pub a_max: f64,
    /// Actuation lag (s).
    pub lag: f64,
    /// Linear drag (1/s).
    pub drag: f64,
    /// Shaped responses: gain (1/s) of the vehicle's position loop around the reference.
    pub kt: f64,
}

const INF: f64 = f64::INFINITY;

impl Response {
    /// PX4 (SIH quadrotor) in OFFBOARD: no shaping; MPC_XY_VEL_P_ACC / I_ACC on SIH's drag.
    /// Fitted to the position + velocity experiments, the set-points a formation flight
    /// sends (docs/identification.md).
    pub const PX4_SIH: Response = Response {
        delay: 0.163,
        kpos: 0.91,
        shape_accel: INF,
        shape_jerk: INF,
        kv: 1.875,
        ki: 0.93,
        a_max: INF,
        lag: 0.116,
        drag: 1.016,
        kt: 0.0,
    };

    /// ArduCopter 4.5 in GUIDED: its kinematic shaper (WPNAV_ACCEL 2.5 m/s^2, PSC_JERK_XY
    /// 5 m/s^3), then a fast tracking loop.
    pub const ARDUCOPTER: Response = Response {
        delay: 0.045,
        kpos: 0.95,
        shape_accel: 2.5,
        shape_jerk: 4.94,
        kv: 3.94,
        ki: 0.0,
        a_max: INF,
        lag: 0.081,
        drag: 0.0,
        kt: 0.0,
    };

    /// The earlier generic model: a first-order velocity lag of `tau` with an acceleration
    /// limit, position gain 1.
    pub fn first_order(tau: f64, a_max: f64) -> Response {
        Response {
            delay: 0.0,
            kpos: 1.0,
            shape_accel: INF,
            shape_jerk: INF,
            kv: 1.0 / tau,
            ki: 0.0,
            a_max,
            lag: 0.0,
            drag: 0.0,
            kt: 0.0,
        }
    }

    fn shaped(&self) -> bool {
        self.shape_accel.is_finite() && self.shape_jerk.is_finite()
    }
}

/// The horizontal response's own state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ResponseState {
    /// Shaped reference: position, velocity, acceleration.
    ps: [f64; 2],
    vs: [f64; 2],
    as_: [f64; 2],
    integ: [f64; 2],
    /// Acceleration the vehicle produces (after the lag), before drag.
    a: [f64; 2],
}

/// What the horizontal controller is asked for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Demand {
    pub pos: Option<[f64; 2]>,
    pub vel: [f64; 2],
}

/// |v| as a square root of the sum of squares: the libm `hypot`'s guard against overflow is
/// not needed at flight magnitudes, and it cost a few percent of a 250-vehicle lock-step.
fn norm(v: [f64; 2]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

pub fn limit(v: [f64; 2], max: f64) -> [f64; 2] {
    // No limit (PX4's acceleration): no square root. The same answer, as nothing exceeds it.
    if max == INF {
        return v;
    }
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
    let rate = if e > linear {
        (2.0 * second_ord_lim * (e - linear / 2.0)).sqrt()
    } else {
        e * p
    }
    // Do not overshoot the error in one step.
    .min(e / dt);
    [err[0] / e * rate, err[1] / e * rate]
}

impl ResponseState {
    /// At rest or moving at `v` in equilibrium (the drag already balanced).
    pub fn settled(r: &Response, p: [f64; 2], v: [f64; 2]) -> Self {
        let a = [r.drag * v[0], r.drag * v[1]];
        Self {
            ps: p,
            vs: v,
            as_: [0.0; 2],
            integ: a,
            a,
        }
    }

    /// One step of `h` seconds for a vehicle at `p` moving at `v`: its acceleration.
    pub fn step(
        &mut self,
        r: &Response,
        d: Demand,
        v_max: f64,
        p: [f64; 2],
        v: [f64; 2],
        h: f64,
    ) -> [f64; 2] {
        let mut track = [0.0; 2];
        if r.shaped() {
            for i in 0..2 {
                self.ps[i] += self.vs[i] * h + 0.5 * self.as_[i] * h * h;
                self.vs[i] += self.as_[i] * h;
            }
            let u = match d.pos {
                Some(q) => {
                    let c = sqrt_controller(
                        [q[0] - self.ps[0], q[1] - self.ps[1]],
                        r.kpos,
                        0.5 * r.shape_accel,
                        h,
                    );
                    [d.vel[0] + c[0], d.vel[1] + c[1]]
                }
                None => d.vel,
            };
            let u = limit(u, v_max);
            let kpa = r.shape_jerk / r.shape_accel;
            let err = [u[0] - self.vs[0], u[1] - self.vs[1]];
            let acc_t = limit(sqrt_controller(err, kpa, r.shape_jerk, h), r.shape_accel);
            let da = limit(
                [acc_t[0] - self.as_[0], acc_t[1] - self.as_[1]],
                r.shape_jerk * h,
            );
            self.as_ = [self.as_[0] + da[0], self.as_[1] + da[1]];
            track = [r.kt * (self.ps[0] - p[0]), r.kt * (self.ps[1] - p[1])];
        } else {
            let u = match d.pos {
                Some(q) => [
                    d.vel[0] + r.kpos * (q[0] - p[0]),
                    d.vel[1] + r.kpos * (q[1] - p[1]),
                ],
                None => d.vel,
            };
            self.ps = p;
            self.vs = limit(u, v_max);
            self.as_ = [0.0; 2];
        }
        let e = [self.vs[0] + track[0] - v[0], self.vs[1] + track[1] - v[1]];
        self.integ = [
            self.integ[0] + r.ki * e[0] * h,
            self.integ[1] + r.ki * e[1] * h,
        ];
        let cmd = limit(
            [
                self.as_[0] + r.kv * e[0] + self.integ[0],
                self.as_[1] + r.kv * e[1] + self.integ[1],
            ],
            r.a_max,
        );
        if r.lag > 0.0 {
            let k = (h / r.lag).min(1.0);
            self.a = [
                self.a[0] + (cmd[0] - self.a[0]) * k,
                self.a[1] + (cmd[1] - self.a[1]) * k,
            ];
        } else {
            self.a = cmd;
        }
        [self.a[0] - r.drag * v[0], self.a[1] - r.drag * v[1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Velocity along x after each 2.5 ms step of a velocity demand `vx` from rest, starting
    /// `delay` after t = 0.
    fn run(r: &Response, demand: impl Fn(f64) -> f64, secs: f64) -> Vec<(f64, f64)> {
        let h = 0.0025;
        let mut st = ResponseState::settled(r, [0.0; 2], [0.0; 2]);
        let (mut p, mut v) = ([0.0; 2], [0.0; 2]);
        let mut out = vec![];
        let mut t = 0.0;
        while t < secs {
            let d = Demand {
                pos: None,
                vel: [
                    if t >= r.delay {
                        demand(t - r.delay)
                    } else {
                        0.0
                    },
                    0.0,
                ],
            };
            let a = st.step(r, d, 10.0, p, v, h);
            for i in 0..2 {
                v[i] += a[i] * h;
                p[i] += v[i] * h;
            }
            t += h;
            out.push((t, v[0]));
        }
        out
    }

    fn first_time(tr: &[(f64, f64)], pred: impl Fn(f64) -> bool) -> Option<f64> {
        tr.iter().find(|(_, v)| pred(*v)).map(|(t, _)| *t)
    }

    #[test]
    fn arducopter_step_and_reversal_match_the_measurements() {
        let r = Response::ARDUCOPTER;
        // Measured: 0 -> 2 m/s, t10 0.39-0.40 s, t90 1.45-1.48 s.
        let tr = run(&r, |_| 2.0, 5.0);
        let t10 = first_time(&tr, |v| v >= 0.2).unwrap();
        let t90 = first_time(&tr, |v| v >= 1.8).unwrap();
        assert!((0.3..0.5).contains(&t10), "t10 {t10}");
        assert!((1.3..1.6).contains(&t90), "t90 {t90}");
        // Measured: +2 -> -2 m/s crosses 0 after 1.11 s, reaches -1.8 after 2.29 s.
        let tr = run(&r, |t| if t < 4.0 { 2.0 } else { -2.0 }, 8.0);
        let after: Vec<(f64, f64)> = tr
            .into_iter()
            .filter(|(t, _)| *t > 4.0 + r.delay)
            .map(|(t, v)| (t - 4.0, v))
            .collect();
        let zero = first_time(&after, |v| v <= 0.0).unwrap();
        let down = first_time(&after, |v| v <= -1.8).unwrap();
        assert!((0.95..1.3).contains(&zero), "crosses 0 after {zero}");
        assert!((2.1..2.5).contains(&down), "-1.8 after {down}");
    }

    #[test]
    fn px4_sih_is_slow_to_take_over_its_drag() {
        let r = Response::PX4_SIH;
        // Measured: 0 -> 2 m/s, t10 0.31 s, about 84 % after 5 s.
        let tr = run(&r, |_| 2.0, 5.0);
        let t10 = first_time(&tr, |v| v >= 0.2).unwrap();
        assert!((0.2..0.45).contains(&t10), "t10 {t10}");
        let end = tr.last().unwrap().1 / 2.0;
        assert!((0.75..1.0).contains(&end), "{end} of the demand after 5 s");
    }

    #[test]
    fn a_settled_vehicle_holds_its_speed_against_drag() {
        let r = Response::PX4_SIH;
        let mut st = ResponseState::settled(&r, [0.0; 2], [1.5, 0.0]);
        let d = Demand {
            pos: None,
            vel: [1.5, 0.0],
        };
        let a = st.step(&r, d, 10.0, [0.0; 2], [1.5, 0.0], 0.0025);
        assert!(a[0].abs() < 1e-9 && a[1].abs() < 1e-9, "{a:?}");
    }
}
