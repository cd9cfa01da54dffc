//! What the companion and the simulated autopilots must agree on about PX4 and ArduPilot.
//!
//! The two autopilots encode flight modes differently in `HEARTBEAT.custom_mode`, take mode
//! changes with different `DO_SET_MODE` parameters and accept different set-point masks. This
//! module is the one place that knows those encodings, so a mode the companion asks for is the
//! mode the SITL (or the real autopilot) understands. It is pure: no IO, no clock.
//!
//! It also defines the lock-step echo convention ([`lockstep_echo`]): how a set-point says which
//! telemetry sample it answers.

use mavlink::dialects::ardupilotmega::{MavAutopilot, PositionTargetTypemask};
use std::fmt;
use std::str::FromStr;

/// Which autopilot a vehicle runs (or a SITL imitates).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Flavour {
    Px4,
    ArduPilot,
}

impl Flavour {
    /// The `HEARTBEAT.autopilot` value this autopilot sends.
    pub fn mav_autopilot(self) -> MavAutopilot {
        match self {
            Flavour::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            Flavour::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        }
    }

    /// The flavour announced by a heartbeat's `autopilot` field, if it is one of ours.
    pub fn from_mav_autopilot(a: MavAutopilot) -> Option<Self> {
        match a {
            MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Flavour::Px4),
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Flavour::ArduPilot),
            _ => None,
        }
    }

    /// The mode in which a companion flies the vehicle with set-points (OFFBOARD / GUIDED).
    pub fn offboard_mode(self) -> Mode {
        Mode::Offboard
    }

    pub fn name(self) -> &'static str {
        match self {
            Flavour::Px4 => "px4",
            Flavour::ArduPilot => "ardupilot",
        }
    }
}

impl fmt::Display for Flavour {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown autopilot flavour `{0}` (expected px4 or ardupilot)")]
pub struct UnknownFlavour(pub String);

impl FromStr for Flavour {
    type Err = UnknownFlavour;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "px4" => Ok(Flavour::Px4),
            "ardupilot" | "apm" | "arducopter" => Ok(Flavour::ArduPilot),
            _ => Err(UnknownFlavour(s.to_owned())),
        }
    }
}

/// The flight modes a formation flight meets, named by what they do. Not every mode exists on
/// both autopilots ([`Mode::encode`] returns `None` then).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// PX4 MANUAL. ArduPilot has no equivalent copter mode.
    Manual,
    /// PX4 STABILIZED, ArduPilot STABILIZE.
    Stabilize,
    /// PX4 ALTCTL, ArduPilot ALT_HOLD.
    AltHold,
    /// PX4 POSCTL, ArduPilot POSHOLD.
    PosHold,
    /// PX4 OFFBOARD, ArduPilot GUIDED: the modes that follow external set-points.
    Offboard,
    /// PX4 AUTO.TAKEOFF. ArduPilot takes off inside GUIDED.
    Takeoff,
    /// PX4 AUTO.LOITER (Hold), ArduPilot LOITER.
    Loiter,
    /// PX4 AUTO.MISSION, ArduPilot AUTO.
    Mission,
    /// PX4 AUTO.RTL, ArduPilot RTL.
    Rtl,
    /// PX4 AUTO.LAND, ArduPilot LAND.
    Land,
    /// ArduPilot BRAKE. PX4 has no equivalent.
    Brake,
}

/// PX4 main modes (`custom_mode` bits 16..24).
pub mod px4 {
    pub const MAIN_MANUAL: u8 = 1;
    pub const MAIN_ALTCTL: u8 = 2;
    pub const MAIN_POSCTL: u8 = 3;
    pub const MAIN_AUTO: u8 = 4;
    pub const MAIN_ACRO: u8 = 5;
    pub const MAIN_OFFBOARD: u8 = 6;
    pub const MAIN_STABILIZED: u8 = 7;
    /// PX4 AUTO sub modes (`custom_mode` bits 24..32).
    pub const SUB_AUTO_READY: u8 = 1;
    pub const SUB_AUTO_TAKEOFF: u8 = 2;
    pub const SUB_AUTO_LOITER: u8 = 3;
    pub const SUB_AUTO_MISSION: u8 = 4;
    pub const SUB_AUTO_RTL: u8 = 5;
    pub const SUB_AUTO_LAND: u8 = 6;

    /// PX4 packs the main mode into bits 16..24 and the sub mode into bits 24..32.
    pub const fn custom_mode(main: u8, sub: u8) -> u32 {
        ((main as u32) << 16) | ((sub as u32) << 24)
    }

