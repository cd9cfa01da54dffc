//! What a flight is given: the vehicles and where they are reached, and the mission's timeouts
//! and gains in the units the flight core uses.

use proto::Vec2;
use proto::autopilot::Flavour;
use proto::endpoint::Endpoint;
use proto::scenario::{MissionSection, OnVehicleLost};
use std::time::Duration;

/// One vehicle as configured.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleSpec {
    pub system_id: u8,
    /// Where the vehicle's local NED origin sits in the formation frame.
    pub origin: Vec2,
    /// Forced flavour; detected from the heartbeat when `None`.
    pub flavour: Option<Flavour>,
    /// Where it is reached. Vehicles on one endpoint share one socket.
    pub endpoint: Endpoint,
}

/// How long a silent vehicle's position is extrapolated along its last velocity, at most.
pub const EXTRAPOLATE_MAX: Duration = Duration::from_secs(1);
/// How long past a missed control period the core waits for late telemetry before it steps
/// with what it has, as a fraction of the period.
pub const STEP_GRACE: f64 = 0.5;
/// GCS heartbeat period.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// Wait between two arming attempts the autopilot refused for now.
pub const ARM_RETRY: Duration = Duration::from_secs(1);

/// Streams the companion never reads: PX4 sends ATTITUDE at 100 Hz and GLOBAL_POSITION_INT at
/// 50 Hz on its onboard link unasked, three quarters of all frames, each costing a receive, a
/// CRC and a tlog record (and in lock-step a turn of its own when a link fault delays it).
/// SYS_STATUS and HOME_POSITION are not read either. Heartbeats, LOCAL_POSITION_NED,
/// EXTENDED_SYS_STATE (landed state), COMMAND_ACK and STATUSTEXT stay.
pub const QUIET_STREAMS: [u32; 4] = [30, 33, 1, 242];

/// The mission section, in durations.
#[derive(Clone, Debug)]
pub struct Limits {
    pub dt: Duration,
    pub altitude: f64,
    pub tol: f64,
    pub gain: f64,
    pub vz_max: f64,
    pub yaw: bool,
    pub max_age: Duration,
    pub hb_timeout: Duration,
    pub connect: Duration,
    pub arm: Duration,
    pub climb: Duration,
    pub prestream: Duration,
    pub settle: Duration,
    pub end: Duration,
    pub on_lost: OnVehicleLost,
    pub land: bool,
    /// Turn off, at connect, the streams the companion never reads ([`QUIET_STREAMS`]).
    pub quiet_streams: bool,
}

impl Limits {
    pub fn new(m: &MissionSection, dt: f64, land: bool) -> Self {
        let s = Duration::from_secs_f64;
        Self {
            dt: s(dt),
            altitude: m.altitude,
            tol: m.altitude_tolerance,
            gain: m.altitude_gain,
            vz_max: m.vz_max,
            yaw: m.yaw_along_heading,
            max_age: s(m.telemetry_max_age_s),
            hb_timeout: s(m.heartbeat_timeout_s),
            connect: s(m.connect_timeout_s),
            arm: s(m.arm_timeout_s),
            climb: s(m.climb_timeout_s),
            prestream: s(m.prestream_s),
            settle: s(m.settle_s),
            end: s(m.end_timeout_s),
            on_lost: m.on_vehicle_lost,
            land,
            quiet_streams: false,
        }
    }
}
