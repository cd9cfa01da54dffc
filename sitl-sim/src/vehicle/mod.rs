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

mod commands;
mod modes;
mod params;
mod physics;
pub mod response;
mod setpoints;
mod streams;
mod telemetry;
mod timers;

pub use response::Response;
pub use streams::Stream;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;
use params::Profile;
use proto::autopilot::{Flavour, Mode};
use std::collections::VecDeque;
use std::time::Duration;

const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// The vehicle model: how it answers set-points horizontally (identified on the real
/// autopilots), a first-order vertical response, and its limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModelParams {
    /// Horizontal speed limit (m/s).
    pub v_max_h: f64,
    /// Climb speed limit (m/s).
    pub v_max_up: f64,
    /// Descent speed limit (m/s).
    pub v_max_down: f64,
    /// The paper's single integrator: velocity equals the command at once, and a position +
    /// velocity target is flown exactly along its path.
    pub ideal: bool,
    /// Horizontal response (ignored when `ideal`).
    pub horizontal: Response,
    /// Time constant of the vertical velocity response (s).
    pub tau_z: f64,
    /// Vertical acceleration limit (m/s^2).
    pub a_max_z: f64,
    /// Yaw rate limit (rad/s).
    pub yaw_rate_max: f64,
    /// Position gain (1/s) of the autopilot's own holds, takeoffs and landings, and of
    /// vertical position targets.
    pub kp: f64,
}

impl ModelParams {
    /// The model identified on this flavour's real SITL.
    pub fn of(flavour: Flavour) -> Self {
        Self {
            horizontal: match flavour {
                Flavour::Px4 => Response::PX4_SIH,
                Flavour::ArduPilot => Response::ARDUCOPTER,
            },
            ..Self::default()
        }
    }

    /// The paper's ideal single integrator, at least as fast as `v_max`.
    pub fn ideal(v_max: f64) -> Self {
        let d = Self::default();
        Self {
            ideal: true,
            v_max_h: d.v_max_h.max(v_max),
            tau_z: 0.0,
            a_max_z: f64::INFINITY,
            ..d
        }
    }
}

impl Default for ModelParams {
    /// The generic first-order model (velocity lag 0.5 s, 3 m/s^2).
    fn default() -> Self {
        Self {
            v_max_h: 10.0,
            v_max_up: 3.0,
            v_max_down: 1.5,
            ideal: false,
            horizontal: Response::first_order(0.5, 3.0),
            tau_z: 0.5,
            a_max_z: 3.0,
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
    /// Where this vehicle's stream schedule sits: every stream runs on the multiples of its
    /// interval shifted by this much. Independent autopilots booted at unrelated instants,
    /// so one's telemetry does not come at the same instant as another's; zero puts every
    /// vehicle of a fleet on one grid.
    pub stream_phase: Duration,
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
            model: ModelParams::of(flavour),
            physics_dt: Duration::from_micros(2500),
            boot_delay: match flavour {
                // Observed: PX4 refuses arming for 3-4 s after boot.
                Flavour::Px4 => Duration::from_millis(3500),
                // The real ArduPilot needs about 40 s; a shorter default keeps demos quick.
                Flavour::ArduPilot => Duration::from_secs(5),
            },
            offboard_loss_timeout: Duration::from_secs(1),
            guided_timeout: Duration::from_secs(3),
            stream_phase: Duration::ZERO,
        }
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
    /// Per-axis position and/or velocity (PX4 allows mixing axes), set at `since`: together
    /// they describe the path `pos + vel (t - since)`.
    Target {
        pos: [Option<f64>; 3],
        vel: [Option<f64>; 3],
        since: Duration,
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
    /// The controls the physics has yet to see, with the time each was set: the response's
    /// delay between a set-point and its first effect.
    pending: VecDeque<(Duration, Control)>,
    /// The control the physics flies now (`control`, `delay` ago).
    applied: Control,
    response: response::ResponseState,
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
            let iv = s.default_interval(cfg.flavour);
            // The vehicle's phase, within one interval: a shift, not a later boot.
            let shift = iv.map_or(Duration::ZERO, |iv| {
                streams::phase_within(cfg.stream_phase, iv)
            });
            streams[k] = (iv, first + shift);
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
            pending: VecDeque::new(),
            applied: Control::Ground,
            response: response::ResponseState::default(),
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

    pub(super) fn ready(&self, now: Duration) -> bool {
        now >= self.cfg.boot_delay
    }

    pub(super) fn local_position_valid(&self, now: Duration) -> bool {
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
        self.next_stream_due()
            .min(self.next_timer_due())
            .max(self.t)
    }

    /// Advances to `now`: physics, timers and due streams.
    pub fn handle_timeout(&mut self, now: Duration) {
        self.integrate_to(now);
        self.run_timers(now);
        self.send_due_streams(now);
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
                self.param_request_list();
            }
            MavMessage::PARAM_REQUEST_READ(r)
                if self.for_me(r.target_system, r.target_component, true) =>
            {
                self.param_request_read(r);
            }
            MavMessage::PARAM_SET(ps)
                if self.for_me(ps.target_system, ps.target_component, true) =>
            {
                self.param_set(ps);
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

    pub(super) fn for_me(&self, sys: u8, comp: u8, allow_broadcast: bool) -> bool {
        (sys == self.cfg.system_id || (allow_broadcast && sys == 0))
            && (comp == proto::autopilot::AUTOPILOT_COMPONENT || comp == 0)
    }

    pub(super) fn ack(&mut self, command: MavCmd, result: MavResult) {
        self.outbox
            .push_back(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command,
                result,
            }));
    }

    /// STATUSTEXT as the autopilot sends it: PX4 forwards them only once it has heard a GCS.
    pub(super) fn text(&mut self, severity: MavSeverity, text: &str) {
        if self.cfg.flavour == Flavour::Px4 && !self.gcs_heard {
            return;
        }
        self.outbox
            .push_back(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity,
                text: text.into(),
            }));
    }
}

#[cfg(test)]
mod tests;