    /// (main, sub) of a PX4 `custom_mode`.
    pub const fn split(custom_mode: u32) -> (u8, u8) {
        (
            ((custom_mode >> 16) & 0xff) as u8,
            ((custom_mode >> 24) & 0xff) as u8,
        )
    }
}

/// ArduCopter mode numbers (`custom_mode` is the plain number).
pub mod ardupilot {
    pub const STABILIZE: u32 = 0;
    pub const ACRO: u32 = 1;
    pub const ALT_HOLD: u32 = 2;
    pub const AUTO: u32 = 3;
    pub const GUIDED: u32 = 4;
    pub const LOITER: u32 = 5;
    pub const RTL: u32 = 6;
    pub const CIRCLE: u32 = 7;
    pub const LAND: u32 = 9;
    pub const POSHOLD: u32 = 16;
    pub const BRAKE: u32 = 17;
}

impl Mode {
    /// All modes, for tables and tests.
    pub const ALL: [Mode; 11] = [
        Mode::Manual,
        Mode::Stabilize,
        Mode::AltHold,
        Mode::PosHold,
        Mode::Offboard,
        Mode::Takeoff,
        Mode::Loiter,
        Mode::Mission,
        Mode::Rtl,
        Mode::Land,
        Mode::Brake,
    ];

    /// The `HEARTBEAT.custom_mode` (and `SET_MODE.custom_mode`) of this mode on `flavour`.
    pub fn encode(self, flavour: Flavour) -> Option<u32> {
        use px4::*;
        match flavour {
            Flavour::Px4 => Some(match self {
                Mode::Manual => custom_mode(MAIN_MANUAL, 0),
                Mode::Stabilize => custom_mode(MAIN_STABILIZED, 0),
                Mode::AltHold => custom_mode(MAIN_ALTCTL, 0),
                Mode::PosHold => custom_mode(MAIN_POSCTL, 0),
                Mode::Offboard => custom_mode(MAIN_OFFBOARD, 0),
                Mode::Takeoff => custom_mode(MAIN_AUTO, SUB_AUTO_TAKEOFF),
                Mode::Loiter => custom_mode(MAIN_AUTO, SUB_AUTO_LOITER),
                Mode::Mission => custom_mode(MAIN_AUTO, SUB_AUTO_MISSION),
                Mode::Rtl => custom_mode(MAIN_AUTO, SUB_AUTO_RTL),
                Mode::Land => custom_mode(MAIN_AUTO, SUB_AUTO_LAND),
                Mode::Brake => return None,
            }),
            Flavour::ArduPilot => Some(match self {
                Mode::Manual | Mode::Takeoff => return None,
                Mode::Stabilize => ardupilot::STABILIZE,
                Mode::AltHold => ardupilot::ALT_HOLD,
                Mode::PosHold => ardupilot::POSHOLD,
                Mode::Offboard => ardupilot::GUIDED,
                Mode::Loiter => ardupilot::LOITER,
                Mode::Mission => ardupilot::AUTO,
                Mode::Rtl => ardupilot::RTL,
                Mode::Land => ardupilot::LAND,
                Mode::Brake => ardupilot::BRAKE,
            }),
        }
    }

    /// The mode a heartbeat's `custom_mode` names, if it is one of [`Mode::ALL`].
    pub fn decode(flavour: Flavour, custom_mode: u32) -> Option<Mode> {
        Mode::ALL
            .into_iter()
            .find(|m| m.encode(flavour) == Some(custom_mode))
    }

    /// The mode a `COMMAND_LONG` `MAV_CMD_DO_SET_MODE` asks for. PX4 takes the main mode in
    /// param2 and the sub mode in param3; ArduPilot takes its mode number in param2. param1
    /// must carry `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`.
    pub fn from_do_set_mode(
        flavour: Flavour,
        param1: f32,
        param2: f32,
        param3: f32,
    ) -> Option<Mode> {
        if !(param1.is_finite() && param2.is_finite()) || (param1 as u32) & 1 == 0 {
            return None;
        }
        if !(0.0..=255.0).contains(&param2) || param2.fract() != 0.0 {
            return None;
        }
        match flavour {
            Flavour::Px4 => {
                let sub = if param3.is_finite() && (0.0..=255.0).contains(&param3) {
                    param3 as u8
                } else {
                    0
                };
                let main = param2 as u8;
                // PX4 fills in the default sub mode when AUTO is asked for without one.
                let sub = if main == px4::MAIN_AUTO && sub == 0 {
                    px4::SUB_AUTO_LOITER
                } else if main == px4::MAIN_AUTO {
                    sub
                } else {
                    0
                };
                Mode::decode(flavour, px4::custom_mode(main, sub))
            }
            Flavour::ArduPilot => Mode::decode(flavour, param2 as u32),
        }
    }

