//! Deadlines sit beside the code they fire, so `poll_timeout` cannot fall out of step with it.

use super::{Control, Vehicle};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use std::time::Duration;

impl Vehicle {
    /// The earliest time a timer below or a physical phase change may fire.
    pub(super) fn next_timer_due(&self) -> Duration {
        let mut next = Duration::MAX;
        if self.cfg.flavour == Flavour::Px4 && !self.boot_ack_sent {
            next = next.min(Duration::from_secs(1));
        }
        if !self.ready(self.t) {
            next = next.min(self.cfg.boot_delay);
        }
        if self.armed
            && self.mode == Mode::Offboard
            && self.cfg.flavour == Flavour::Px4
            && let Some(l) = self.last_sp
        {
            next = next.min(l + self.cfg.offboard_loss_timeout);
        }
        if let (Some(at), Control::Velocity(_)) = (self.guided_vel_at, self.control) {
            next = next.min(at + self.cfg.guided_timeout);
        }
        if self.armed && self.on_ground {
            match self.touchdown_at {
                Some(td) => next = next.min(td + self.prof.land_disarm_delay),
                None if !self.took_off => {
                    next = next.min(self.armed_at + self.prof.preflight_disarm)
                }
                None => {}
            }
        }
        // Phases that end on a physical event need a look every few steps.
        if matches!(
            self.control,
            Control::Takeoff { .. } | Control::Land { .. } | Control::Rtl { .. } | Control::Fall
        ) {
            next = next.min(self.t + Duration::from_millis(10));
        }
        next
    }

    /// Timers that depend only on sim time: failsafes, time-outs, auto-disarm, boot.
    pub(super) fn run_timers(&mut self, now: Duration) {
        // PX4 SITL sends one unrequested COMMAND_ACK for command 211 while it boots (seen on
        // the real one); clients must ignore ACKs they did not ask for.
        if self.cfg.flavour == Flavour::Px4 && !self.boot_ack_sent && now >= Duration::from_secs(1)
        {
            self.boot_ack_sent = true;
            self.ack(MavCmd::MAV_CMD_DO_GRIPPER, MavResult::MAV_RESULT_ACCEPTED);
        }
        if self.ready(now) && !self.status_announced_ready {
            self.status_announced_ready = true;
            if self.cfg.flavour == Flavour::ArduPilot {
                self.text(MavSeverity::MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS");
            }
        }
        if self.cfg.flavour == Flavour::Px4 && self.armed && self.mode == Mode::Offboard {
            let lost = match self.last_sp {
                Some(l) => now >= l + self.cfg.offboard_loss_timeout,
                None => true,
            };
            if lost {
                self.stats.failsafes += 1;
                self.text(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Failsafe activated: offboard signal lost",
                );
                tracing::info!(
                    sys = self.cfg.system_id,
                    t = now.as_secs_f64(),
                    "offboard lost: RTL"
                );
                let fallback = if self.ready(now) {
                    Mode::Rtl
                } else {
                    Mode::Land
                };
                self.set_mode(now, fallback);
                if self.on_ground {
                    self.control = Control::Ground;
                }
            }
        }
        if let (Some(at), Control::Velocity(_)) = (self.guided_vel_at, self.control)
            && now >= at + self.cfg.guided_timeout
        {
            // GUID_TIMEOUT: stop and hold, staying in GUIDED.
            self.control = Control::Velocity([0.0; 3]);
            self.guided_vel_at = None;
        }
        if self.armed && self.on_ground {
            let disarm = match self.touchdown_at {
                Some(td) => now >= td + self.prof.land_disarm_delay,
                None => {
                    !self.took_off
                        && now >= self.armed_at + self.prof.preflight_disarm
                        && !matches!(self.control, Control::Takeoff { .. })
                }
            };
            if disarm {
                tracing::info!(
                    sys = self.cfg.system_id,
                    t = now.as_secs_f64(),
                    "auto-disarm on the ground"
                );
                self.do_disarm(now);
                if self.cfg.flavour == Flavour::Px4 {
                    self.text(
                        MavSeverity::MAV_SEVERITY_INFO,
                        "Disarmed by auto preflight disarming",
                    );
                }
            }
        }
    }
}
