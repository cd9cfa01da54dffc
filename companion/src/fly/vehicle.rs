//! One vehicle as the flight core keeps it: its link, where it is in its own sequence (each
//! state carrying its own data), and the set-points it is sent.

use super::outbox::Outbox;
use super::spec::{EXTRAPOLATE_MAX, Limits, VehicleSpec};
use super::startup::{ardupilot::ArduStartup, px4::Px4Startup};
use mavlink::dialects::ardupilotmega::{
    MavCmd, MavFrame, MavMessage, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use proto::autopilot::{AUTOPILOT_COMPONENT, Flavour, Mode, lockstep_echo, type_mask};
use proto::link::VehicleLink;
use proto::timers::Timers;
use proto::{Vec2, v2};
use std::time::Duration;

/// Every deadline of a flight, by what it is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Timer {
    GcsHeartbeat,
    /// Every vehicle must have a heartbeat and a position by then.
    Connect,
    /// The first formation step waits at most this long for aligned samples.
    FormationStart,
    /// The next formation step, should telemetry be late.
    Step,
    /// The end: hold (and land) confirmed by then, or the flight ends anyway.
    End,
    /// A vehicle's command in flight is due for a resend.
    Command(usize),
    /// A vehicle's current state ends or times out.
    Phase(usize),
    /// A vehicle's refused command is tried again.
    Retry(usize),
    /// A vehicle counts as lost unless heard by then.
    Liveness(usize),
    /// The message-timing window closes.
    Window,
    /// A soak's duration is flown.
    SoakEnd,
}

/// Before the flavour's start-up: heartbeat, telemetry request, first position.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Connect {
    Heartbeat,
    Telemetry,
    Position,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum State {
    Connect(Connect),
    Px4(Px4Startup),
    ArduPilot(ArduStartup),
    /// At height, holding, waiting for the others.
    Ready,
    Formation,
    /// Ending: switching to the hold mode; done when the heartbeat shows it.
    Hold {
        mode: Mode,
    },
    Land,
    /// No longer flown by us: lost, or left OFFBOARD/GUIDED on its own.
    Out,
    Done,
}

impl State {
    /// States in which the vehicle is armed under our set-points: leaving OFFBOARD/GUIDED
    /// then is a failsafe or a pilot taking over.
    pub fn controlled(&self) -> bool {
        match self {
            State::Px4(s) => s.armed(),
            State::ArduPilot(s) => s.armed(),
            State::Ready | State::Formation => true,
            _ => false,
        }
    }

    pub fn connecting(&self) -> bool {
        matches!(self, State::Connect(_))
    }
}

pub struct Vehicle {
    pub spec: VehicleSpec,
    pub link: VehicleLink,
    pub state: State,
    /// Last commanded horizontal velocity (the controller's "applied velocity").
    pub u: Vec2,
    /// Reference set-points: where the reference formation has this vehicle (formation frame).
    pub reference: Vec2,
    /// Heading of the last applied velocity, as [`proto::UavState::dir`] keeps it (any
    /// vector along it).
    pub dir: Vec2,
    /// Serial of the telemetry sample the last formation step used.
    pub used: Option<u64>,
    /// The next formation step waits for this vehicle's telemetry: it had fresh telemetry at
    /// the last step. A vehicle that missed a step is not waited for (it may be dead), so one
    /// silent vehicle cannot hold the others back.
    pub awaited: bool,
}

/// What a vehicle's handlers may touch besides the vehicle itself.
pub struct Cx<'a> {
    pub now: Duration,
    pub i: usize,
    pub lim: &'a Limits,
    pub out: &'a mut Outbox,
    pub timers: &'a mut Timers<Timer>,
}

/// A start-up failure: the whole flight fails with this message.
pub type Fail = String;

impl Vehicle {
    pub fn new(spec: VehicleSpec) -> Self {
        Self {
            link: VehicleLink::new(spec.system_id, spec.flavour),
            spec,
            state: State::Connect(Connect::Heartbeat),
            u: Vec2::zeros(),
            reference: Vec2::zeros(),
            dir: proto::v2(1.0, 0.0),
            used: None,
            awaited: true,
        }
    }

    pub fn sys(&self) -> u8 {
        self.spec.system_id
    }

    pub fn flavour(&self) -> Flavour {
        self.link.flavour.unwrap_or(Flavour::Px4)
    }

    /// The name of the vehicle's current mode on its autopilot.
    pub fn mode_name(&self) -> String {
        match self.link.flavour {
            Some(f) => proto::autopilot::describe_mode(f, self.link.custom_mode),
            None => format!("custom mode {}", self.link.custom_mode),
        }
    }

    /// Formation-frame position from the latest telemetry, moved on along its reported velocity
    /// for the sample's age (at most [`EXTRAPOLATE_MAX`]), so a vehicle heard late is placed
    /// where it is now, not where it was.
    pub fn position_at(&self, now: Duration) -> Option<Vec2> {
        self.link.telemetry.map(|t| {
            let age = now
                .saturating_sub(t.sampled)
                .min(EXTRAPOLATE_MAX)
                .as_secs_f64();
            let p = v2(f64::from(t.ned[0]), f64::from(t.ned[1]));
            let vel = v2(f64::from(t.vel[0]), f64::from(t.vel[1]));
            self.spec.origin + p + vel * age
        })
    }