    /// `(param1, param2, param3)` of a `MAV_CMD_DO_SET_MODE` asking for this mode.
    pub fn do_set_mode_params(self, flavour: Flavour) -> Option<(f32, f32, f32)> {
        let cm = self.encode(flavour)?;
        let custom = 1.0; // MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        Some(match flavour {
            Flavour::Px4 => {
                let (main, sub) = px4::split(cm);
                (custom, main as f32, sub as f32)
            }
            Flavour::ArduPilot => (custom, cm as f32, 0.0),
        })
    }

    /// The name the autopilot's own tools show for this mode.
    pub fn name(self, flavour: Flavour) -> &'static str {
        match flavour {
            Flavour::Px4 => match self {
                Mode::Manual => "MANUAL",
                Mode::Stabilize => "STABILIZED",
                Mode::AltHold => "ALTCTL",
                Mode::PosHold => "POSCTL",
                Mode::Offboard => "OFFBOARD",
                Mode::Takeoff => "AUTO.TAKEOFF",
                Mode::Loiter => "AUTO.LOITER",
                Mode::Mission => "AUTO.MISSION",
                Mode::Rtl => "AUTO.RTL",
                Mode::Land => "AUTO.LAND",
                Mode::Brake => "(none)",
            },
            Flavour::ArduPilot => match self {
                Mode::Manual | Mode::Takeoff => "(none)",
                Mode::Stabilize => "STABILIZE",
                Mode::AltHold => "ALT_HOLD",
                Mode::PosHold => "POSHOLD",
                Mode::Offboard => "GUIDED",
                Mode::Loiter => "LOITER",
                Mode::Mission => "AUTO",
                Mode::Rtl => "RTL",
                Mode::Land => "LAND",
                Mode::Brake => "BRAKE",
            },
        }
    }
}

/// A readable name for any `custom_mode` a heartbeat carries, also for modes outside
/// [`Mode::ALL`]: PX4's main and sub modes by their names in PX4's `px4_custom_mode.h`
/// (e.g. 335806464 is "AUTO (sub-mode 20)", a sub-mode newer than that list), ArduPilot's
/// copter mode numbers.
pub fn describe_mode(flavour: Flavour, custom_mode: u32) -> String {
    if let Some(m) = Mode::decode(flavour, custom_mode) {
        return m.name(flavour).to_owned();
    }
    match flavour {
        Flavour::Px4 => {
            let (main, sub) = px4::split(custom_mode);
            let main_name = match main {
                px4::MAIN_MANUAL => "MANUAL",
                px4::MAIN_ALTCTL => "ALTCTL",
                px4::MAIN_POSCTL => "POSCTL",
                px4::MAIN_AUTO => "AUTO",
                px4::MAIN_ACRO => "ACRO",
                px4::MAIN_OFFBOARD => "OFFBOARD",
                px4::MAIN_STABILIZED => "STABILIZED",
                8 => "RATTITUDE",
                9 => "SIMPLE",
                10 => "TERMINATION",
                _ => return format!("custom mode {custom_mode} (PX4 main mode {main})"),
            };
            let sub_name = match (main, sub) {
                (_, 0) => return main_name.to_owned(),
                (px4::MAIN_AUTO, 1) => "READY",
                (px4::MAIN_AUTO, 8) => "FOLLOW_TARGET",
                (px4::MAIN_AUTO, 9) => "PRECLAND",
                (px4::MAIN_AUTO, 10) => "VTOL_TAKEOFF",
                (px4::MAIN_AUTO, s @ 11..=18) => {
                    return format!("AUTO.EXTERNAL{}", s - 10);
                }
                (px4::MAIN_POSCTL, 1) => "ORBIT",
                (px4::MAIN_POSCTL, 2) => "SLOW",
                _ => return format!("{main_name} (sub-mode {sub})"),
            };
            format!("{main_name}.{sub_name}")
        }
        Flavour::ArduPilot => {
            let name = match custom_mode {
                1 => "ACRO",
                3 => "AUTO",
                7 => "CIRCLE",
                11 => "DRIFT",
                13 => "SPORT",
                14 => "FLIP",
                15 => "AUTOTUNE",
                18 => "THROW",
                19 => "AVOID_ADSB",
                20 => "GUIDED_NOGPS",
                21 => "SMART_RTL",
                22 => "FLOWHOLD",
                23 => "FOLLOW",
                24 => "ZIGZAG",
                25 => "SYSTEMID",
                26 => "AUTOROTATE",
                27 => "AUTO_RTL",
                28 => "TURTLE",
                _ => return format!("custom mode {custom_mode}"),
            };
            name.to_owned()
        }
    }
}

