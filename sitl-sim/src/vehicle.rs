//! One simulated autopilot as a pure state machine.
//!
//! Input: a parsed MAVLink message ([`Vehicle::handle_message`]) or a tick
//! ([`Vehicle::handle_timeout`]), each with `now`, the sim time since this vehicle booted.
//! Output: messages to send ([`Vehicle::poll_transmit`]) and the next time it needs a tick
//! ([`Vehicle::poll_timeout`]). It never reads a clock and never touches a socket, so the
//! same code runs in real time, sped up, lock-stepped and in virtual-time unit tests.
//!
//! Physics is integrated lazily in fixed steps of `physics_dt` up to `now` whenever the
//! machine is touched, so the trajectory depends only on the inputs and their sim times, not
//! on how often the driver wakes up.

// SET_MODE, REQUEST_DATA_STREAM and the GET_* commands are deprecated in the MAVLink spec but
// both autopilots still honour them, and GCS tools still send them.
#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::*;
use mavlink::{Message, MessageData};
use proto::autopilot::{Flavour, Mode, TargetUse};
use std::collections::VecDeque;
use std::time::Duration;

/// Standard gravity, for the attitude a given acceleration needs.
const G: f64 = 9.80665;
/// `MAV_CMD_COMPONENT_ARM_DISARM` param2 that forces a disarm in flight (both autopilots).
const FORCE_DISARM_MAGIC: f32 = 21196.0;
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// The vehicle model: kinematics with limits and a first-order velocity response.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelParams {
    /// Horizontal speed limit (m/s).
    pub v_max_h: f64,
    /// Climb speed limit (m/s).
    pub v_max_up: f64,
    /// Descent speed limit (m/s).
    pub v_max_down: f64,
    /// Time constant of the velocity response (s); 0 makes the vehicle an ideal single
    /// integrator (velocity equals the command at once).
    pub tau: f64,
    /// Acceleration limit (m/s^2); infinity for none.
    pub a_max: f64,
    /// Yaw rate limit (rad/s).
    pub yaw_rate_max: f64,
    /// Position loop gain (1/s) for position targets and holds.
    pub kp: f64,
}

impl Default for ModelParams {
    fn default() -> Self {
        Self {
            v_max_h: 10.0,
            v_max_up: 3.0,
            v_max_down: 1.5,
            // Observed on ArduPilot: 90 % of a commanded speed after 1.2 s.
            tau: 0.5,
            a_max: 3.0,
            yaw_rate_max: 1.0,
            kp: 1.0,
        }
    }
}

/// A point on the Earth (degrees, metres above mean sea level).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

impl GeoPoint {
    /// PX4 SITL's default home (Zurich).
    pub const PX4_DEFAULT: GeoPoint = GeoPoint {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_m: 488.0,
    };
    /// ArduPilot SITL's default home (CMAC, Canberra).
    pub const ARDUPILOT_DEFAULT: GeoPoint = GeoPoint {
        lat_deg: -35.363262,
        lon_deg: 149.165237,
        alt_m: 584.0,
    };

    /// The point `north`, `east` metres away (flat-Earth, fine over a few km).
    pub fn offset(self, north: f64, east: f64) -> GeoPoint {
        let dlat = north / EARTH_RADIUS_M;
        let dlon = east / (EARTH_RADIUS_M * self.lat_deg.to_radians().cos());
        GeoPoint {
            lat_deg: self.lat_deg + dlat.to_degrees(),
            lon_deg: self.lon_deg + dlon.to_degrees(),
            alt_m: self.alt_m,
        }
    }
}

/// Everything that makes one vehicle; [`VehicleConfig::new`] fills in the flavour's defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleConfig {
    pub flavour: Flavour,
    pub system_id: u8,
    /// Where this vehicle's local NED origin (its spawn point) lies on the Earth.
    pub home: GeoPoint,
    pub model: ModelParams,
    pub physics_dt: Duration,
    /// Time from boot until the position estimate is good enough to arm.
    pub boot_delay: Duration,
    /// PX4 COM_OF_LOSS_T: offboard set-points older than this trigger the failsafe.
    pub offboard_loss_timeout: Duration,
    /// ArduPilot GUID_TIMEOUT: a velocity target older than this stops the vehicle.
    pub guided_timeout: Duration,
}

