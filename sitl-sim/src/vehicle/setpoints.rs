//! The flavours read one set-point differently (axes, frames, when it counts); that lives here.

use super::{Control, Vehicle, YawCmd};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode, TargetUse};
use std::time::Duration;

impl Vehicle {
    /// Applies a set-point; false when it is ignored.
    pub(super) fn setpoint(
        &mut self,
        now: Duration,
        sp: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) -> bool {
        let frame = sp.coordinate_frame;
        let (offset, body) = match frame {
            MavFrame::MAV_FRAME_LOCAL_NED => (false, false),
            MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (true, false),
            MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => (true, true),
            _ => {
                tracing::debug!(
                    sys = self.cfg.system_id,
                    ?frame,
                    "set-point frame not supported"
                );
                return false;
            }
        };
        let mut u = TargetUse::from_mask(sp.type_mask.bits());
        if self.cfg.flavour == Flavour::ArduPilot {
            // ArduPilot takes position, velocity and acceleration only on all axes at once.
            let all = |a: [bool; 3]| {
                if a.iter().all(|&b| b) {
                    [true; 3]
                } else {
                    [false; 3]
                }
            };
            u.pos = all(u.pos);
            u.vel = all(u.vel);
            u.acc = all(u.acc);
        }
        let p = [sp.x, sp.y, sp.z];
        let v = [sp.vx, sp.vy, sp.vz];
        let used_finite = (0..3)
            .all(|i| (!u.pos[i] || p[i].is_finite()) && (!u.vel[i] || v[i].is_finite()))
            && (!u.yaw || sp.yaw.is_finite())
            && (!u.yaw_rate || sp.yaw_rate.is_finite());
        if !used_finite {
            self.stats.non_finite += 1;
            tracing::debug!(
                sys = self.cfg.system_id,
                "set-point with a non-finite field rejected"
            );
            return false;
        }
        let (s, c) = self.yaw.sin_cos();
        let rot = |x: f64, y: f64| {
            if body {
                (c * x - s * y, s * x + c * y)
            } else {
                (x, y)
            }
        };
        let (px, py) = rot(f64::from(p[0]), f64::from(p[1]));
        let (vx, vy) = rot(f64::from(v[0]), f64::from(v[1]));
        let mut pos = [px, py, f64::from(p[2])];
        if offset {
            for (k, q) in pos.iter_mut().enumerate() {
                *q += self.pos[k];
            }
        }
        let vel = [vx, vy, f64::from(v[2])];
        let pos_t: [Option<f64>; 3] = std::array::from_fn(|i| u.pos[i].then_some(pos[i]));
        let vel_t: [Option<f64>; 3] = std::array::from_fn(|i| u.vel[i].then_some(vel[i]));
        let yaw_cmd = if u.yaw {
            YawCmd::Angle(f64::from(sp.yaw))
        } else if u.yaw_rate {
            YawCmd::Rate(f64::from(sp.yaw_rate))
        } else {
            YawCmd::Hold
        };
        match self.cfg.flavour {
            Flavour::Px4 => {
                if !u.any_pos() && !u.any_vel() {
                    // Acceleration-only and empty set-points are not modelled (see docs/sitl.md).
                    return false;
                }
                // A gap of more than 0.5 s (a stream slower than 2 Hz) restarts the count.
                match self.last_sp {
                    Some(l) if now.saturating_sub(l) <= Duration::from_millis(500) => {}
                    _ => self.sp_stream_start = Some(now),
                }
                self.last_sp = Some(now);
                let control = if u.all_vel() && !u.any_pos() {
                    Control::Velocity(vel)
                } else {
                    Control::Target {
                        pos: pos_t,
                        vel: vel_t,
                        since: now,
                    }
                };
                self.px4_target = Some((control, yaw_cmd));
                if self.mode == Mode::Offboard && self.armed {
                    self.apply_offboard(now);
                }
                true
            }
            Flavour::ArduPilot => {
                if self.mode != Mode::Offboard || !self.armed || self.on_ground {
                    return false;
                }
                self.yaw_cmd = yaw_cmd;
                if u.all_pos() {
                    self.control = Control::Target {
                        pos: pos_t,
                        vel: if u.all_vel() { vel_t } else { [None; 3] },
                        since: now,
                    };
                    self.guided_vel_at = None;
                } else if u.all_vel() {
                    self.control = Control::Velocity(vel);
                    self.guided_vel_at = Some(now);
                } else if u.any_acc() {
                    return false;
                } else {
                    // "Input is not valid so stop": ArduPilot holds where it is.
                    self.control = Control::Hold(self.pos);
                    self.guided_vel_at = None;
                }
                true
            }
        }
    }

    pub(super) fn apply_offboard(&mut self, _now: Duration) {
        if let Some((c, y)) = self.px4_target {
            self.control = c;
            self.yaw_cmd = y;
        }
    }

    pub(super) fn offboard_available(&self, now: Duration) -> bool {
        match (self.last_sp, self.sp_stream_start) {
            // PX4 takes the signal as valid once it has streamed (> 2 Hz) for more than a
            // second, and as lost after COM_OF_LOSS_T without a set-point.
            (Some(last), Some(start)) => {
                now.saturating_sub(last) < self.cfg.offboard_loss_timeout
                    && now.saturating_sub(start) >= Duration::from_secs(1)
            }
            _ => false,
        }
    }
}