/// `SET_POSITION_TARGET_LOCAL_NED.type_mask` values (a set bit means "ignore this field").
pub mod type_mask {
    /// Velocity only (vx, vy, vz); position, acceleration, yaw and yaw rate ignored.
    pub const VELOCITY: u16 = 0x0DC7;
    /// Velocity and yaw angle.
    pub const VELOCITY_YAW: u16 = 0x09C7;
    /// Velocity and yaw rate.
    pub const VELOCITY_YAW_RATE: u16 = 0x05C7;
    /// Position only.
    pub const POSITION: u16 = 0x0DF8;
    /// Position and yaw angle.
    pub const POSITION_YAW: u16 = 0x09F8;
    /// Position with velocity feed-forward.
    pub const POSITION_VELOCITY: u16 = 0x0DC0;
    /// Position, velocity and yaw angle.
    pub const POSITION_VELOCITY_YAW: u16 = 0x09C0;
}

/// Which fields of a set-point are in use, per axis, decoded from its type_mask.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TargetUse {
    pub pos: [bool; 3],
    pub vel: [bool; 3],
    pub acc: [bool; 3],
    /// Bit 9: the acceleration fields are forces.
    pub force: bool,
    pub yaw: bool,
    pub yaw_rate: bool,
}

impl TargetUse {
    pub fn from_mask(mask: u16) -> Self {
        let used = |bit: u16| mask & bit == 0;
        let m = |b| PositionTargetTypemask::from_bits_truncate(b).bits();
        Self {
            pos: [used(m(1)), used(m(2)), used(m(4))],
            vel: [used(m(8)), used(m(16)), used(m(32))],
            acc: [used(m(64)), used(m(128)), used(m(256))],
            force: !used(m(512)),
            yaw: used(m(1024)),
            yaw_rate: used(m(2048)),
        }
    }

    pub fn any_pos(&self) -> bool {
        self.pos.iter().any(|&b| b)
    }
    pub fn all_pos(&self) -> bool {
        self.pos.iter().all(|&b| b)
    }
    pub fn any_vel(&self) -> bool {
        self.vel.iter().any(|&b| b)
    }
    pub fn all_vel(&self) -> bool {
        self.vel.iter().all(|&b| b)
    }
    pub fn any_acc(&self) -> bool {
        self.acc.iter().any(|&b| b)
    }
}

/// Lock-step echo convention: a set-point answers the telemetry sample it was computed from by
/// carrying that sample's `LOCAL_POSITION_NED.time_boot_ms` in its own
/// `SET_POSITION_TARGET_LOCAL_NED.time_boot_ms`.
///
/// A lock-stepped SITL advances its clock only once every controlled vehicle has received a
/// set-point with `time_boot_ms >= ` the `time_boot_ms` of the last LOCAL_POSITION_NED it sent
/// ([`answers`]). Real autopilots ignore the field, so a companion can follow the convention
/// always.
pub fn lockstep_echo(telemetry_time_boot_ms: u32) -> u32 {
    telemetry_time_boot_ms
}

/// Whether a set-point stamped `setpoint_time_boot_ms` answers telemetry stamped
/// `telemetry_time_boot_ms` under the [`lockstep_echo`] convention.
pub fn answers(setpoint_time_boot_ms: u32, telemetry_time_boot_ms: u32) -> bool {
    setpoint_time_boot_ms >= telemetry_time_boot_ms
}