impl VehicleConfig {
    pub fn new(flavour: Flavour, system_id: u8) -> Self {
        Self {
            flavour,
            system_id,
            home: match flavour {
                Flavour::Px4 => GeoPoint::PX4_DEFAULT,
                Flavour::ArduPilot => GeoPoint::ARDUPILOT_DEFAULT,
            },
            model: ModelParams::default(),
            physics_dt: Duration::from_micros(2500),
            boot_delay: match flavour {
                // Observed: PX4 refuses arming for 3-4 s after boot.
                Flavour::Px4 => Duration::from_millis(3500),
                // The real ArduPilot needs about 40 s; a shorter default keeps demos quick.
                Flavour::ArduPilot => Duration::from_secs(5),
            },
            offboard_loss_timeout: Duration::from_secs(1),
            guided_timeout: Duration::from_secs(3),
        }
    }
}

/// Per-flavour constants that are parameters on the real autopilot, at their defaults.
#[derive(Clone, Copy, Debug)]
struct Profile {
    /// From a takeoff request (ArduPilot) or arming (PX4) until the motors lift the vehicle.
    spool_up: Duration,
    takeoff_speed: f64,
    /// PX4 MPC_TKO_RAMP_T: the climb rate ramps up over this time.
    takeoff_ramp: Duration,
    /// PX4 MIS_TAKEOFF_ALT (m).
    default_takeoff_alt: f64,
    land_speed: f64,
    /// Time on the ground after touchdown before the automatic disarm.
    land_disarm_delay: Duration,
    /// Armed on the ground without taking off for this long disarms (COM_DISARM_PRFLT /
    /// DISARM_DELAY).
    preflight_disarm: Duration,
    rtl_min_alt: f64,
    rtl_max_alt: f64,
    cruise_speed: f64,
    /// When the first HEARTBEAT and the first LOCAL_POSITION_NED go out after boot.
    first_heartbeat: Duration,
    first_local_position: Duration,
}

impl Profile {
    fn of(f: Flavour, boot_delay: Duration) -> Self {
        match f {
            Flavour::Px4 => Profile {
                spool_up: Duration::from_millis(1500),
                takeoff_speed: 1.5,
                takeoff_ramp: Duration::from_secs(3),
                default_takeoff_alt: 2.5,
                land_speed: 0.7,
                land_disarm_delay: Duration::from_secs(2),
                preflight_disarm: Duration::from_secs(10),
                rtl_min_alt: 0.0,
                rtl_max_alt: 60.0,
                cruise_speed: 5.0,
                first_heartbeat: Duration::from_millis(1400).min(boot_delay),
                first_local_position: Duration::from_millis(500).min(boot_delay),
            },
            Flavour::ArduPilot => Profile {
                spool_up: Duration::from_millis(3000),
                takeoff_speed: 1.8,
                takeoff_ramp: Duration::ZERO,
                default_takeoff_alt: 0.0,
                land_speed: 0.5,
                land_disarm_delay: Duration::from_secs(3),
                preflight_disarm: Duration::from_secs(10),
                rtl_min_alt: 15.0,
                rtl_max_alt: 15.0,
                cruise_speed: 5.0,
                first_heartbeat: Duration::ZERO,
                // ArduPilot reports positions only once the EKF uses GPS.
                first_local_position: boot_delay,
            },
        }
    }
}

/// Streams the simulator can send periodically, with their message ids.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    Heartbeat,
    SysStatus,
    Attitude,
    LocalPositionNed,
    GlobalPositionInt,
    ExtendedSysState,
    HomePosition,
}

impl Stream {
    pub const ALL: [Stream; 7] = [
        Stream::Heartbeat,
        Stream::SysStatus,
        Stream::Attitude,
        Stream::LocalPositionNed,
        Stream::GlobalPositionInt,
        Stream::ExtendedSysState,
        Stream::HomePosition,
    ];

    pub fn msg_id(self) -> u32 {
        match self {
            Stream::Heartbeat => HEARTBEAT_DATA::ID,
            Stream::SysStatus => SYS_STATUS_DATA::ID,
            Stream::Attitude => ATTITUDE_DATA::ID,
            Stream::LocalPositionNed => LOCAL_POSITION_NED_DATA::ID,
            Stream::GlobalPositionInt => GLOBAL_POSITION_INT_DATA::ID,
            Stream::ExtendedSysState => EXTENDED_SYS_STATE_DATA::ID,
            Stream::HomePosition => HOME_POSITION_DATA::ID,
        }
    }

