//! Dynamics apart from protocol, so the trajectory depends only on the commands and their times.

use super::response::{Demand, ResponseState, limit};
use super::{Control, RtlPhase, Vehicle, YawCmd};
use proto::autopilot::{Flavour, Mode};
use std::time::Duration;

fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// What a control asks of the vehicle: the horizontal demand and a vertical velocity.
struct Ask {
    h: Demand,
    vz: f64,
    /// A position + velocity path on both horizontal axes, set at this time (for the ideal
    /// vehicle, which flies it exactly).
    path_since: Option<Duration>,
}

impl Ask {
    fn still() -> Self {
        Ask {
            h: Demand {
                pos: None,
                vel: [0.0; 2],
            },
            vz: 0.0,
            path_since: None,
        }
    }

    fn at(xy: [f64; 2], vz: f64) -> Self {
        Ask {
            h: Demand {
                pos: Some(xy),
                vel: [0.0; 2],
            },
            vz,
            path_since: None,
        }
    }
}

impl Vehicle {
    /// Integrates physics to `now` without running timers or streams (the fleet's collision
    /// checks sample every vehicle at the same instant this way).
    pub fn advance_physics(&mut self, now: Duration) {
        self.integrate_to(now);
    }

    pub(super) fn integrate_to(&mut self, now: Duration) {
        let dt = self.cfg.physics_dt;
        if self.t + dt > now {
            return;
        }
        // Once per call rather than per step: a 250-vehicle lock-step takes 2 million steps.
        let delay = self.response_delay();
        while self.t + dt <= now {
            self.step(dt.as_secs_f64(), delay);
            self.t += dt;
        }
    }

    /// From a control's setting to its first effect.
    fn response_delay(&self) -> Duration {
        let m = &self.cfg.model;
        if m.ideal {
            Duration::ZERO
        } else {
            Duration::from_secs_f64(m.horizontal.delay.max(0.0))
        }
    }

    /// The control the physics flies now: every control takes effect `delay` (the
    /// response's) after it was set.
    fn update_applied(&mut self, delay: Duration) {
        let last = self.pending.back().map_or(self.applied, |(_, c)| *c);
        if last != self.control {
            self.pending.push_back((self.t, self.control));
        }
        while let Some(&(at, c)) = self.pending.front() {
            if at + delay > self.t {
                break;
            }
            self.applied = c;
            self.pending.pop_front();
        }
    }

    /// What control `c` asks for, given where the vehicle is.
    fn ask(&self, c: Control) -> Ask {
        let kp = self.cfg.model.kp;
        let p = self.pos;
        let hold_z = |z: f64| kp * (z - p[2]);
        match c {
            Control::Ground | Control::Fall => Ask::still(),
            Control::Hold(t) => Ask::at([t[0], t[1]], hold_z(t[2])),
            Control::Velocity(v) => Ask {
                h: Demand {
                    pos: None,
                    vel: [v[0], v[1]],
                },
                vz: v[2],
                path_since: None,
            },
            Control::Target { pos, vel, since } => {
                let ff = |i: usize| vel[i].unwrap_or(0.0);
                let vz = match pos[2] {
                    Some(z) => hold_z(z) + ff(2),
                    None => ff(2),
                };
                match (pos[0], pos[1]) {
                    (Some(x), Some(y)) => Ask {
                        h: Demand {
                            pos: Some([x, y]),
                            vel: [ff(0), ff(1)],
                        },
                        vz,
                        path_since: Some(since),
                    },
                    // PX4 mixes axes: a position on one horizontal axis only is flown as a
                    // velocity towards it.
                    _ => {
                        let kpos = self.cfg.model.horizontal.kpos;
                        let axis = |i: usize| match pos[i] {
                            Some(q) => ff(i) + kpos * (q - p[i]),
                            None => ff(i),
                        };
                        Ask {
                            h: Demand {
                                pos: None,
                                vel: [axis(0), axis(1)],
                            },
                            vz,
                            path_since: None,
                        }
                    }
                }
            }
            Control::Takeoff { alt, xy, lift_at } => {
                if self.t < lift_at {
                    return Ask::still();
                }
                // PX4 ramps the climb rate up over MPC_TKO_RAMP_T.
                let ramp = if self.prof.takeoff_ramp.is_zero() {
                    1.0
                } else {
                    ((self.t - lift_at).as_secs_f64() / self.prof.takeoff_ramp.as_secs_f64())
                        .min(1.0)
                };
                let limit = (self.prof.takeoff_speed * ramp).max(0.1);
                Ask::at(xy, hold_z(-alt).max(-limit))
            }
            Control::Land { xy } => Ask::at(xy, self.prof.land_speed),
            Control::Rtl { alt, phase } => match phase {
                RtlPhase::Climb => Ask {
                    vz: hold_z(-alt).max(-self.prof.takeoff_speed),
                    ..Ask::still()
                },
                RtlPhase::Return => Ask {
                    h: Demand {
                        pos: None,
                        vel: limit([-kp * p[0], -kp * p[1]], self.prof.cruise_speed),
                    },
                    vz: hold_z(-alt),
                    path_since: None,
                },
                RtlPhase::Land => Ask::at([0.0, 0.0], self.prof.land_speed),
            },
        }
    }

