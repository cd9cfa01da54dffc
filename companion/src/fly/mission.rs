//! The mission sequencer: takes every vehicle from "heard nothing" to flying in formation and
//! back to a safe mode, by each autopilot's own rules. A pure state machine in the style of
//! quinn-proto: `handle(now, ..)` for each message, `poll(now)` for timers, `poll_transmit()`
//! and `poll_event()` for what comes out, `poll_timeout()` for when to call again. It never
//! reads a clock, so the same code runs in real time, sped up and in lock-step.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MavCmd, MavFrame, MavMessage, MavResult, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use proto::autopilot::{
    AUTOPILOT_COMPONENT, Flavour, Mode, gcs_heartbeat, lockstep_echo, type_mask,
};
use proto::controller::{Command, Controller, UavState};
use proto::link::{CommandOutcome, LinkEvent, VehicleLink};
use proto::scenario::{MissionSection, OnVehicleLost, Scenario};
use proto::vshape::leader_index;
use proto::{Vec2, v2};
use std::collections::VecDeque;
use std::time::Duration;

/// LOCAL_POSITION_NED's message id, for SET_MESSAGE_INTERVAL.
const LOCAL_POSITION_NED_ID: f32 = 32.0;
/// How long past a missed control period the sequencer waits for late telemetry before it
/// steps with what it has.
const STEP_GRACE: f64 = 0.5;
/// Longest a silent vehicle's position is extrapolated along its last velocity.
pub const EXTRAPOLATE_MAX: Duration = Duration::from_secs(1);
/// GCS heartbeat period.
const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);

/// One vehicle as configured.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleSpec {
    pub system_id: u8,
    /// Where the vehicle's local NED origin sits in the formation frame.
    pub origin: Vec2,
    pub flavour: Option<Flavour>,
    /// Where it is reached (its endpoint), for messages.
    pub label: String,
}

/// Where one vehicle is in its own sequence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Step {
    WaitHeartbeat,
    RequestTelemetry,
    WaitPosition,
    /// PX4: set-points stream before OFFBOARD is asked for.
    PreStream {
        since: Duration,
    },
    SetMode,
    Arm {
        since: Duration,
    },
    /// ArduPilot: NAV_TAKEOFF in flight or climbing under the autopilot's own takeoff.
    Takeoff,
    /// Climbing to the formation height with altitude-hold set-points (PX4) or under the
    /// autopilot's takeoff (ArduPilot).
    Climb {
        since: Duration,
    },
    /// At height: altitude-hold set-points for a moment, so every vehicle is steady (and
    /// ArduPilot's own takeoff has handed over to our set-points) before the formation starts.
    Settle {
        since: Duration,
    },
    /// At height, holding, waiting for the others.
    Ready,
    Formation,
    /// Lost (no heartbeat) or out of our control (left OFFBOARD/GUIDED).
    Out,
    /// Switching to the hold mode at the end; done when the heartbeat shows it.
    Hold {
        mode: Mode,
    },
    Land,
    Done,
}

/// The whole flight's phase.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Startup,
    Formation,
    Ending,
    Finished,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Phase::Startup => "startup",
            Phase::Formation => "formation",
            Phase::Ending => "ending",
            Phase::Finished => "finished",
        }
    }
}

/// Why the flight ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// The leader reached the goal.
    Reached,
    /// Stopped by the operator.
    Interrupted,
    /// A vehicle was lost and the policy ended the flight.
    VehicleLost(String),
    /// Start-up or a command failed.
    Failed(String),
    /// `run.max_steps` control steps flown without reaching the goal.
    StepLimit,
}

/// What the sequencer reports.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    Log(String),
    /// One control step: the positions it used (formation frame) and the commands it sent.
    /// `vehicles[k]` is the vehicle index of slot k.
    Sample {
        step: u64,
        t: f64,
        vehicles: Vec<usize>,
        states: Vec<UavState>,
        commands: Vec<Command>,
    },
    Finished(Outcome),
}

/// A message for vehicle `vehicle`.
#[derive(Clone, Debug, PartialEq)]
pub struct Transmit {
    pub vehicle: usize,
    pub msg: MavMessage,
}