    /// Formation-frame position as last reported.
    pub fn position(&self) -> Option<Vec2> {
        self.link
            .telemetry
            .map(|t| self.spec.origin + v2(f64::from(t.ned[0]), f64::from(t.ned[1])))
    }

    pub fn altitude(&self) -> Option<f64> {
        self.link.telemetry.map(|t| -f64::from(t.ned[2]))
    }

    /// Vertical velocity (NED, down positive) that holds the formation height.
    pub fn altitude_hold(&self, lim: &Limits) -> f64 {
        let Some(t) = self.link.telemetry else {
            return 0.0;
        };
        (lim.gain * (-lim.altitude - f64::from(t.ned[2]))).clamp(-lim.vz_max, lim.vz_max)
    }

    /// Starts a COMMAND_LONG (replacing any in flight) and arms its resend timer.
    pub fn command(&mut self, cx: &mut Cx, command: MavCmd, params: [f32; 7]) {
        let msg = self.link.start_command(cx.now, command, params);
        cx.out.send(cx.now, cx.i, &msg, false);
        if let Some(d) = self.link.next_deadline() {
            cx.timers.set(Timer::Command(cx.i), d);
        }
    }

    /// DO_SET_MODE for `mode` on this vehicle's autopilot.
    pub fn set_mode(&mut self, cx: &mut Cx, mode: Mode) -> Result<(), Fail> {
        let f = self.flavour();
        let Some((p1, p2, p3)) = mode.do_set_mode_params(f) else {
            return Err(format!("system {}: {f} has no {mode:?} mode", self.sys()));
        };
        self.command(
            cx,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
        );
        Ok(())
    }

    /// A set-point with zero horizontal velocity, answering the latest telemetry.
    pub fn send_hold(&self, cx: &mut Cx, vz: f64) {
        self.send_setpoint(cx, Vec2::zeros(), vz, None, false);
    }

    /// A velocity set-point in LOCAL_NED with the latest telemetry's `time_boot_ms` echoed
    /// (the lock-step convention).
    pub fn send_setpoint(&self, cx: &mut Cx, u: Vec2, vz: f64, yaw: Option<f64>, formation: bool) {
        let ned = proto::frame::velocity_to_ned(u);
        let (mask, yaw) = match yaw {
            Some(y) => (type_mask::VELOCITY_YAW, y as f32),
            None => (type_mask::VELOCITY, 0.0),
        };
        self.send_local(cx, mask, [0.0; 3], [ned[0], ned[1], vz], yaw, formation);
    }

    /// A position set-point at formation point `p` and the formation height, with velocity
    /// feed-forward `u`: the autopilot's own position loop closes the gap.
    pub fn send_target(&self, cx: &mut Cx, p: Vec2, u: Vec2, yaw: Option<f64>) {
        let pos = proto::frame::formation_to_ned(p, cx.lim.altitude, self.spec.origin);
        let vel = proto::frame::velocity_to_ned(u);
        let (mask, yaw) = match yaw {
            Some(y) => (type_mask::POSITION_VELOCITY_YAW, y as f32),
            None => (type_mask::POSITION_VELOCITY, 0.0),
        };
        self.send_local(cx, mask, pos, [vel[0], vel[1], 0.0], yaw, true);
    }

    /// Every set-point answers a sample the vehicle took at most `telemetry_max_age_s` ago;
    /// none goes out from stale telemetry (after a stall, say), so the autopilot's own
    /// offboard-loss failsafe is never kept at bay by set-points computed from the past.
    fn send_local(
        &self,
        cx: &mut Cx,
        mask: u16,
        pos: [f64; 3],
        vel: [f64; 3],
        yaw: f32,
        formation: bool,
    ) {
        if self.link.fresh_telemetry(cx.now, cx.lim.max_age).is_none() {
            return;
        }
        let echo = self
            .link
            .telemetry
            .map(|t| lockstep_echo(t.time_boot_ms))
            .unwrap_or(0);
        let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: echo,
            x: pos[0] as f32,
            y: pos[1] as f32,
            z: pos[2] as f32,
            vx: vel[0] as f32,
            vy: vel[1] as f32,
            vz: vel[2] as f32,
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
            target_system: self.spec.system_id,
            target_component: AUTOPILOT_COMPONENT,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        });
        cx.out.send(cx.now, cx.i, &msg, formation);
    }

    /// Whether the vehicle has telemetry newer than the last formation step used.
    pub fn has_new_telemetry(&self) -> bool {
        match (self.link.telemetry, self.used) {
            (Some(t), Some(u)) => t.serial > u,
            (Some(_), None) => true,
            (None, _) => false,
        }
    }
}