    pub fn from_msg_id(id: u32) -> Option<Stream> {
        Stream::ALL.into_iter().find(|s| s.msg_id() == id)
    }

    /// The rate a stream runs at without a request: PX4's onboard-link defaults; ArduPilot
    /// sends only its heartbeat until asked.
    fn default_interval(self, f: Flavour) -> Option<Duration> {
        let hz = |r: f64| Some(Duration::from_secs_f64(1.0 / r));
        match (f, self) {
            (_, Stream::Heartbeat) => hz(1.0),
            (Flavour::ArduPilot, _) => None,
            (Flavour::Px4, Stream::LocalPositionNed) => hz(30.0),
            (Flavour::Px4, Stream::Attitude) => hz(100.0),
            (Flavour::Px4, Stream::GlobalPositionInt) => hz(50.0),
            (Flavour::Px4, Stream::SysStatus) => hz(5.0),
            (Flavour::Px4, Stream::ExtendedSysState) => hz(5.0),
            (Flavour::Px4, Stream::HomePosition) => hz(0.5),
        }
    }

    /// The rate `interval_us = 0` ("default rate") selects: PX4's default for the stream;
    /// for streams off by default, 4 Hz (the rate MAVProxy asks stream groups for).
    fn requested_default(self, f: Flavour) -> Duration {
        self.default_interval(f)
            .unwrap_or(Duration::from_millis(250))
    }
}

/// What the vehicle is trying to do, below the flight mode.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Control {
    /// On the ground, motors idle or off.
    Ground,
    /// Hold this NED position.
    Hold([f64; 3]),
    /// Fly this NED velocity.
    Velocity([f64; 3]),
    /// Per-axis position and/or velocity (PX4 allows mixing axes).
    Target {
        pos: [Option<f64>; 3],
        vel: [Option<f64>; 3],
    },
    /// Climb to `alt` (m above origin) over `xy`, after `lift_at`.
    Takeoff {
        alt: f64,
        xy: [f64; 2],
        lift_at: Duration,
    },
    /// Descend over `xy` until touchdown.
    Land { xy: [f64; 2] },
    /// Return to the origin at `alt`, then land.
    Rtl { alt: f64, phase: RtlPhase },
    /// Motors off in the air (forced disarm).
    Fall,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RtlPhase {
    Climb,
    Return,
    Land,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum YawCmd {
    Hold,
    Angle(f64),
    Rate(f64),
}

/// Counters a run reports per vehicle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct VehicleStats {
    pub commands: u64,
    pub commands_rejected: u64,
    pub setpoints_accepted: u64,
    pub setpoints_ignored: u64,
    /// Set-points or commands refused because a used field was NaN or infinite.
    pub non_finite: u64,
    pub messages_sent: u64,
    pub failsafes: u64,
}

/// A read-only view of the vehicle for the fleet (collisions) and for tests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snapshot {
    pub pos_ned: [f64; 3],
    pub vel_ned: [f64; 3],
    pub yaw: f64,
    pub armed: bool,
    pub mode: Mode,
    pub on_ground: bool,
}