struct Vehicle {
    spec: VehicleSpec,
    link: VehicleLink,
    step: Step,
    /// Last commanded horizontal velocity (the controller's "applied velocity").
    u: Vec2,
    heading: f64,
    /// time_boot_ms of the telemetry the last formation step used.
    used_ms: Option<u32>,
    /// When to try a refused-for-now command (arming) again.
    retry_at: Option<Duration>,
    /// The next formation step waits for this vehicle's telemetry: it had fresh telemetry at
    /// the last step. A vehicle that missed a step is not waited for (it may be dead), so one
    /// silent vehicle cannot hold the others back.
    awaited: bool,
}

/// Timeouts and gains of a flight, in the units the sequencer uses.
#[derive(Clone, Debug)]
struct Limits {
    dt: Duration,
    altitude: f64,
    tol: f64,
    gain: f64,
    vz_max: f64,
    yaw: bool,
    max_age: Duration,
    hb_timeout: Duration,
    connect: Duration,
    arm: Duration,
    climb: Duration,
    prestream: Duration,
    settle: Duration,
    end: Duration,
    on_lost: OnVehicleLost,
    land: bool,
}

impl Limits {
    fn new(m: &MissionSection, dt: f64, land: bool) -> Self {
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
        }
    }
}

/// The sequencer for one flight.
pub struct Mission {
    lim: Limits,
    controller: Controller,
    world: proto::World,
    goal: Vec2,
    goal_tolerance: f64,
    max_steps: u64,
    vehicles: Vec<Vehicle>,
    phase: Phase,
    phase_since: Duration,
    /// Formation slot -> vehicle index.
    slots: Vec<usize>,
    step: u64,
    last_step_at: Option<Duration>,
    formation_start: Duration,
    last_commands: Vec<Command>,
    next_heartbeat: Duration,
    /// When every vehicle became ready.
    ready_since: Option<Duration>,
    /// The vehicles' `time_boot_ms` runs on the mission's own clock (the bundled SITL).
    shared_clock: bool,
    outcome: Option<Outcome>,
    out: VecDeque<Transmit>,
    events: VecDeque<Event>,
    link_events: Vec<LinkEvent>,
}

impl Mission {
    pub fn new(scenario: &Scenario, vehicles: Vec<VehicleSpec>, land: bool) -> Self {
        let lim = Limits::new(&scenario.file.mission, scenario.run.dt, land);
        let vehicles = vehicles
            .into_iter()
            .map(|spec| Vehicle {
                link: VehicleLink::new(spec.system_id, spec.flavour),
                spec,
                step: Step::WaitHeartbeat,
                u: Vec2::zeros(),
                heading: 0.0,
                used_ms: None,
                retry_at: None,
                awaited: true,
            })
            .collect::<Vec<_>>();
        Self {
            slots: (0..vehicles.len()).collect(),
            lim,
            controller: Controller::new(scenario.params),
            world: scenario.world.clone(),
            goal: scenario.goal,
            goal_tolerance: scenario.run.goal_tolerance,
            max_steps: scenario.run.max_steps,
            vehicles,
            phase: Phase::Startup,
            phase_since: Duration::ZERO,
            step: 0,
            last_step_at: None,
            formation_start: Duration::ZERO,
            last_commands: Vec::new(),
            next_heartbeat: Duration::ZERO,
            ready_since: None,
            shared_clock: false,
            outcome: None,
            out: VecDeque::new(),
            events: VecDeque::new(),
            link_events: Vec::new(),
        }
    }

    /// Declares that the vehicles' `time_boot_ms` is the mission's clock (an in-process SITL).
    pub fn set_shared_clock(&mut self, shared: bool) {
        self.shared_clock = shared;
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn step_index(&self) -> u64 {
        self.step
    }

    pub fn link(&self, i: usize) -> &VehicleLink {
        &self.vehicles[i].link
    }

    pub fn len(&self) -> usize {
        self.vehicles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.vehicles.is_empty()
    }

    /// The vehicle a message from `system_id` belongs to.
    pub fn vehicle_of(&self, system_id: u8) -> Option<usize> {
        self.vehicles
            .iter()
            .position(|v| v.spec.system_id == system_id)
    }

    /// Formation-frame position of vehicle `i` from its latest telemetry, at `now`: moved on
    /// along its reported velocity for the telemetry's age (at most [`EXTRAPOLATE_MAX`]), so
    /// a vehicle that falls silent is not taken to have stopped dead where it was last heard.
    pub fn position_at(&self, i: usize, now: Duration) -> Option<Vec2> {
        let v = &self.vehicles[i];
        v.link.telemetry.map(|t| {
            // On a clock shared with the vehicles (the bundled SITL) the sample's own time
            // says how old it is; otherwise its arrival does.
            let sampled = if self.shared_clock {
                Duration::from_millis(u64::from(t.time_boot_ms))
            } else {
                t.received
            };
            let age = now
                .saturating_sub(sampled)
                .min(EXTRAPOLATE_MAX)
                .as_secs_f64();
            let p = v2(f64::from(t.ned[0]), f64::from(t.ned[1]));
            let vel = v2(f64::from(t.vel[0]), f64::from(t.vel[1]));
            v.spec.origin + p + vel * age
        })
    }

    /// Formation-frame position of vehicle `i` as last reported.
    pub fn position(&self, i: usize) -> Option<Vec2> {
        let v = &self.vehicles[i];
        v.link
            .telemetry
            .map(|t| v.spec.origin + v2(f64::from(t.ned[0]), f64::from(t.ned[1])))
    }

    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.out.pop_front()
    }