    /// Phase changes that physics triggers: a takeoff at height, RTL's climb and return done.
    fn physical_transitions(&mut self) {
        match self.control {
            Control::Takeoff { alt, xy, .. }
                if -self.pos[2] >= alt - self.prof.takeoff_done_within =>
            {
                self.control = Control::Hold([xy[0], xy[1], -alt]);
                if self.cfg.flavour == Flavour::Px4 && self.mode == Mode::Takeoff {
                    self.mode = Mode::Loiter;
                    tracing::info!(
                        sys = self.cfg.system_id,
                        t = self.t.as_secs_f64(),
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
    }

    /// Horizontal acceleration for one step of `dt`.
    fn horizontal(&mut self, ask: &Ask, dt: f64) -> [f64; 2] {
        let m = &self.cfg.model;
        let p = [self.pos[0], self.pos[1]];
        let v = [self.vel[0], self.vel[1]];
        if !m.ideal {
            return self
                .response
                .step(&m.horizontal, ask.h, m.v_max_h, p, v, dt);
        }
        // The ideal vehicle: velocity equals the command at once; on a position + velocity
        // path it is on the path at the end of this step.
        let want = match (ask.h.pos, ask.path_since) {
            (Some(q), Some(since)) => {
                let ahead = (self.t + self.cfg.physics_dt)
                    .saturating_sub(since)
                    .as_secs_f64();
                std::array::from_fn(|i| (q[i] + ask.h.vel[i] * ahead - p[i]) / dt)
            }
            (Some(q), None) => {
                let u = std::array::from_fn(|i| ask.h.vel[i] + m.kp * (q[i] - p[i]));
                limit(u, m.v_max_h)
            }
            (None, _) => limit(ask.h.vel, m.v_max_h),
        };
        std::array::from_fn(|i| (want[i] - v[i]) / dt)
    }

    fn step(&mut self, dt: f64, delay: Duration) {
        let t = self.t;
        self.physical_transitions();
        self.update_applied(delay);
        let mut ask = self.ask(self.applied);
        // Motors need a moment after arming before they can lift the vehicle (PX4
        // COM_SPOOLUP_TIME); takeoffs carry their own spool-up.
        let spooling = self.on_ground
            && self.t < self.armed_at + Duration::from_secs(1)
            && !matches!(self.applied, Control::Takeoff { .. });
        if !self.armed || spooling {
            ask = Ask::still();
        }
        ask.vz = ask
            .vz
            .clamp(-self.cfg.model.v_max_up, self.cfg.model.v_max_down);
        if matches!(self.applied, Control::Fall) || matches!(self.control, Control::Fall) {
            ask = Ask {
                vz: 10.0,
                ..Ask::still()
            };
        }

        if self.on_ground {
            // Lift off only when armed and asked to climb.
            if self.armed && ask.vz < -0.05 {
                self.on_ground = false;
                self.took_off = true;
                self.touchdown_at = None;
            } else {
                self.vel = [0.0; 3];
                self.acc = [0.0; 3];
                self.pos[2] = 0.0;
                self.yaw_rate = 0.0;
                self.response = ResponseState::settled(
                    &self.cfg.model.horizontal,
                    [self.pos[0], self.pos[1]],
                    [0.0; 2],
                );
                return;
            }
        }

        let a_h = self.horizontal(&ask, dt);
        let mut dvz = if self.cfg.model.tau_z > 0.0 {
            (ask.vz - self.vel[2]) * (dt / self.cfg.model.tau_z).min(1.0)
        } else {
            ask.vz - self.vel[2]
        };
        dvz = dvz.clamp(-self.cfg.model.a_max_z * dt, self.cfg.model.a_max_z * dt);
        let acc = [a_h[0], a_h[1], dvz / dt];
        for (i, a) in acc.iter().enumerate() {
            self.acc[i] = *a;
            self.vel[i] += a * dt;
            self.pos[i] += self.vel[i] * dt;
        }

        let rate = match self.yaw_cmd {
            YawCmd::Hold => 0.0,
            YawCmd::Angle(y) => 2.0 * wrap_pi(y - self.yaw),
            YawCmd::Rate(r) => r,
        };
        self.yaw_rate = rate.clamp(-self.cfg.model.yaw_rate_max, self.cfg.model.yaw_rate_max);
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