/// A simulated PX4 or ArduPilot autopilot.
#[derive(Clone, Debug)]
pub struct Vehicle {
    cfg: VehicleConfig,
    prof: Profile,
    t: Duration,
    pos: [f64; 3],
    vel: [f64; 3],
    acc: [f64; 3],
    yaw: f64,
    yaw_rate: f64,
    armed: bool,
    armed_at: Duration,
    mode: Mode,
    control: Control,
    yaw_cmd: YawCmd,
    on_ground: bool,
    took_off: bool,
    touchdown_at: Option<Duration>,
    /// PX4: last valid set-point and the start of the current unbroken (> 2 Hz) stream.
    last_sp: Option<Duration>,
    sp_stream_start: Option<Duration>,
    /// PX4: the latest set-point, applied while in OFFBOARD.
    px4_target: Option<(Control, YawCmd)>,
    /// ArduPilot: when the current velocity target arrived.
    guided_vel_at: Option<Duration>,
    gcs_heard: bool,
    status_announced_ready: bool,
    boot_ack_sent: bool,
    streams: [(Option<Duration>, Duration); 7],
    outbox: VecDeque<MavMessage>,
    stats: VehicleStats,
}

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
    pub fn new(cfg: VehicleConfig) -> Self {
        let prof = Profile::of(cfg.flavour, cfg.boot_delay);
        let mut streams = [(None, Duration::ZERO); 7];
        for (k, s) in Stream::ALL.into_iter().enumerate() {
            let first = match s {
                Stream::Heartbeat => prof.first_heartbeat,
                Stream::LocalPositionNed => prof.first_local_position,
                _ => Duration::ZERO,
            };
            streams[k] = (s.default_interval(cfg.flavour), first);
        }
        Self {
            mode: match cfg.flavour {
                // Without RC, PX4 comes up in Hold.
                Flavour::Px4 => Mode::Loiter,
                Flavour::ArduPilot => Mode::Stabilize,
            },
            cfg,
            prof,
            t: Duration::ZERO,
            pos: [0.0; 3],
            vel: [0.0; 3],
            acc: [0.0; 3],
            yaw: 0.0,
            yaw_rate: 0.0,
            armed: false,
            armed_at: Duration::ZERO,
            control: Control::Ground,
            yaw_cmd: YawCmd::Hold,
            on_ground: true,
            took_off: false,
            touchdown_at: None,
            last_sp: None,
            sp_stream_start: None,
            px4_target: None,
            guided_vel_at: None,
            gcs_heard: false,
            status_announced_ready: false,
            boot_ack_sent: false,
            streams,
            outbox: VecDeque::new(),
            stats: VehicleStats::default(),
        }
    }

    pub fn config(&self) -> &VehicleConfig {
        &self.cfg
    }

    pub fn stats(&self) -> VehicleStats {
        self.stats
    }

    /// The vehicle loses power at `now`: motors off, it falls and stays where it lands.
    pub fn power_off(&mut self, now: Duration) {
        self.integrate_to(now);
        self.do_disarm(now);
    }

    /// Books a command the decoder could not read (an unknown command id) that the fleet
    /// answered UNSUPPORTED on the vehicle's behalf.
    pub fn count_unsupported_command(&mut self) {
        self.stats.commands += 1;
        self.stats.commands_rejected += 1;
    }

    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            pos_ned: self.pos,
            vel_ned: self.vel,
            yaw: self.yaw,
            armed: self.armed,
            mode: self.mode,
            on_ground: self.on_ground,
        }
    }

    /// Sim time physics has been integrated to.
    pub fn time(&self) -> Duration {
        self.t
    }

    /// Whether a companion is flying this vehicle with set-points (OFFBOARD / GUIDED, armed):
    /// the vehicles the lock-step clock waits for. ArduPilot follows set-points only once
    /// airborne and not during its own takeoff climb (a set-point would cancel the takeoff), so
    /// a client cannot answer its telemetry then and the clock must not wait.
    pub fn under_offboard_control(&self) -> bool {
        self.mode == Mode::Offboard
            && self.armed
            && match self.cfg.flavour {
                Flavour::Px4 => true,
                Flavour::ArduPilot => {
                    !self.on_ground && !matches!(self.control, Control::Takeoff { .. })
                }
            }
    }

    /// Whether the lock-step clock must not wait for this vehicle's client whatever it opted
    /// into: during ArduPilot's own takeoff climb a set-point would cancel the takeoff, so a
    /// client has nothing to answer with.
    pub fn lockstep_exempt(&self) -> bool {
        self.cfg.flavour == Flavour::ArduPilot && matches!(self.control, Control::Takeoff { .. })
    }

    /// The current stream interval of `s`, `None` when off.
    pub fn stream_interval(&self, s: Stream) -> Option<Duration> {
        self.streams[s as usize].0
    }

    fn ready(&self, now: Duration) -> bool {
        now >= self.cfg.boot_delay
    }

    fn local_position_valid(&self, now: Duration) -> bool {
        now >= self.prof.first_local_position
    }

    /// Next message to send, oldest first.
    pub fn poll_transmit(&mut self) -> Option<MavMessage> {
        let m = self.outbox.pop_front();
        if m.is_some() {
            self.stats.messages_sent += 1;
        }
        m
    }

    /// When the vehicle next needs [`Vehicle::handle_timeout`].
    pub fn poll_timeout(&self) -> Duration {
        let mut next = Duration::MAX;
        for (k, s) in Stream::ALL.into_iter().enumerate() {
            if self.streams[k].0.is_some() && self.stream_allowed(s, self.streams[k].1) {
                next = next.min(self.streams[k].1);
            } else if self.streams[k].0.is_some() {
                // A stream that waits for its data (positions before the estimate) resumes then.
                next = next.min(self.streams[k].1.max(self.cfg.boot_delay));
            }
        }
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
        next.max(self.t)
    }

    fn stream_allowed(&self, s: Stream, at: Duration) -> bool {
        match s {
            Stream::LocalPositionNed => self.local_position_valid(at),
            Stream::GlobalPositionInt | Stream::HomePosition => self.ready(at),
            _ => true,
        }
    }

    /// Advances to `now`: physics, timers and due streams.
    pub fn handle_timeout(&mut self, now: Duration) {
        self.integrate_to(now);
        self.run_timers(now);
        for k in 0..Stream::ALL.len() {
            let s = Stream::ALL[k];
            let Some(iv) = self.streams[k].0 else {
                continue;
            };
            if self.streams[k].1 > now {
                continue;
            }
            if self.stream_allowed(s, now) {
                let m = self.make(s, now);
                self.outbox.push_back(m);
            }
            // Keep the schedule on its grid; skip missed slots rather than bursting.
            let mut due = self.streams[k].1 + iv;
            if due <= now {
                let behind = (now - due).as_nanos() / iv.as_nanos().max(1) + 1;
                due += iv * behind as u32;
            }
            self.streams[k].1 = due;
        }
    }

    /// Handles one message addressed to this link, received at `now`.
    pub fn handle_message(&mut self, now: Duration, header: mavlink::MavHeader, msg: &MavMessage) {
        self.integrate_to(now);
        self.run_timers(now);
        tracing::trace!(
            sys = self.cfg.system_id,
            from = header.system_id,
            msg = msg.message_name(),
            "received"
        );
        match msg {
            MavMessage::HEARTBEAT(hb) if hb.mavtype == MavType::MAV_TYPE_GCS => {
                self.gcs_heard = true;
            }
            MavMessage::COMMAND_LONG(c)
                if self.for_me(c.target_system, c.target_component, true) =>
            {
                self.stats.commands += 1;
                let r = self.command(now, c);
                if r != MavResult::MAV_RESULT_ACCEPTED {
                    self.stats.commands_rejected += 1;
                }
                tracing::debug!(
                    sys = self.cfg.system_id,
                    t = now.as_secs_f64(),
                    command = ?c.command,
                    p1 = c.param1,
                    p2 = c.param2,
                    result = ?r,
                    "command"
                );
                self.ack(c.command, r);
                self.after_command(now, c, r);
            }
            // COMMAND_INT carries the same commands; x and y are integers (degE7 for global
            // positions), which none of the commands handled here uses.
            MavMessage::COMMAND_INT(ci)
                if self.for_me(ci.target_system, ci.target_component, true) =>
            {
                let c = COMMAND_LONG_DATA {
                    param1: ci.param1,
                    param2: ci.param2,
                    param3: ci.param3,
                    param4: ci.param4,
                    param5: ci.x as f32,
                    param6: ci.y as f32,
                    param7: ci.z,
                    command: ci.command,
                    target_system: ci.target_system,
                    target_component: ci.target_component,
                    confirmation: 0,
                };
                self.handle_message(now, header, &MavMessage::COMMAND_LONG(c));
            }
            MavMessage::SET_MODE(m) if m.target_system == self.cfg.system_id => {
                self.set_mode_message(now, m);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => {
                let broadcast_ok = self.cfg.flavour == Flavour::ArduPilot;
                if self.for_me(sp.target_system, sp.target_component, broadcast_ok) {
                    if self.setpoint(now, sp) {
                        self.stats.setpoints_accepted += 1;
                    } else {
                        self.stats.setpoints_ignored += 1;
                    }
                }
            }
            MavMessage::REQUEST_DATA_STREAM(r)
                if self.cfg.flavour == Flavour::ArduPilot
                    && self.for_me(r.target_system, r.target_component, true) =>
            {
                self.request_data_stream(now, r);
            }
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.for_me(r.target_system, r.target_component, true) =>
            {
                for k in 0..self.params().len() {
                    let m = self.param_value(k);
                    self.outbox.push_back(m);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r)
                if self.for_me(r.target_system, r.target_component, true) =>
            {
                let k = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|&k| k < self.params().len())
                } else {
                    self.param_index(&r.param_id)
                };
                match k {
                    Some(k) => {
                        let m = self.param_value(k);
                        self.outbox.push_back(m);
                    }
                    // Both autopilots stay silent for an unknown name.
                    None => {
                        tracing::debug!(sys = self.cfg.system_id, "unknown parameter requested")
                    }
                }
            }
            MavMessage::PARAM_SET(ps) => {
                if self.for_me(ps.target_system, ps.target_component, true)
                    && let Some(k) = self.param_index(&ps.param_id)
                {
                    if !ps.param_value.is_finite() {
                        self.stats.non_finite += 1;
                    } else {
                        self.set_param(k, ps.param_value);
                    }
                    // The answer is the value now in force, whether or not it changed.
                    let m = self.param_value(k);
                    self.outbox.push_back(m);
                }
            }
            MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => {
                self.outbox.push_back(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: now.as_nanos() as i64,
                    ts1: ts.ts1,
                }));
            }
            _ => {}
        }
    }

    /// The parameters this simulator models, by their names on the real autopilot. Values
    /// are in the autopilot's units (ArduPilot cm/s and cm where it uses them).
    fn params(&self) -> &'static [(&'static str, MavParamType)] {
        use MavParamType::*;
        match self.cfg.flavour {
            Flavour::Px4 => &[
                ("COM_DISARM_LAND", MAV_PARAM_TYPE_REAL32),
                ("COM_DISARM_PRFLT", MAV_PARAM_TYPE_REAL32),
                ("COM_OF_LOSS_T", MAV_PARAM_TYPE_REAL32),
                ("MAV_SYS_ID", MAV_PARAM_TYPE_INT32),
                ("MIS_TAKEOFF_ALT", MAV_PARAM_TYPE_REAL32),
                ("MPC_LAND_SPEED", MAV_PARAM_TYPE_REAL32),
                ("MPC_TKO_SPEED", MAV_PARAM_TYPE_REAL32),
                ("MPC_XY_CRUISE", MAV_PARAM_TYPE_REAL32),
                ("RTL_RETURN_ALT", MAV_PARAM_TYPE_REAL32),
            ],
            Flavour::ArduPilot => &[
                ("DISARM_DELAY", MAV_PARAM_TYPE_INT16),
                ("GUID_TIMEOUT", MAV_PARAM_TYPE_REAL32),
                ("LAND_SPEED", MAV_PARAM_TYPE_INT16),
                ("RTL_ALT", MAV_PARAM_TYPE_INT32),
                ("SYSID_THISMAV", MAV_PARAM_TYPE_INT16),
                ("WPNAV_SPEED", MAV_PARAM_TYPE_REAL32),
                ("WPNAV_SPEED_UP", MAV_PARAM_TYPE_REAL32),
            ],
        }
    }

    fn param_index(&self, id: &mavlink::types::CharArray<16>) -> Option<usize> {
        let name = std::str::from_utf8(&id[..]).ok()?.trim_end_matches('\0');
        self.params().iter().position(|(n, _)| *n == name)
    }

    fn param_get(&self, name: &str) -> f32 {
        let p = &self.prof;
        let c = &self.cfg;
        let v = match name {
            "COM_DISARM_LAND" => p.land_disarm_delay.as_secs_f64(),
            "COM_DISARM_PRFLT" | "DISARM_DELAY" => p.preflight_disarm.as_secs_f64(),
            "COM_OF_LOSS_T" => c.offboard_loss_timeout.as_secs_f64(),
            "GUID_TIMEOUT" => c.guided_timeout.as_secs_f64(),
            "MAV_SYS_ID" | "SYSID_THISMAV" => f64::from(c.system_id),
            "MIS_TAKEOFF_ALT" => p.default_takeoff_alt,
            "MPC_LAND_SPEED" => p.land_speed,
            "LAND_SPEED" => p.land_speed * 100.0,
            "MPC_TKO_SPEED" => p.takeoff_speed,
            "WPNAV_SPEED_UP" => p.takeoff_speed * 100.0,
            "MPC_XY_CRUISE" => p.cruise_speed,
            "WPNAV_SPEED" => p.cruise_speed * 100.0,
            "RTL_RETURN_ALT" => p.rtl_max_alt,
            "RTL_ALT" => p.rtl_max_alt * 100.0,
            _ => 0.0,
        };
        v as f32
    }

    /// Sets parameter `k`; out-of-range values and read-only parameters (system ids) keep
    /// the value in force, as the autopilots do.
    fn set_param(&mut self, k: usize, value: f32) {
        let name = self.params()[k].0;
        let v = f64::from(value);
        let secs = |v: f64| Duration::try_from_secs_f64(v).ok().filter(|d| !d.is_zero());
        let p = &mut self.prof;
        let c = &mut self.cfg;
        let positive = v > 0.0;
        match name {
            "COM_DISARM_LAND" => p.land_disarm_delay = secs(v).unwrap_or(p.land_disarm_delay),
            "COM_DISARM_PRFLT" | "DISARM_DELAY" => {
                p.preflight_disarm = secs(v).unwrap_or(p.preflight_disarm)
            }
            "COM_OF_LOSS_T" => c.offboard_loss_timeout = secs(v).unwrap_or(c.offboard_loss_timeout),
            "GUID_TIMEOUT" => c.guided_timeout = secs(v).unwrap_or(c.guided_timeout),
            "MIS_TAKEOFF_ALT" if positive => p.default_takeoff_alt = v,
            "MPC_LAND_SPEED" if positive => p.land_speed = v,
            "LAND_SPEED" if positive => p.land_speed = v / 100.0,
            "MPC_TKO_SPEED" if positive => p.takeoff_speed = v,
            "WPNAV_SPEED_UP" if positive => p.takeoff_speed = v / 100.0,
            "MPC_XY_CRUISE" if positive => p.cruise_speed = v,
            "WPNAV_SPEED" if positive => p.cruise_speed = v / 100.0,
            "RTL_RETURN_ALT" if positive => p.rtl_max_alt = v,
            "RTL_ALT" if positive => {
                p.rtl_max_alt = v / 100.0;
                p.rtl_min_alt = v / 100.0;
            }
            _ => tracing::debug!(
                sys = self.cfg.system_id,
                name,
                value,
                "parameter not changed"
            ),
        }
    }

    fn param_value(&self, k: usize) -> MavMessage {
        let (name, ty) = self.params()[k];
        let v = self.param_get(name);
        // PX4 sends integers bytewise in the float; ArduPilot casts them.
        let param_value = match (self.cfg.flavour, ty) {
            (Flavour::Px4, MavParamType::MAV_PARAM_TYPE_INT32) => f32::from_bits(v as i32 as u32),
            _ => v,
        };
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value,
            param_count: self.params().len() as u16,
            param_index: k as u16,
            param_id: name.into(),
            param_type: ty,
        })
    }

    fn for_me(&self, sys: u8, comp: u8, allow_broadcast: bool) -> bool {
        (sys == self.cfg.system_id || (allow_broadcast && sys == 0))
            && (comp == proto::autopilot::AUTOPILOT_COMPONENT || comp == 0)
    }

    fn ack(&mut self, command: MavCmd, result: MavResult) {
        self.outbox
            .push_back(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command,
                result,
            }));
    }

    /// STATUSTEXT as the autopilot sends it: PX4 forwards them only once it has heard a GCS.
    fn text(&mut self, severity: MavSeverity, text: &str) {
        if self.cfg.flavour == Flavour::Px4 && !self.gcs_heard {
            return;
        }
        self.outbox
            .push_back(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity,
                text: text.into(),
            }));
    }

    fn set_mode(&mut self, now: Duration, mode: Mode) {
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

    fn start_takeoff(&mut self, now: Duration, alt: f64) {
        let lift_at = match self.cfg.flavour {
            Flavour::Px4 => (self.armed_at + self.prof.spool_up).max(now),
            Flavour::ArduPilot => now + self.prof.spool_up,
        };
        let xy = [self.pos[0], self.pos[1]];
        if self.armed || self.cfg.flavour == Flavour::Px4 {
            self.control = Control::Takeoff { alt, xy, lift_at };
        }
    }

    fn offboard_available(&self, now: Duration) -> bool {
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

    fn command(&mut self, now: Duration, c: &COMMAND_LONG_DATA) -> MavResult {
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
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                if !(c.param1.is_finite() && c.param2.is_finite()) {
                    self.stats.non_finite += 1;
                    return MAV_RESULT_DENIED;
                }
                let Some(s) = Stream::from_msg_id(c.param1 as u32) else {
                    return MAV_RESULT_DENIED;
                };
                let us = c.param2;
                let iv = if us < -0.5 {
                    None
                } else if us < 0.5 {
                    Some(s.requested_default(self.cfg.flavour))
                } else {
                    // Nothing can go out faster than the physics loop runs.
                    Some(Duration::from_micros(us as u64).max(self.cfg.physics_dt))
                };
                let k = s as usize;
                self.streams[k] = (iv, iv.map_or(now, |iv| on_grid(now, iv)));
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                if !c.param1.is_finite() {
                    self.stats.non_finite += 1;
                    return MAV_RESULT_DENIED;
                }
                match Stream::from_msg_id(c.param1 as u32) {
                    Some(s) => {
                        let iv = self.streams[s as usize].0;
                        self.outbox.push_back(MavMessage::MESSAGE_INTERVAL(
                            MESSAGE_INTERVAL_DATA {
                                interval_us: iv.map(|d| d.as_micros() as i32).unwrap_or(-1),
                                message_id: s.msg_id() as u16,
                            },
                        ));
                        MAV_RESULT_ACCEPTED
                    }
                    None => MAV_RESULT_DENIED,
                }
            }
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
    fn after_command(&mut self, now: Duration, c: &COMMAND_LONG_DATA, r: MavResult) {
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

    fn try_mode(&mut self, now: Duration, mode: Mode) -> MavResult {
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

    fn set_mode_message(&mut self, now: Duration, m: &SET_MODE_DATA) {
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

    fn do_disarm(&mut self, _now: Duration) {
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

    fn request_data_stream(&mut self, now: Duration, r: &REQUEST_DATA_STREAM_DATA) {
        let on = r.start_stop != 0 && r.req_message_rate > 0;
        let iv = on.then(|| Duration::from_secs_f64(1.0 / f64::from(r.req_message_rate)));
        let group: &[Stream] = match r.req_stream_id {
            MavDataStream::MAV_DATA_STREAM_ALL => &[
                Stream::SysStatus,
                Stream::Attitude,
                Stream::LocalPositionNed,
                Stream::GlobalPositionInt,
                Stream::ExtendedSysState,
            ],
            MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS => {
                &[Stream::SysStatus, Stream::ExtendedSysState]
            }
            MavDataStream::MAV_DATA_STREAM_POSITION => {
                &[Stream::LocalPositionNed, Stream::GlobalPositionInt]
            }
            MavDataStream::MAV_DATA_STREAM_EXTRA1 => &[Stream::Attitude],
            _ => &[],
        };
        for s in group {
            let iv = iv.map(|d| d.max(self.cfg.physics_dt));
            self.streams[*s as usize] = (iv, iv.map_or(now, |iv| on_grid(now, iv)));
        }
    }

    /// Applies a set-point; false when it is ignored.
    fn setpoint(&mut self, now: Duration, sp: &SET_POSITION_TARGET_LOCAL_NED_DATA) -> bool {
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

    fn apply_offboard(&mut self, _now: Duration) {
        if let Some((c, y)) = self.px4_target {
            self.control = c;
            self.yaw_cmd = y;
        }
    }

    /// Timers that depend only on sim time: failsafes, time-outs, auto-disarm, boot.
    fn run_timers(&mut self, now: Duration) {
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

    /// Integrates physics to `now` without running timers or streams (the fleet's collision
    /// checks sample every vehicle at the same instant this way).
    pub fn advance_physics(&mut self, now: Duration) {
        self.integrate_to(now);
    }

    fn integrate_to(&mut self, now: Duration) {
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
            Control::Target { pos, vel } => std::array::from_fn(|i| {
                let ff = vel[i].unwrap_or(0.0);
                match pos[i] {
                    Some(q) => kp * (q - p[i]) + ff,
                    None => ff,
                }
            }),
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
    fn make(&self, s: Stream, now: Duration) -> MavMessage {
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

    fn autopilot_version(&self) -> MavMessage {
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

#[cfg(test)]
#[path = "vehicle_tests.rs"]
mod tests;

/// The first multiple of `iv` since boot at or after `now`. Streams restarted by a request
/// stay on a grid shared by every vehicle of the fleet, so in lock-step all vehicles sample
/// at the same instants and a client sees the whole formation at once.
fn on_grid(now: Duration, iv: Duration) -> Duration {
    let iv_ns = iv.as_nanos().max(1);
    let k = now.as_nanos().div_ceil(iv_ns);
    Duration::from_nanos(u64::try_from(k * iv_ns).unwrap_or(u64::MAX))
}