    pub fn poll_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

    fn log(&mut self, s: String) {
        self.events.push_back(Event::Log(s));
    }

    fn send(&mut self, vehicle: usize, msg: MavMessage) {
        self.out.push_back(Transmit { vehicle, msg });
    }

    fn finish(&mut self, now: Duration, outcome: Outcome) {
        if self.outcome.is_none() {
            self.outcome = Some(outcome);
        }
        self.phase = Phase::Ending;
        self.phase_since = now;
        for i in 0..self.vehicles.len() {
            self.begin_hold(now, i);
        }
    }

    /// Stop now: zero velocity to every vehicle we control, then hold mode (Ctrl-C).
    pub fn interrupt(&mut self, now: Duration) {
        if matches!(self.phase, Phase::Ending | Phase::Finished) {
            return;
        }
        self.log("interrupted: zero velocity, then hold mode for every vehicle".into());
        self.finish(now, Outcome::Interrupted);
    }

    /// Takes in one message from vehicle `i`.
    pub fn handle(&mut self, now: Duration, i: usize, header: &MavHeader, msg: &MavMessage) {
        let mut events = std::mem::take(&mut self.link_events);
        events.clear();
        self.vehicles[i].link.handle(now, header, msg, &mut events);
        for e in events.drain(..) {
            self.on_link_event(now, i, e);
        }
        self.link_events = events;
    }

    fn on_link_event(&mut self, now: Duration, i: usize, e: LinkEvent) {
        let sys = self.vehicles[i].spec.system_id;
        match e {
            LinkEvent::FirstHeartbeat(f) => self.log(format!("system {sys}: heartbeat, {f}")),
            LinkEvent::ModeChanged(m) => {
                let f = self.vehicles[i].link.flavour;
                let name = match (m, f) {
                    (Some(m), Some(f)) => m.name(f).to_owned(),
                    _ => format!("custom mode {}", self.vehicles[i].link.custom_mode),
                };
                self.log(format!("system {sys}: mode {name}"));
                if self.vehicles[i].step == Step::Formation && m != Some(Mode::Offboard) {
                    self.vehicle_out(now, i, format!("left {} (now {name})", offboard_name(f)));
                }
            }
            LinkEvent::ArmedChanged(a) => self.log(format!(
                "system {sys}: {}",
                if a { "armed" } else { "disarmed" }
            )),
            LinkEvent::StatusText(t) => self.log(format!("system {sys} says: {t}")),
            LinkEvent::Telemetry => self.on_telemetry(now, i),
            LinkEvent::CommandDone(cmd, outcome) => self.on_command_done(now, i, cmd, outcome),
        }
    }

    fn on_telemetry(&mut self, now: Duration, i: usize) {
        match self.vehicles[i].step {
            Step::WaitPosition => self.after_position(now, i),
            Step::PreStream { .. } | Step::SetMode | Step::Arm { .. }
                if self.vehicles[i].link.flavour == Some(Flavour::Px4) =>
            {
                self.send_hold(i, 0.0)
            }
            Step::Climb { .. } if self.vehicles[i].link.flavour == Some(Flavour::Px4) => {
                let vz = self.altitude_hold(i);
                self.send_hold(i, vz);
                self.check_climb(now, i);
            }
            Step::Climb { .. } | Step::Takeoff => self.check_climb(now, i),
            Step::Settle { .. } | Step::Ready => {
                let vz = self.altitude_hold(i);
                self.send_hold(i, vz);
                self.maybe_start_formation(now);
            }
            Step::Formation if self.all_fresh_since_last_step() => self.formation_step(now),
            // Ending: keep answering with zero velocity until the hold (or the landing) is
            // confirmed. The hold modes ignore it; a lock-stepped SITL need not wait for us.
            Step::Hold { .. } | Step::Land => self.send_hold(i, 0.0),
            _ => {}
        }
    }

