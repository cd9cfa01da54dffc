//! Each flavour answers the same COMMAND_LONG differently; the answers sit together to compare.

use super::{Control, Stream, Vehicle};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use std::time::Duration;

/// `MAV_CMD_COMPONENT_ARM_DISARM` param2 that forces a disarm in flight (both autopilots).
const FORCE_DISARM_MAGIC: f32 = 21196.0;

impl Vehicle {
    pub(super) fn command(&mut self, now: Duration, c: &COMMAND_LONG_DATA) -> MavResult {
        use MavResult::*;
        let px4 = self.cfg.flavour == Flavour::Px4;
        let rejected_nan = |v: &mut Self| {
            v.stats.non_finite += 1;
            if px4 {
                MAV_RESULT_DENIED
            } else {
                MAV_RESULT_FAILED
            }
        };
        match c.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if !c.param1.is_finite() {
                    return rejected_nan(self);
                }
                if c.param1 == 1.0 {
                    self.arm(now)
                } else if c.param1 == 0.0 {
                    self.disarm(now, c.param2 == FORCE_DISARM_MAGIC)
                } else if px4 {
                    MAV_RESULT_DENIED
                } else {
                    MAV_RESULT_UNSUPPORTED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                if !(c.param1.is_finite() && c.param2.is_finite()) {
                    return rejected_nan(self);
                }
                let Some(mode) =
                    Mode::from_do_set_mode(self.cfg.flavour, c.param1, c.param2, c.param3)
                else {
                    return if px4 {
                        MAV_RESULT_TEMPORARILY_REJECTED
                    } else {
                        MAV_RESULT_FAILED
                    };
                };
                self.try_mode(now, mode)
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => self.takeoff_command(now, c.param7),
            MavCmd::MAV_CMD_NAV_LAND => {
                if px4 {
                    self.set_mode(now, Mode::Land);
                    MAV_RESULT_ACCEPTED
                } else {
                    self.try_mode(now, Mode::Land)
                }
            }
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => self.try_mode(now, Mode::Rtl),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => self.set_message_interval(now, c),
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => self.get_message_interval(c),
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                if !c.param1.is_finite() {
                    self.stats.non_finite += 1;
                    return MAV_RESULT_DENIED;
                }
                self.request_message(now, c.param1 as u32)
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                self.request_message(now, AUTOPILOT_VERSION_DATA::ID)
            }
            MavCmd::MAV_CMD_GET_HOME_POSITION => self.request_message(now, HOME_POSITION_DATA::ID),
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    /// Messages that must follow the ACK (a requested message goes out after its ACK).
    pub(super) fn after_command(&mut self, now: Duration, c: &COMMAND_LONG_DATA, r: MavResult) {
        if r != MavResult::MAV_RESULT_ACCEPTED {
            return;
        }
        let id = match c.command {
            MavCmd::MAV_CMD_REQUEST_MESSAGE => c.param1 as u32,
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => AUTOPILOT_VERSION_DATA::ID,
            MavCmd::MAV_CMD_GET_HOME_POSITION => HOME_POSITION_DATA::ID,
            _ => return,
        };
        if id == AUTOPILOT_VERSION_DATA::ID {
            let m = self.autopilot_version();
            self.outbox.push_back(m);
        } else if let Some(s) = Stream::from_msg_id(id) {
            let m = self.make(s, now);
            self.outbox.push_back(m);
        }
    }

    fn request_message(&mut self, now: Duration, id: u32) -> MavResult {
        if id == AUTOPILOT_VERSION_DATA::ID {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        match Stream::from_msg_id(id) {
            Some(s) if self.stream_allowed(s, now) => MavResult::MAV_RESULT_ACCEPTED,
            Some(_) => MavResult::MAV_RESULT_FAILED,
            None if self.cfg.flavour == Flavour::Px4 => MavResult::MAV_RESULT_DENIED,
            None => MavResult::MAV_RESULT_FAILED,
        }
    }

    fn arm(&mut self, now: Duration) -> MavResult {
        use MavResult::*;
        if self.armed {
            return MAV_RESULT_ACCEPTED;
        }
        match self.cfg.flavour {
            Flavour::Px4 => {
                if !self.ready(now) {
                    self.text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Arming denied: Resolve system health failures first",
                    );
                    return MAV_RESULT_TEMPORARILY_REJECTED;
                }
                if self.mode == Mode::Offboard && !self.offboard_available(now) {
                    self.text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Arming denied: offboard signal lost",
                    );
                    return MAV_RESULT_TEMPORARILY_REJECTED;
                }
                if matches!(self.mode, Mode::Rtl | Mode::Land) {
                    self.text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Arming denied: not possible in this flight mode",
                    );
                    return MAV_RESULT_TEMPORARILY_REJECTED;
                }
            }
            Flavour::ArduPilot => {
                if !self.ready(now) {
                    self.text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Arm: Need Position Estimate",
                    );
                    return MAV_RESULT_FAILED;
                }
                if matches!(
                    self.mode,
                    Mode::Rtl | Mode::Land | Mode::Brake | Mode::Mission
                ) {
                    self.text(MavSeverity::MAV_SEVERITY_CRITICAL, "Arm: Mode not armable");
                    return MAV_RESULT_FAILED;
                }
            }
        }
        self.armed = true;
        self.armed_at = now;
        self.took_off = false;
        self.touchdown_at = None;
        if self.cfg.flavour == Flavour::Px4 {
            self.text(MavSeverity::MAV_SEVERITY_INFO, "Armed by external command");
            if self.mode == Mode::Offboard {
                self.apply_offboard(now);
            }
            if let Control::Takeoff { alt, xy, .. } = self.control {
                self.control = Control::Takeoff {
                    alt,
                    xy,
                    lift_at: now + self.prof.spool_up,
                };
            }
        }
        MAV_RESULT_ACCEPTED
    }

    fn disarm(&mut self, now: Duration, force: bool) -> MavResult {
        if !self.armed {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if !self.on_ground && !force {
            return match self.cfg.flavour {
                Flavour::Px4 => {
                    self.text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Disarming denied: not landed",
                    );
                    MavResult::MAV_RESULT_DENIED
                }
                Flavour::ArduPilot => {
                    self.text(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "Rejecting disarm: not landed",
                    );
                    MavResult::MAV_RESULT_FAILED
                }
            };
        }
        self.do_disarm(now);
        MavResult::MAV_RESULT_ACCEPTED
    }

    pub(super) fn do_disarm(&mut self, _now: Duration) {
        self.armed = false;
        self.control = if self.on_ground {
            Control::Ground
        } else {
            Control::Fall
        };
        self.guided_vel_at = None;
    }

    fn takeoff_command(&mut self, now: Duration, param7: f32) -> MavResult {
        use MavResult::*;
        match self.cfg.flavour {
            Flavour::Px4 => {
                if !self.local_position_valid(now) {
                    return MAV_RESULT_TEMPORARILY_REJECTED;
                }
                // param7 is AMSL on PX4; NaN means "the default takeoff altitude", and anything
                // lower than that is raised to it.
                let min = self.prof.default_takeoff_alt;
                let rel = if param7.is_finite() {
                    (param7 as f64 - self.cfg.home.alt_m).max(min)
                } else {
                    min
                };
                self.mode = Mode::Takeoff;
                self.start_takeoff(now, rel.max(-self.pos[2]));
                MAV_RESULT_ACCEPTED
            }
            Flavour::ArduPilot => {
                if !param7.is_finite() {
                    self.stats.non_finite += 1;
                    return MAV_RESULT_FAILED;
                }
                let user_takeoff = matches!(
                    self.mode,
                    Mode::Offboard | Mode::Loiter | Mode::PosHold | Mode::AltHold
                );
                if !self.armed || !self.on_ground || !user_takeoff || param7 <= 0.0 {
                    return MAV_RESULT_FAILED;
                }
                self.start_takeoff(now, param7 as f64);
                MAV_RESULT_ACCEPTED
            }
        }
    }

    pub(super) fn start_takeoff(&mut self, now: Duration, alt: f64) {
        let lift_at = match self.cfg.flavour {
            Flavour::Px4 => (self.armed_at + self.prof.spool_up).max(now),
            Flavour::ArduPilot => now + self.prof.spool_up,
        };
        let xy = [self.pos[0], self.pos[1]];
        if self.armed || self.cfg.flavour == Flavour::Px4 {
            self.control = Control::Takeoff { alt, xy, lift_at };
        }
    }
}