/// A ground station's HEARTBEAT (type GCS, autopilot INVALID): what PX4 needs to hear before
/// it counts a data link for its checks and forwards STATUSTEXT, and what ArduPilot accepts
/// from SYSID_MYGCS.
pub fn gcs_heartbeat() -> mavlink::dialects::ardupilotmega::MavMessage {
    use mavlink::dialects::ardupilotmega::{
        HEARTBEAT_DATA, MavMessage, MavModeFlag, MavState, MavType,
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// The component id of an autopilot (`MAV_COMP_ID_AUTOPILOT1`).
pub const AUTOPILOT_COMPONENT: u8 = 1;

/// Vehicles per MAVLink network of a large simulated fleet: system ids are 1..=254 per
/// network (0 is broadcast, 255 the companion), so a fleet of more is split into networks of
/// this many, each behind its own port when they share ports.
pub const NETWORK_SIZE: usize = 250;

/// The system id of vehicle `index` (0-based) in a multi-vehicle SITL: PX4 MAV_SYS_ID = i + 1
/// and ArduPilot `--auto-sysid` both number from 1, again in each network of
/// [`NETWORK_SIZE`].
pub fn system_id(index: usize) -> u8 {
    u8::try_from(index % NETWORK_SIZE + 1).expect("NETWORK_SIZE < 255")
}

/// The network (0-based) vehicle `index` belongs to.
pub fn network(index: usize) -> usize {
    index / NETWORK_SIZE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_offboard_is_6_shifted_16() {
        assert_eq!(Mode::Offboard.encode(Flavour::Px4), Some(393_216));
        assert_eq!(Mode::Rtl.encode(Flavour::Px4), Some((4 << 16) | (5 << 24)));
        assert_eq!(Mode::Brake.encode(Flavour::Px4), None);
    }

    #[test]
    fn ardupilot_guided_is_4() {
        assert_eq!(Mode::Offboard.encode(Flavour::ArduPilot), Some(4));
        assert_eq!(Mode::Land.encode(Flavour::ArduPilot), Some(9));
        assert_eq!(Mode::Takeoff.encode(Flavour::ArduPilot), None);
    }

    #[test]
    fn encode_decode_round_trip() {
        for f in [Flavour::Px4, Flavour::ArduPilot] {
            for m in Mode::ALL {
                if let Some(cm) = m.encode(f) {
                    assert_eq!(Mode::decode(f, cm), Some(m), "{f} {m:?}");
                    let (p1, p2, p3) = m.do_set_mode_params(f).unwrap();
                    assert_eq!(Mode::from_do_set_mode(f, p1, p2, p3), Some(m));
                }
            }
        }
        assert_eq!(Mode::decode(Flavour::ArduPilot, 99), None);
    }

    #[test]
    fn do_set_mode_needs_custom_flag_and_finite_params() {
        assert_eq!(Mode::from_do_set_mode(Flavour::Px4, 0.0, 6.0, 0.0), None);
        assert_eq!(
            Mode::from_do_set_mode(Flavour::Px4, 1.0, f32::NAN, 0.0),
            None
        );
        assert_eq!(
            Mode::from_do_set_mode(Flavour::Px4, 1.0, 4.0, 0.0),
            Some(Mode::Loiter)
        );
        assert_eq!(
            Mode::from_do_set_mode(Flavour::Px4, 129.0, 6.0, 0.0),
            Some(Mode::Offboard)
        );
    }

    #[test]
    fn type_masks_decode() {
        let v = TargetUse::from_mask(type_mask::VELOCITY);
        assert!(v.all_vel() && !v.any_pos() && !v.any_acc() && !v.yaw && !v.yaw_rate);
        let pv = TargetUse::from_mask(type_mask::POSITION_VELOCITY);
        assert!(pv.all_pos() && pv.all_vel() && !pv.yaw);
        assert!(TargetUse::from_mask(type_mask::VELOCITY_YAW).yaw);
        assert!(TargetUse::from_mask(type_mask::VELOCITY_YAW_RATE).yaw_rate);
        let p = TargetUse::from_mask(type_mask::POSITION);
        assert!(p.all_pos() && !p.any_vel());
    }

    #[test]
    fn echo_convention() {
        assert!(answers(lockstep_echo(1234), 1234));
        assert!(!answers(1200, 1234));
        assert_eq!(system_id(0), 1);
    }

    #[test]
    fn unknown_modes_get_names() {
        assert_eq!(
            describe_mode(Flavour::Px4, 335_806_464),
            "AUTO (sub-mode 20)"
        );
        assert_eq!(
            describe_mode(Flavour::Px4, px4::custom_mode(px4::MAIN_AUTO, 9)),
            "AUTO.PRECLAND"
        );
        assert_eq!(describe_mode(Flavour::Px4, 6 << 16), "OFFBOARD");
        assert_eq!(describe_mode(Flavour::ArduPilot, 21), "SMART_RTL");
        assert_eq!(describe_mode(Flavour::ArduPilot, 99), "custom mode 99");
    }

    #[test]
    fn flavour_parses() {
        assert_eq!("PX4".parse::<Flavour>(), Ok(Flavour::Px4));
        assert_eq!("ardupilot".parse::<Flavour>(), Ok(Flavour::ArduPilot));
        assert!("betaflight".parse::<Flavour>().is_err());
    }
}
