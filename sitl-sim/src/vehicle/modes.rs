//! Commands, SET_MODE and failsafes all change the mode; one place decides what a flavour allows.

use super::{Control, RtlPhase, Stream, Vehicle};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use std::time::Duration;

impl Vehicle {
    pub(super) fn set_mode(&mut self, now: Duration, mode: Mode) {
        let changed = mode != self.mode;
        self.mode = mode;
        let pos = self.pos;
        match mode {
            Mode::Offboard => match self.cfg.flavour {
                Flavour::ArduPilot if !self.on_ground => {
                    self.control = Control::Hold(pos);
                    self.guided_vel_at = None;
                }
                // PX4 flies the latest set-point from the moment it enters OFFBOARD.
                Flavour::Px4 if self.armed => self.apply_offboard(now),
                _ => {}
            },
            Mode::Loiter | Mode::PosHold | Mode::AltHold | Mode::Stabilize | Mode::Brake => {
                if !self.on_ground {
                    self.control = Control::Hold(pos);
                }
            }
            Mode::Land => {
                if !self.on_ground {
                    self.control = Control::Land {
                        xy: [pos[0], pos[1]],
                    };
                }
            }
            Mode::Rtl => {
                if !self.on_ground {
                    let d = pos[0].hypot(pos[1]);
                    let alt = (-pos[2]).max(
                        self.prof
                            .rtl_min_alt
                            .max(d.min(self.prof.rtl_max_alt))
                            .min(self.prof.rtl_max_alt),
                    );
                    self.control = Control::Rtl {
                        alt,
                        phase: RtlPhase::Climb,
                    };
                }
            }
            Mode::Takeoff => {
                let alt = self.prof.default_takeoff_alt;
                self.start_takeoff(now, alt);
            }
            Mode::Manual | Mode::Mission => {}
        }
        if mode != Mode::Offboard {
            self.guided_vel_at = None;
        }
        // ArduPilot sends a heartbeat at once on a mode change (seen 1-6 ms after the command).
        if changed && self.cfg.flavour == Flavour::ArduPilot {
            let hb = self.make(Stream::Heartbeat, now);
            self.outbox.push_back(hb);
        }
    }

    /// Whether `mode` may be entered now, and the refusal if not.
    fn mode_allowed(&self, now: Duration, mode: Mode) -> Result<(), (MavResult, Option<String>)> {
        match self.cfg.flavour {
            Flavour::Px4 => {
                let name = match mode {
                    Mode::Offboard => "Offboard",
                    Mode::Loiter => "Hold",
                    Mode::Takeoff => "Takeoff",
                    Mode::Land => "Land",
                    Mode::Rtl => "Return",
                    Mode::Mission => "Mission",
                    Mode::PosHold => "Position",
                    Mode::AltHold => "Altitude",
                    Mode::Stabilize => "Stabilized",
                    Mode::Manual => "Manual",
                    Mode::Brake => "Brake",
                };
                let refuse = || {
                    Err((
                        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                        Some(format!("Switching to {name} is currently not available")),
                    ))
                };
                match mode {
                    // No RC on a SITL: the manual modes have no pilot input.
                    Mode::Manual | Mode::Stabilize | Mode::AltHold | Mode::PosHold => refuse(),
                    // No mission is ever uploaded to this simulator.
                    Mode::Mission | Mode::Brake => refuse(),
                    Mode::Offboard => {
                        if !self.local_position_valid(now)
                            || (self.armed && !self.offboard_available(now))
                        {
                            refuse()
                        } else {
                            Ok(())
                        }
                    }
                    Mode::Loiter | Mode::Takeoff | Mode::Land => {
                        if self.local_position_valid(now) {
                            Ok(())
                        } else {
                            refuse()
                        }
                    }
                    Mode::Rtl => {
                        if self.ready(now) {
                            Ok(())
                        } else {
                            refuse()
                        }
                    }
                }
            }
            Flavour::ArduPilot => {
                let needs_position = matches!(
                    mode,
                    Mode::Loiter | Mode::PosHold | Mode::Rtl | Mode::Brake | Mode::Mission
                );
                if needs_position && !self.ready(now) {
                    return Err((
                        MavResult::MAV_RESULT_FAILED,
                        Some(format!(
                            "Mode change to {} failed: requires position",
                            mode.name(Flavour::ArduPilot)
                        )),
                    ));
                }
                if mode == Mode::Mission {
                    return Err((
                        MavResult::MAV_RESULT_FAILED,
                        Some("Mode change to AUTO failed: no mission".into()),
                    ));
                }
                Ok(())
            }
        }
    }

    pub(super) fn try_mode(&mut self, now: Duration, mode: Mode) -> MavResult {
        match self.mode_allowed(now, mode) {
            Ok(()) => {
                self.set_mode(now, mode);
                MavResult::MAV_RESULT_ACCEPTED
            }
            Err((r, text)) => {
                if let Some(t) = text {
                    self.text(MavSeverity::MAV_SEVERITY_CRITICAL, &t);
                }
                r
            }
        }
    }

    pub(super) fn set_mode_message(&mut self, now: Duration, m: &SET_MODE_DATA) {
        if !m
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        {
            return;
        }
        let mode = Mode::decode(self.cfg.flavour, m.custom_mode);
        match self.cfg.flavour {
            // PX4 turns SET_MODE into a DO_SET_MODE command and acknowledges that.
            Flavour::Px4 => {
                self.stats.commands += 1;
                let r = match mode {
                    Some(mode) => self.try_mode(now, mode),
                    None => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                };
                if r != MavResult::MAV_RESULT_ACCEPTED {
                    self.stats.commands_rejected += 1;
                }
                self.ack(MavCmd::MAV_CMD_DO_SET_MODE, r);
            }
            // ArduPilot: no ACK; only the heartbeat shows the new mode.
            Flavour::ArduPilot => {
                if let Some(mode) = mode {
                    let _ = self.try_mode(now, mode);
                }
            }
        }
    }
}
