//! Frames a forger sends: what the trust and signing tests inject to speak for a vehicle.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};

/// The header of a frame claiming to come from autopilot `sys`.
pub fn header(sys: u8, seq: u8) -> MavHeader {
    MavHeader {
        system_id: u32::from(sys),
        component_id: 1,
        sequence: seq,
    }
}

/// An unsigned frame of `msg` claiming to come from autopilot `sys`.
pub fn frame(sys: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    proto::wire::frame(header(sys, seq), msg)
}

/// A LOCAL_POSITION_NED at `x` north, 5 m up, stamped `t_ms`.
pub fn position(t_ms: u32, x: f32) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: t_ms,
        x,
        z: -5.0,
        ..Default::default()
    })
}

/// An armed PX4 heartbeat in AUTO.LOITER: the mode a failsafe would show.
pub fn loiter_heartbeat() -> MavMessage {
    px4_armed_heartbeat(Mode::Loiter)
}

/// An armed PX4 heartbeat in `mode`.
pub fn px4_armed_heartbeat(mode: Mode) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode.encode(Flavour::Px4).unwrap(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}
