//! Streams, requests and mode changes send the same reports, so each is built once, here.

use super::{Control, RtlPhase, Stream, Vehicle};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use std::time::Duration;

/// Standard gravity, for the attitude a given acceleration needs.
const G: f64 = 9.80665;

impl Vehicle {
    fn base_mode(&self) -> MavModeFlag {
        let mut f = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            f |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        f |= MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        match self.mode {
            Mode::Offboard => f |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED,
            Mode::Takeoff | Mode::Loiter | Mode::Mission | Mode::Rtl | Mode::Land => {
                f |= MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
            }
            _ => f |= MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
        }
        f
    }

    fn landed_state(&self) -> MavLandedState {
        if self.on_ground {
            MavLandedState::MAV_LANDED_STATE_ON_GROUND
        } else {
            match self.control {
                Control::Takeoff { .. } => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                Control::Land { .. }
                | Control::Rtl {
                    phase: RtlPhase::Land,
                    ..
                } => MavLandedState::MAV_LANDED_STATE_LANDING,
                _ => MavLandedState::MAV_LANDED_STATE_IN_AIR,
            }
        }
    }

    fn global(&self) -> (i32, i32, i32) {
        let g = self.cfg.home.offset(self.pos[0], self.pos[1]);
        (
            (g.lat_deg * 1e7).round() as i32,
            (g.lon_deg * 1e7).round() as i32,
            ((self.cfg.home.alt_m - self.pos[2]) * 1000.0).round() as i32,
        )
    }

    fn sensors(&self, now: Duration) -> MavSysStatusSensor {
        let mut s = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY;
        if self.ready(now) {
            s |= MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
                | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
                | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
        }
        s
    }

    /// One message of stream `s`, as of `now` (physics is at the last step before `now`).
    pub(super) fn make(&self, s: Stream, now: Duration) -> MavMessage {
        let ms = now.as_millis() as u32;
        match s {
            Stream::Heartbeat => MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.mode.encode(self.cfg.flavour).unwrap_or(0),
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: self.cfg.flavour.mav_autopilot(),
                base_mode: self.base_mode(),
                system_status: if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else if self.cfg.flavour == Flavour::ArduPilot
                    && now < Duration::from_secs(1).min(self.cfg.boot_delay)
                {
                    MavState::MAV_STATE_BOOT
                } else {
                    MavState::MAV_STATE_STANDBY
                },
                mavlink_version: 3,
            }),
            Stream::SysStatus => {
                let sensors = self.sensors(now);
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: sensors,
                    load: 150,
                    voltage_battery: 12_600,
                    current_battery: if self.armed { 1500 } else { 0 },
                    battery_remaining: 100,
                    ..Default::default()
                })
            }
            Stream::Attitude => {
                // Tilt from the horizontal acceleration, rotated into the heading frame.
                let (sy, cy) = self.yaw.sin_cos();
                let ax_b = cy * self.acc[0] + sy * self.acc[1];
                let ay_b = -sy * self.acc[0] + cy * self.acc[1];
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    roll: (ay_b / G).atan() as f32,
                    pitch: (-ax_b / G).atan() as f32,
                    yaw: self.yaw as f32,
                    rollspeed: 0.0,
                    pitchspeed: 0.0,
                    yawspeed: self.yaw_rate as f32,
                })
            }
            Stream::LocalPositionNed => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: self.pos[0] as f32,
                y: self.pos[1] as f32,
                z: self.pos[2] as f32,
                vx: self.vel[0] as f32,
                vy: self.vel[1] as f32,
                vz: self.vel[2] as f32,
            }),
            Stream::GlobalPositionInt => {
                let (lat, lon, alt) = self.global();
                let hdg = (self.yaw.to_degrees().rem_euclid(360.0) * 100.0).round() as u16;
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat,
                    lon,
                    alt,
                    relative_alt: (-self.pos[2] * 1000.0).round() as i32,
                    vx: (self.vel[0] * 100.0).round() as i16,
                    vy: (self.vel[1] * 100.0).round() as i16,
                    vz: (self.vel[2] * 100.0).round() as i16,
                    hdg: hdg % 36000,
                })
            }
            Stream::ExtendedSysState => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: self.landed_state(),
            }),
            Stream::HomePosition => {
                let h = self.cfg.home;
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: (h.lat_deg * 1e7).round() as i32,
                    longitude: (h.lon_deg * 1e7).round() as i32,
                    altitude: (h.alt_m * 1000.0).round() as i32,
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    q: [1.0, 0.0, 0.0, 0.0],
                    ..Default::default()
                })
            }
        }
    }

    pub(super) fn autopilot_version(&self) -> MavMessage {
        let (sw, vendor, product) = match self.cfg.flavour {
            // 1.16.0 release: major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_OFFICIAL.
            Flavour::Px4 => (0x0110_00FF, 0x26AC, 0x0011),
            // 4.7.0-dev.
            Flavour::ArduPilot => (0x0407_0000, 0x1209, 0x5741),
        };
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
            uid: 0x5349_544C_0000_0000 | u64::from(self.cfg.system_id),
            flight_sw_version: sw,
            vendor_id: vendor,
            product_id: product,
            ..Default::default()
        })
    }
}