    fn after_position(&mut self, now: Duration, i: usize) {
        let v = &mut self.vehicles[i];
        match v.link.flavour {
            Some(Flavour::Px4) => {
                v.step = Step::PreStream { since: now };
                self.send_hold(i, 0.0);
            }
            _ => self.start_set_mode(now, i, Mode::Offboard),
        }
    }

    fn start_set_mode(&mut self, now: Duration, i: usize, mode: Mode) {
        let f = self.vehicles[i].link.flavour.unwrap_or(Flavour::Px4);
        let Some((p1, p2, p3)) = mode.do_set_mode_params(f) else {
            self.fail(
                now,
                format!(
                    "system {}: {f} has no {mode:?} mode",
                    self.vehicles[i].spec.system_id
                ),
            );
            return;
        };
        if mode == Mode::Offboard {
            self.vehicles[i].step = Step::SetMode;
        }
        let msg = self.vehicles[i].link.start_command(
            now,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
        );
        self.send(i, msg);
    }

    fn start_arm(&mut self, now: Duration, i: usize) {
        if !matches!(self.vehicles[i].step, Step::Arm { .. }) {
            self.vehicles[i].step = Step::Arm { since: now };
        }
        let msg = self.vehicles[i].link.start_command(
            now,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        self.send(i, msg);
    }

    fn on_command_done(&mut self, now: Duration, i: usize, cmd: MavCmd, outcome: CommandOutcome) {
        let sys = self.vehicles[i].spec.system_id;
        let step = self.vehicles[i].step;
        let flavour = self.vehicles[i].link.flavour;
        let result = match outcome {
            CommandOutcome::Answered(r) => r,
            CommandOutcome::Unanswered => {
                if matches!(step, Step::Hold { .. } | Step::Land) {
                    self.log(format!("system {sys}: no answer to {cmd:?}"));
                    self.vehicles[i].step = Step::Done;
                    return;
                }
                self.fail(now, format!("system {sys}: no COMMAND_ACK for {cmd:?}"));
                return;
            }
        };
        let accepted = result == MavResult::MAV_RESULT_ACCEPTED;
        match (step, cmd) {
            (Step::RequestTelemetry, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL) => {
                if !accepted {
                    self.fail(now, format!("system {sys}: SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED answered {result:?}"));
                    return;
                }
                self.vehicles[i].step = Step::WaitPosition;
                if self.vehicles[i].link.telemetry.is_some() {
                    self.after_position(now, i);
                }
            }
            (Step::SetMode, MavCmd::MAV_CMD_DO_SET_MODE) => {
                if accepted {
                    self.start_arm(now, i);
                } else if result == MavResult::MAV_RESULT_TEMPORARILY_REJECTED {
                    // PX4 refuses OFFBOARD until set-points have streamed: stream longer.
                    self.log(format!(
                        "system {sys}: {} temporarily rejected, retrying",
                        offboard_name(flavour)
                    ));
                    self.vehicles[i].step = Step::PreStream { since: now };
                } else {
                    let texts = self.vehicles[i].link.recent_texts();
                    self.fail(
                        now,
                        format!(
                            "system {sys}: {} refused ({result:?}) {texts}",
                            offboard_name(flavour)
                        ),
                    );
                }
            }
            (Step::Arm { since }, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) => {
                let retry = result == MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                    || (result == MavResult::MAV_RESULT_FAILED
                        && flavour == Some(Flavour::ArduPilot));
                if accepted {
                    self.armed_ok(now, i);
                } else if retry && now < since + self.lim.arm {
                    // Not ready yet (estimator, pre-arm checks): try again in a second.
                    self.vehicles[i].retry_at = Some(now + Duration::from_secs(1));
                } else if retry {
                    let texts = self.vehicles[i].link.recent_texts();
                    let secs = self.lim.arm.as_secs_f64();
                    self.fail(
                        now,
                        format!("system {sys}: not armed after {secs} s (last answer {result:?}) {texts}"),
                    );
                } else {
                    let texts = self.vehicles[i].link.recent_texts();
                    self.fail(
                        now,
                        format!("system {sys}: arming refused ({result:?}) {texts}"),
                    );
                }
            }
            (Step::Takeoff, MavCmd::MAV_CMD_NAV_TAKEOFF) => {
                if accepted {
                    self.vehicles[i].step = Step::Climb { since: now };
                } else {
                    let texts = self.vehicles[i].link.recent_texts();
                    self.fail(
                        now,
                        format!("system {sys}: takeoff refused ({result:?}) {texts}"),
                    );
                }
            }
            // Accepted: done once the heartbeat shows the mode (`poll_vehicle`).
            (Step::Hold { .. }, MavCmd::MAV_CMD_DO_SET_MODE) if !accepted => {
                self.log(format!("system {sys}: hold mode refused ({result:?})"));
                self.after_hold(now, i);
            }
            (Step::Land, MavCmd::MAV_CMD_NAV_LAND) if !accepted => {
                self.log(format!("system {sys}: landing refused ({result:?})"));
                self.vehicles[i].step = Step::Done;
            }
            _ => {}
        }
    }

    /// Armed: ArduPilot takes off with NAV_TAKEOFF; PX4 climbs on our set-points in OFFBOARD.
    fn armed_ok(&mut self, now: Duration, i: usize) {
        self.vehicles[i].retry_at = None;
        match self.vehicles[i].link.flavour {
            Some(Flavour::ArduPilot) => {
                self.vehicles[i].step = Step::Takeoff;
                let alt = self.lim.altitude as f32;
                let msg = self.vehicles[i].link.start_command(
                    now,
                    MavCmd::MAV_CMD_NAV_TAKEOFF,
                    [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, alt],
                );
                self.send(i, msg);
            }
            _ => self.vehicles[i].step = Step::Climb { since: now },
        }
    }

    fn check_climb(&mut self, now: Duration, i: usize) {
        let Some(t) = self.vehicles[i].link.telemetry else {
            return;
        };
        let alt = -f64::from(t.ned[2]);
        let step = self.vehicles[i].step;
        if let Step::Climb { since } = step {
            if (alt - self.lim.altitude).abs() <= self.lim.tol || alt >= self.lim.altitude {
                self.vehicles[i].step = Step::Settle { since: now };
                self.log(format!(
                    "system {}: at formation height {alt:.2} m",
                    self.vehicles[i].spec.system_id
                ));
            } else if now > since + self.lim.climb {
                self.fail(
                    now,
                    format!(
                        "system {}: did not reach {} m in time (at {alt:.2} m)",
                        self.vehicles[i].spec.system_id, self.lim.altitude
                    ),
                );
            }
        }
    }

    fn altitude_hold(&self, i: usize) -> f64 {
        let Some(t) = self.vehicles[i].link.telemetry else {
            return 0.0;
        };
        let z_target = -self.lim.altitude;
        (self.lim.gain * (z_target - f64::from(t.ned[2]))).clamp(-self.lim.vz_max, self.lim.vz_max)
    }

    /// A set-point with zero horizontal velocity, answering the latest telemetry.
    fn send_hold(&mut self, i: usize, vz: f64) {
        self.send_setpoint(i, Vec2::zeros(), vz, None);
    }

    fn send_setpoint(&mut self, i: usize, u: Vec2, vz: f64, yaw: Option<f64>) {
        let v = &self.vehicles[i];
        let echo = v
            .link
            .telemetry
            .map(|t| lockstep_echo(t.time_boot_ms))
            .unwrap_or(0);
        let ned = proto::frame::velocity_to_ned(u);
        let (mask, yaw) = match yaw {
            Some(y) => (type_mask::VELOCITY_YAW, y as f32),
            None => (type_mask::VELOCITY, 0.0),
        };
        let msg = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: echo,
            x: 0.0,
            y: 0.0,
            z: 0.0,
            vx: ned[0] as f32,
            vy: ned[1] as f32,
            vz: vz as f32,
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw,
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
            target_system: v.spec.system_id,
            target_component: AUTOPILOT_COMPONENT,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        });
        self.send(i, msg);
    }

    /// Starts the formation once every vehicle is ready, at the end of a complete set of
    /// telemetry samples when the vehicles share one clock (the bundled SITL), so the first
    /// step sees the whole formation at one instant; vehicles with their own clocks start
    /// after at most two control periods.
    fn maybe_start_formation(&mut self, now: Duration) {
        if self.phase != Phase::Startup {
            return;
        }
        if !self.vehicles.iter().all(|v| v.step == Step::Ready) {
            return;
        }
        let since = *self.ready_since.get_or_insert(now);
        let times: Vec<Option<u32>> = self
            .vehicles
            .iter()
            .map(|v| v.link.telemetry.map(|t| t.time_boot_ms))
            .collect();
        let aligned = times.iter().all(|t| t.is_some() && *t == times[0]);
        if !aligned && now < since + self.lim.dt * 2 {
            return;
        }
        self.phase = Phase::Formation;
        self.phase_since = now;
        self.formation_start = now;
        self.step = 0;
        self.last_step_at = None;
        for v in &mut self.vehicles {
            v.step = Step::Formation;
            v.u = Vec2::zeros();
            v.heading = 0.0;
            // The first step waits for a sample from every vehicle newer than these, so it
            // sees the whole formation at one instant.
            v.used_ms = v.link.telemetry.map(|t| t.time_boot_ms);
        }
        self.log(format!(
            "all {} vehicles at height: formation flight starts",
            self.vehicles.len()
        ));
    }

    /// Whether vehicle `k` has telemetry newer than the last step used.
    fn has_new_telemetry(&self, k: usize) -> bool {
        let v = &self.vehicles[k];
        match (v.link.telemetry, v.used_ms) {
            (Some(t), Some(u)) => t.time_boot_ms > u,
            (Some(_), None) => true,
            (None, _) => false,
        }
    }

    /// Every awaited vehicle of the formation has telemetry newer than the last step used.
    fn all_fresh_since_last_step(&self) -> bool {
        self.slots.iter().any(|&k| self.has_new_telemetry(k))
            && self
                .slots
                .iter()
                .all(|&k| !self.vehicles[k].awaited || self.has_new_telemetry(k))
    }

    fn formation_step(&mut self, now: Duration) {
        if self.slots.is_empty() {
            return;
        }
        self.last_step_at = Some(now);
        let states: Vec<UavState> = self
            .slots
            .iter()
            .map(|&k| {
                let v = &self.vehicles[k];
                let p = self.position_at(k, now).unwrap_or(v.spec.origin);
                UavState {
                    p,
                    v: v.u,
                    heading: v.heading,
                }
            })
            .collect();
        let t = (now - self.formation_start).as_secs_f64();
        self.events.push_back(Event::Sample {
            step: self.step,
            t,
            vehicles: self.slots.clone(),
            states: states.clone(),
            commands: std::mem::take(&mut self.last_commands),
        });
        let leader = leader_index(states.len());
        if (states[leader].p - self.goal).norm() <= self.goal_tolerance {
            self.log(format!(
                "leader (system {}) reached the goal at step {}",
                self.vehicles[self.slots[leader]].spec.system_id, self.step
            ));
            self.finish(now, Outcome::Reached);
            return;
        }
        if self.step >= self.max_steps {
            self.log(format!(
                "{} control steps without reaching the goal: stopping",
                self.step
            ));
            self.finish(now, Outcome::StepLimit);
            return;
        }
        let mut commands = Vec::with_capacity(states.len());
        self.controller
            .commands(&states, &self.world, self.goal, &mut commands);
        for (slot, cmd) in commands.iter().enumerate() {
            let k = self.slots[slot];
            self.vehicles[k].awaited = self.has_new_telemetry(k);
            let fresh = self.vehicles[k]
                .link
                .fresh_telemetry(now, self.lim.max_age)
                .is_some();
            self.vehicles[k].used_ms = self.vehicles[k].link.telemetry.map(|t| t.time_boot_ms);
            if fresh {
                let vz = self.altitude_hold(k);
                let yaw = self
                    .lim
                    .yaw
                    .then(|| proto::geom::heading_of(cmd.u).unwrap_or(self.vehicles[k].heading));
                self.send_setpoint(k, cmd.u, vz, yaw);
                let v = &mut self.vehicles[k];
                v.u = cmd.u;
                if let Some(h) = proto::geom::heading_of(cmd.u) {
                    v.heading = h;
                }
            } else {
                // Stale telemetry: no set-point, so the autopilot's own failsafe acts.
                self.vehicles[k].u = Vec2::zeros();
            }
        }
        self.last_commands = commands;
        self.step += 1;
    }

    fn vehicle_out(&mut self, now: Duration, i: usize, why: String) {
        if matches!(self.vehicles[i].step, Step::Out | Step::Done) {
            return;
        }
        let sys = self.vehicles[i].spec.system_id;
        self.vehicles[i].step = Step::Out;
        self.log(format!("system {sys}: {why}; it leaves the formation"));
        if self.phase != Phase::Formation {
            return;
        }
        self.slots.retain(|&k| k != i);
        match self.lim.on_lost {
            OnVehicleLost::Reform if self.slots.len() >= 2 => {
                let leader = self.vehicles[self.slots[leader_index(self.slots.len())]]
                    .spec
                    .system_id;
                self.log(format!(
                    "re-forming a V of {} with system {leader} leading",
                    self.slots.len()
                ));
                // Followers keep their last command; the new V is anchored on the new leader.
            }
            OnVehicleLost::Reform => {
                self.finish(
                    now,
                    Outcome::VehicleLost(format!("system {sys} {why}; fewer than 2 vehicles left")),
                );
            }
            OnVehicleLost::HoldAll => self.finish(
                now,
                Outcome::VehicleLost(format!("system {sys} {why}; all vehicles hold")),
            ),
            OnVehicleLost::LandAll => {
                self.lim.land = true;
                self.finish(
                    now,
                    Outcome::VehicleLost(format!("system {sys} {why}; all vehicles land")),
                );
            }
        }
    }

    fn fail(&mut self, now: Duration, why: String) {
        self.log(format!("error: {why}"));
        self.finish(now, Outcome::Failed(why));
    }

    /// Ending: zero velocity, then the hold mode (PX4 AUTO.LOITER, ArduPilot BRAKE), then land if asked.
    fn begin_hold(&mut self, now: Duration, i: usize) {
        let v = &self.vehicles[i];
        if matches!(
            v.step,
            Step::Out | Step::Done | Step::Hold { .. } | Step::Land
        ) {
            return;
        }
        let controlled = v.link.mode == Some(Mode::Offboard) || v.link.armed;
        if !controlled || !v.link.alive(now, self.lim.hb_timeout) {
            self.vehicles[i].step = Step::Done;
            return;
        }
        let mode = match v.link.flavour {
            Some(Flavour::ArduPilot) => Mode::Brake,
            _ => Mode::Loiter,
        };
        self.send_hold(i, 0.0);
        self.vehicles[i].step = Step::Hold { mode };
        self.start_set_mode(now, i, mode);
    }

    /// In its hold mode (or refused it): land if the flight asks for it, else done.
    fn after_hold(&mut self, now: Duration, i: usize) {
        let land = self.lim.land
            && matches!(
                self.outcome,
                Some(Outcome::Reached | Outcome::VehicleLost(_))
            );
        if land {
            self.vehicles[i].step = Step::Land;
            let msg = self.vehicles[i]
                .link
                .start_command(now, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
            self.send(i, msg);
        } else {
            self.vehicles[i].step = Step::Done;
        }
    }

    /// Timers: GCS heartbeat, command retries, deadlines, stale and lost vehicles.
    pub fn poll(&mut self, now: Duration) {
        if now >= self.next_heartbeat && self.phase != Phase::Finished {
            self.next_heartbeat = now + HEARTBEAT_PERIOD;
            for i in 0..self.vehicles.len() {
                if self.vehicles[i].step != Step::Out {
                    self.send(i, gcs_heartbeat());
                }
            }
        }
        let mut events = std::mem::take(&mut self.link_events);
        for i in 0..self.vehicles.len() {
            events.clear();
            if let Some(msg) = self.vehicles[i].link.poll_command(now, &mut events) {
                self.send(i, msg);
            }
            for e in events.drain(..) {
                self.on_link_event(now, i, e);
            }
        }
        self.link_events = events;
        for i in 0..self.vehicles.len() {
            self.poll_vehicle(now, i);
        }
        if self.phase == Phase::Startup && now > self.phase_since + self.lim.connect {
            let missing: Vec<String> = self
                .vehicles
                .iter()
                .filter(|v| {
                    matches!(
                        v.step,
                        Step::WaitHeartbeat | Step::RequestTelemetry | Step::WaitPosition
                    )
                })
                .map(|v| {
                    let what = if v.step == Step::WaitHeartbeat {
                        "no heartbeat"
                    } else {
                        "no position"
                    };
                    format!("system {} at {} ({what})", v.spec.system_id, v.spec.label)
                })
                .collect();
            if !missing.is_empty() {
                self.fail(now, format!("timed out waiting for {}", missing.join(", ")));
            }
        }
        if self.phase == Phase::Formation {
            let due = self
                .last_step_at
                .map(|t| t + self.lim.dt.mul_f64(1.0 + STEP_GRACE));
            if due.is_some_and(|d| now >= d) {
                self.formation_step(now);
            }
        }
        if self.phase == Phase::Ending {
            let all_done = self
                .vehicles
                .iter()
                .all(|v| matches!(v.step, Step::Done | Step::Out));
            if all_done || now > self.phase_since + self.lim.end {
                if !all_done {
                    self.log("end: not every vehicle confirmed its final mode in time".into());
                }
                self.phase = Phase::Finished;
                let outcome = self
                    .outcome
                    .clone()
                    .unwrap_or(Outcome::Failed("ended without outcome".into()));
                self.events.push_back(Event::Finished(outcome));
            }
        }
    }

    fn poll_vehicle(&mut self, now: Duration, i: usize) {
        let alive = self.vehicles[i].link.alive(now, self.lim.hb_timeout);
        let step = self.vehicles[i].step;
        match step {
            Step::WaitHeartbeat
                if self.vehicles[i].link.flavour.is_some()
                    && self.vehicles[i].link.last_heartbeat.is_some() =>
            {
                self.vehicles[i].step = Step::RequestTelemetry;
                let interval_us = self.lim.dt.as_micros() as f32;
                let msg = self.vehicles[i].link.start_command(
                    now,
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [LOCAL_POSITION_NED_ID, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
                );
                self.send(i, msg);
            }
            Step::Hold { mode } if self.vehicles[i].link.mode == Some(mode) => {
                let sys = self.vehicles[i].spec.system_id;
                let f = self.vehicles[i].link.flavour.unwrap_or(Flavour::Px4);
                self.log(format!("system {sys}: holding in {}", mode.name(f)));
                self.after_hold(now, i);
            }
            Step::Land
                if !self.vehicles[i].link.armed && !self.vehicles[i].link.command_pending() =>
            {
                self.log(format!(
                    "system {}: landed and disarmed",
                    self.vehicles[i].spec.system_id
                ));
                self.vehicles[i].step = Step::Done;
            }
            Step::Settle { since } if now >= since + self.lim.settle => {
                self.vehicles[i].step = Step::Ready;
                self.maybe_start_formation(now);
            }
            Step::PreStream { since }
                if now >= since + self.lim.prestream
                    && !self.vehicles[i].link.command_pending() =>
            {
                self.start_set_mode(now, i, Mode::Offboard);
            }
            Step::Arm { since } if !self.vehicles[i].link.command_pending() => {
                if self.vehicles[i].link.armed {
                    // Armed although the answer was lost.
                    self.armed_ok(now, i);
                } else if self.vehicles[i].retry_at.is_some_and(|t| now >= t) {
                    self.vehicles[i].retry_at = None;
                    self.start_arm(now, i);
                } else if now > since + self.lim.arm {
                    let texts = self.vehicles[i].link.recent_texts();
                    let sys = self.vehicles[i].spec.system_id;
                    self.fail(
                        now,
                        format!(
                            "system {sys}: not armed after {} s {texts}",
                            self.lim.arm.as_secs_f64()
                        ),
                    );
                }
            }
            Step::Formation | Step::Ready | Step::Settle { .. } | Step::Climb { .. } if !alive => {
                let t = self.lim.hb_timeout.as_secs_f64();
                if self.phase == Phase::Formation {
                    self.vehicle_out(now, i, format!("lost (no heartbeat for {t} s)"));
                } else {
                    self.fail(
                        now,
                        format!(
                            "system {} lost (no heartbeat for {t} s) before the formation started",
                            self.vehicles[i].spec.system_id
                        ),
                    );
                }
            }
            _ => {}
        }
    }

    /// When `poll` next needs to run.
    pub fn poll_timeout(&self) -> Duration {
        let mut t = self.next_heartbeat;
        for v in &self.vehicles {
            if let Some(d) = v.link.next_deadline() {
                t = t.min(d);
            }
            if let Step::PreStream { since } = v.step {
                t = t.min(since + self.lim.prestream);
            }
            if let Some(r) = v.retry_at {
                t = t.min(r);
            }
            if let Step::Settle { since } = v.step {
                t = t.min(since + self.lim.settle);
            }
        }
        if self.phase == Phase::Formation
            && let Some(last) = self.last_step_at
        {
            t = t.min(last + self.lim.dt.mul_f64(1.0 + STEP_GRACE));
        }
        t
    }
}

fn offboard_name(f: Option<Flavour>) -> &'static str {
    match f {
        Some(f) => Mode::Offboard.name(f),
        None => "OFFBOARD",
    }
}
