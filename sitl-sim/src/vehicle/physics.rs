//! Dynamics apart from protocol, so the trajectory depends only on the commands and their times.

use super::{Control, RtlPhase, Vehicle, YawCmd};
use proto::autopilot::{Flavour, Mode};
use std::time::Duration;

fn clamp_norm2(v: [f64; 2], max: f64) -> [f64; 2] {
    let n = v[0].hypot(v[1]);
    if n > max && n > 0.0 {
        [v[0] * max / n, v[1] * max / n]
    } else {
        v
    }
}

fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

impl Vehicle {
    /// Integrates physics to `now` without running timers or streams (the fleet's collision
    /// checks sample every vehicle at the same instant this way).
    pub fn advance_physics(&mut self, now: Duration) {
        self.integrate_to(now);
    }

    pub(super) fn integrate_to(&mut self, now: Duration) {
        let dt = self.cfg.physics_dt;
        while self.t + dt <= now {
            self.step(dt.as_secs_f64());
            self.t += dt;
        }
    }

    /// The velocity the controller asks for, before the vehicle's response.
    fn velocity_command(&mut self) -> [f64; 3] {
        let m = self.cfg.model;
        let kp = m.kp;
        let p = self.pos;
        let toward =
            |target: [f64; 3]| -> [f64; 3] { std::array::from_fn(|i| kp * (target[i] - p[i])) };
        match self.control {
            Control::Ground | Control::Fall => [0.0; 3],
            Control::Hold(t) => toward(t),
            Control::Velocity(v) => v,
            Control::Target { pos, vel, since } => {
                // The ideal vehicle is on the path at the end of this physics step; a real
                // one closes the gap with its position loop.
                let ideal = m.tau == 0.0 && m.a_max.is_infinite();
                let dt = self.cfg.physics_dt.as_secs_f64();
                let ahead = (self.t + self.cfg.physics_dt)
                    .saturating_sub(since)
                    .as_secs_f64();
                std::array::from_fn(|i| {
                    let ff = vel[i].unwrap_or(0.0);
                    match pos[i] {
                        Some(q) if ideal => (q + ff * ahead - p[i]) / dt,
                        Some(q) => kp * (q - p[i]) + ff,
                        None => ff,
                    }
                })
            }
            Control::Takeoff { alt, xy, lift_at } => {
                if self.t < lift_at {
                    [0.0; 3]
                } else {
                    let mut v = toward([xy[0], xy[1], -alt]);
                    // PX4 ramps the climb rate up over MPC_TKO_RAMP_T.
                    let ramp = if self.prof.takeoff_ramp.is_zero() {
                        1.0
                    } else {
                        ((self.t - lift_at).as_secs_f64() / self.prof.takeoff_ramp.as_secs_f64())
                            .min(1.0)
                    };
                    let limit = (self.prof.takeoff_speed * ramp).max(0.1);
                    v[2] = (kp * (-alt - p[2])).max(-limit);
                    v
                }
            }
            Control::Land { xy } => {
                let mut v = toward([xy[0], xy[1], 0.0]);
                v[2] = self.prof.land_speed;
                v
            }
            Control::Rtl { alt, phase } => match phase {
                RtlPhase::Climb => {
                    let mut v = [0.0; 3];
                    v[2] = (kp * (-alt - p[2])).max(-self.prof.takeoff_speed);
                    v
                }
                RtlPhase::Return => {
                    let h = clamp_norm2([-kp * p[0], -kp * p[1]], self.prof.cruise_speed);
                    [h[0], h[1], kp * (-alt - p[2])]
                }
                RtlPhase::Land => {
                    let mut v = toward([0.0, 0.0, 0.0]);
                    v[2] = self.prof.land_speed;
                    v
                }
            },
        }
    }

    fn step(&mut self, dt: f64) {
        let t = self.t;
        let m = self.cfg.model;
        // Phase transitions that physics triggers.
        match self.control {
            Control::Takeoff { alt, xy, .. } if -self.pos[2] >= alt - 0.1 => {
                let hold = [xy[0], xy[1], -alt];
                self.control = Control::Hold(hold);
                if self.cfg.flavour == Flavour::Px4 && self.mode == Mode::Takeoff {
                    self.mode = Mode::Loiter;
                    tracing::info!(
                        sys = self.cfg.system_id,
                        t = t.as_secs_f64(),
                        "takeoff complete"
                    );
                }
            }
            Control::Rtl {
                alt,
                phase: RtlPhase::Climb,
            } if -self.pos[2] >= alt - 0.2 => {
                self.control = Control::Rtl {
                    alt,
                    phase: RtlPhase::Return,
                };
            }
            Control::Rtl {
                alt,
                phase: RtlPhase::Return,
            } if self.pos[0].hypot(self.pos[1]) < 0.2 => {
                self.control = Control::Rtl {
                    alt,
                    phase: RtlPhase::Land,
                };
            }
            _ => {}
        }
        let mut cmd = self.velocity_command();
        // Motors need a moment after arming before they can lift the vehicle (PX4
        // COM_SPOOLUP_TIME); takeoffs carry their own spool-up.
        let spooling = self.on_ground
            && self.t < self.armed_at + Duration::from_secs(1)
            && !matches!(self.control, Control::Takeoff { .. });
        if !self.armed || spooling {
            cmd = [0.0; 3];
        }
        let h = clamp_norm2([cmd[0], cmd[1]], m.v_max_h);
        cmd = [h[0], h[1], cmd[2].clamp(-m.v_max_up, m.v_max_down)];
        if matches!(self.control, Control::Fall) {
            cmd = [0.0, 0.0, 10.0];
        }

        if self.on_ground {
            // Lift off only when armed and asked to climb.
            if self.armed && cmd[2] < -0.05 {
                self.on_ground = false;
                self.took_off = true;
                self.touchdown_at = None;
            } else {
                self.vel = [0.0; 3];
                self.acc = [0.0; 3];
                self.pos[2] = 0.0;
                self.yaw_rate = 0.0;
                return;
            }
        }

        let mut dv: [f64; 3] = if m.tau > 0.0 {
            let k = (dt / m.tau).min(1.0);
            std::array::from_fn(|i| (cmd[i] - self.vel[i]) * k)
        } else {
            std::array::from_fn(|i| cmd[i] - self.vel[i])
        };
        let n = (dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]).sqrt();
        let lim = m.a_max * dt;
        if n > lim && n > 0.0 {
            for d in &mut dv {
                *d *= lim / n;
            }
        }
        for (i, d) in dv.iter().enumerate() {
            self.acc[i] = d / dt;
            self.vel[i] += d;
            self.pos[i] += self.vel[i] * dt;
        }

        let rate = match self.yaw_cmd {
            YawCmd::Hold => 0.0,
            YawCmd::Angle(y) => 2.0 * wrap_pi(y - self.yaw),
            YawCmd::Rate(r) => r,
        };
        self.yaw_rate = rate.clamp(-m.yaw_rate_max, m.yaw_rate_max);
        self.yaw = wrap_pi(self.yaw + self.yaw_rate * dt);

        if self.pos[2] >= 0.0 && self.vel[2] >= 0.0 {
            self.pos[2] = 0.0;
            self.vel = [0.0; 3];
            self.acc = [0.0; 3];
            self.on_ground = true;
            if self.armed {
                self.touchdown_at = Some(t);
            }
            match self.control {
                Control::Land { .. } | Control::Rtl { .. } | Control::Fall => {
                    self.control = Control::Ground
                }
                _ => {}
            }
        }
    }
}
