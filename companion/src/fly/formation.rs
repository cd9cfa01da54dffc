//! The formation phase: when every vehicle is ready, the behaviour stack runs on the vehicles'
//! telemetry, one step per complete set of samples, and the V re-forms when one is lost.

use super::ending;
use super::event::{Event, Outcome};
use super::flight::{FlightCore, Phase, SoakRun};
use super::spec::STEP_GRACE;
use super::vehicle::{State, Timer, Vehicle};
use crate::stepper::StepEnd;
use proto::autopilot::Mode;
use proto::controller::{Command, UavState};
use proto::scenario::{OnVehicleLost, Scenario, Setpoints};
use proto::vshape::leader_index;
use proto::{Vec2, geom};
use std::time::Duration;

pub struct Formation {
    setpoints: Setpoints,
    leash: f64,
    r_a: f64,
    /// Formation slot -> vehicle index.
    slots: Vec<usize>,
    /// Leading slots known to be fresh (or not awaited) since the vehicles' `used` and
    /// `awaited` last changed: each telemetry resumes the scan there, so a step of n vehicles
    /// costs n checks rather than n^2 / 2. A slot stays fresh until then, as serials only grow.
    fresh_prefix: usize,
    start: Duration,
    /// When every vehicle became ready.
    ready_since: Option<Duration>,
    /// The commands of the last step, by slot: they made the next sample, which carries them
    /// to the run directory (its `active` letters and reconfiguration counts).
    last_commands: Vec<Command>,
    soak: Option<Legs>,
}

/// A soak's legs: goal, then start, then goal..., with a dwell at each end.
struct Legs {
    run: SoakRun,
    dwell: Duration,
    /// Leg k flies to `ends[k % 2]`.
    ends: [Vec2; 2],
    leg: u64,
    /// At an end, re-forming until then.
    turn_at: Option<Duration>,
    /// Turned at an end: slow until then.
    slow_until: Option<Duration>,
}

/// After a soak's turn the formation flies through itself to trail the other way: slowly, so
/// vehicles that lag their references keep r_a (at full speed the bundled PX4 model's came to
/// 0.21 m of each other at every turn).
const TURN_SPEED: f64 = 0.2;
const TURN_SLOW: Duration = Duration::from_secs(15);

impl Formation {
    pub fn new(scenario: &Scenario, n: usize, soak: Option<SoakRun>) -> Self {
        Self {
            setpoints: scenario.file.mission.setpoints,
            leash: scenario.file.mission.tracking_leash_m,
            r_a: scenario.params.r_a,
            slots: (0..n).collect(),
            fresh_prefix: 0,
            start: Duration::ZERO,
            ready_since: None,
            last_commands: Vec::new(),
            soak: soak.map(|run| Legs {
                run,
                dwell: scenario.soak.dwell,
                ends: [scenario.goal, scenario.start_center],
                leg: 0,
                turn_at: None,
                slow_until: None,
            }),
        }
    }

    pub fn slots(&self) -> &[usize] {
        &self.slots
    }

    /// Every awaited vehicle of the formation has telemetry newer than the last step used.
    pub fn all_fresh(&mut self, vehicles: &[Vehicle]) -> bool {
        let ok = |k: usize| !vehicles[k].awaited || vehicles[k].has_new_telemetry();
        let rest = &self.slots[self.fresh_prefix..];
        self.fresh_prefix += rest.iter().take_while(|&&k| ok(k)).count();
        self.fresh_prefix == self.slots.len()
            && self.slots.iter().any(|&k| vehicles[k].has_new_telemetry())
    }

    /// The vehicles' `used` or `awaited`, or the slots, changed: [`Formation::all_fresh`]
    /// scans from the first slot again.
    fn rescan(&mut self) {
        self.fresh_prefix = 0;
    }
}

impl FlightCore {
    /// Starts the formation once every vehicle is ready: at once when their latest samples
    /// carry one time (vehicles on one clock, as the bundled SITL's), so the first step sees
    /// the whole formation at one instant; otherwise after at most two control periods
    /// (`forced`, from the timer).
    pub(super) fn maybe_start_formation(&mut self, forced: bool) {
        if self.phase != Phase::Startup || !self.vehicles.iter().all(|v| v.state == State::Ready) {
            return;
        }
        let now = self.now;
        let since = *self.formation.ready_since.get_or_insert(now);
        let first = self.vehicles[0].link.telemetry.map(|t| t.time_boot_ms);
        let aligned = first.is_some()
            && self
                .vehicles
                .iter()
                .all(|v| v.link.telemetry.map(|t| t.time_boot_ms) == first);
        if !aligned && !forced {
            self.timers
                .set_earliest(Timer::FormationStart, since + self.lim.dt * 2);
            return;
        }
        self.timers.clear(Timer::FormationStart);
        self.phase = Phase::Formation;
        self.formation.start = now;
        for v in &mut self.vehicles {
            v.state = State::Formation;
            v.u = Vec2::zeros();
            v.dir = proto::v2(1.0, 0.0);
            v.reference = v.position_at(now).unwrap_or(v.spec.origin);
            // The first step waits for a sample from every vehicle newer than these.
            v.used = v.link.telemetry.map(|t| t.serial);
        }
        self.formation.rescan();
        self.timers
            .set(Timer::Step, now + self.lim.dt.mul_f64(1.0 + STEP_GRACE));
        self.out.timing.set_checking(now, true);
        if let Some(l) = &self.formation.soak {
            self.timers
                .set(Timer::SoakEnd, now.saturating_add(l.run.duration));
        }
        self.out.event(Event::FormationStarted {
            vehicles: self.vehicles.len(),
        });
    }

    /// One control step from the latest telemetry of every slot.
    pub(super) fn formation_step(&mut self) {
        self.drop_silent_positions();
        if self.formation.slots.is_empty() || self.phase != Phase::Formation {
            return;
        }
        let now = self.now;
        let measured: Vec<UavState> = self
            .formation
            .slots
            .iter()
            .map(|&k| {
                let v = &self.vehicles[k];
                UavState {
                    p: v.position_at(now).unwrap_or(v.spec.origin),
                    v: v.u,
                    dir: v.dir,
                }
            })
            .collect();
        self.lost_as_obstacles();
        self.out.event(Event::Sample {
            step: self.stepper.step_index(),
            t: (now - self.formation.start).as_secs_f64(),
            vehicles: self.formation.slots.clone(),
            states: measured.clone(),
            commands: std::mem::take(&mut self.formation.last_commands),
        });
        let at_an_end = self.soak_turn();
        let end = if at_an_end {
            None
        } else {
            self.stepper.end(&measured)
        };
        match end {
            Some(StepEnd::Reached) if self.formation.soak.is_some() && self.leg_done() => return,
            Some(StepEnd::Reached) if self.formation.soak.is_some() => {}
            Some(StepEnd::Reached) => {
                let leader = self.formation.slots[leader_index(measured.len())];
                self.out.event(Event::LeaderAtGoal {
                    system_id: self.vehicles[leader].sys(),
                    step: self.stepper.step_index(),
                });
                self.finish(Outcome::Reached);
                return;
            }
            Some(StepEnd::StepLimit) => {
                self.out.event(Event::StepLimit {
                    steps: self.stepper.step_index(),
                });
                self.finish(Outcome::StepLimit);
                return;
            }
            None => {}
        }
        let mut states = match self.formation.setpoints {
            Setpoints::Velocity => measured,
            Setpoints::Reference => self.leashed_references(&measured),
        };
        // A reference set-point says where the vehicle should be now and how it moves on.
        let at: Vec<Vec2> = states.iter().map(|s| s.p).collect();
        let mut commands = Vec::with_capacity(states.len());
        self.stepper.advance(&mut states, &mut commands);
        for (slot, next) in states.iter().enumerate() {
            let k = self.formation.slots[slot];
            self.send_formation_setpoint(k, at[slot], next, commands[slot].u);
        }
        self.timers
            .set(Timer::Step, now + self.lim.dt.mul_f64(1.0 + STEP_GRACE));
        self.formation.last_commands = commands;
    }

    /// A soak at an end of the course: re-forming until its dwell is over, then the next leg
    /// begins. Whether the formation is (still) re-forming at an end.
    fn soak_turn(&mut self) -> bool {
        let now = self.now;
        let Some(l) = &mut self.formation.soak else {
            return false;
        };
        if l.slow_until.is_some_and(|t| now >= t) {
            l.slow_until = None;
            self.stepper.set_speed_cap(None);
        }
        match l.turn_at {
            Some(t) if now >= t => {
                l.turn_at = None;
                l.slow_until = Some(now + TURN_SLOW);
                let goal = l.ends[(l.leg % 2) as usize];
                let leg = l.leg;
                self.stepper.set_goal(goal);
                self.stepper.set_speed_cap(Some(TURN_SPEED));
                self.out.event(Event::LegStarted { leg, goal });
                false
            }
            Some(_) => true,
            None => false,
        }
    }

    /// The leader reached this leg's end; returns whether the soak is over (its laps flown).
    fn leg_done(&mut self) -> bool {
        let t = (self.now - self.formation.start).as_secs_f64();
        let Some(l) = &mut self.formation.soak else {
            return false;
        };
        self.out.event(Event::LegDone { leg: l.leg, t });
        l.leg += 1;
        if l.run.laps > 0 && l.leg >= 2 * l.run.laps {
            self.finish(Outcome::Completed);
            return true;
        }
        l.turn_at = Some(self.now + l.dwell);
        false
    }

    /// A vehicle still heard but without a position for the liveness timeout is no longer
    /// flown by us (it gets no set-points): it leaves the formation, and is sent to its hold
    /// mode if it is still in OFFBOARD/GUIDED.
    fn drop_silent_positions(&mut self) {
        let now = self.now;
        let timeout = self.lim.hb_timeout;
        let silent: Vec<usize> = self
            .formation
            .slots
            .iter()
            .copied()
            .filter(|&k| {
                self.vehicles[k]
                    .link
                    .telemetry
                    .is_none_or(|t| now.saturating_sub(t.sampled) > timeout)
            })
            .collect();
        for k in silent {
            if self.phase != Phase::Formation {
                return;
            }
            let why = format!("no position for {} s", timeout.as_secs_f64());
            self.vehicle_out(k, why);
        }
    }

    /// The reference formation, each reference held within the leash of its vehicle's
    /// measured position, so a vehicle that cannot follow holds its reference back.
    fn leashed_references(&self, measured: &[UavState]) -> Vec<UavState> {
        let leash = self.formation.leash;
        self.formation
            .slots
            .iter()
            .zip(measured)
            .map(|(&k, m)| {
                let v = &self.vehicles[k];
                let off = v.reference - m.p;
                let d = off.norm();
                let p = if d > leash {
                    m.p + off * (leash / d)
                } else {
                    v.reference
                };
                UavState {
                    p,
                    v: v.u,
                    dir: v.dir,
                }
            })
            .collect()
    }

    /// Vehicles out of the formation still fly (or fall) where they were: the others keep
    /// r_a from them as from a round obstacle.
    fn lost_as_obstacles(&mut self) {
        if self.formation.slots.len() == self.vehicles.len() {
            return;
        }
        let now = self.now;
        let mut in_slots = vec![false; self.vehicles.len()];
        for &k in &self.formation.slots {
            in_slots[k] = true;
        }
        let centers: Vec<Vec2> = self
            .vehicles
            .iter()
            .zip(&in_slots)
            .filter(|(_, s)| !**s)
            .filter_map(|(v, _)| v.position_at(now))
            .collect();
        self.stepper
            .set_moving_obstacles(&centers, self.formation.r_a);
    }

    /// Sends vehicle `k` its command if its telemetry is fresh; a stale vehicle gets nothing,
    /// so its autopilot's own failsafe acts. `at` is its reference now, `next` its state after
    /// the step, `u` the command.
    fn send_formation_setpoint(&mut self, k: usize, at: Vec2, next: &UavState, u: Vec2) {
        let now = self.now;
        let max_age = self.lim.max_age;
        let mode = self.formation.setpoints;
        let v = &mut self.vehicles[k];
        v.awaited = v.has_new_telemetry();
        v.used = v.link.telemetry.map(|t| t.serial);
        self.formation.rescan();
        if v.link.fresh_telemetry(now, max_age).is_none() {
            v.u = Vec2::zeros();
            return;
        }
        let yaw = self.lim.yaw.then(|| {
            geom::heading_of(u)
                .unwrap_or_else(|| proto::controller::heading_along(self.vehicles[k].dir))
        });
        let (v, mut cx) = self.split_vehicle(k);
        match mode {
            Setpoints::Velocity => {
                let vz = v.altitude_hold(cx.lim);
                v.send_setpoint(&mut cx, u, vz, yaw, true);
            }
            Setpoints::Reference => {
                v.send_target(&mut cx, at, u, yaw);
                v.reference = next.p;
            }
        }
        v.u = next.v;
        v.dir = next.dir;
    }

    /// Vehicle `i` leaves the formation; the policy decides what the others do.
    pub(super) fn vehicle_out(&mut self, i: usize, why: String) {
        if matches!(self.vehicles[i].state, State::Out | State::Done) {
            return;
        }
        let sys = self.vehicles[i].sys();
        self.out.event(Event::Left {
            system_id: sys,
            why: why.clone(),
        });
        // Still ours (armed in OFFBOARD/GUIDED, heard lately): stop it in its hold mode rather
        // than leave it flying its last set-point.
        let v = &self.vehicles[i];
        if v.link.mode == Some(Mode::Offboard)
            && v.link.armed
            && v.link.alive(self.now, self.lim.hb_timeout)
        {
            let (v, mut cx) = self.split_vehicle(i);
            ending::hold(v, &mut cx, false);
        } else {
            self.vehicles[i].state = State::Out;
        }
        if self.phase != Phase::Formation {
            return;
        }
        // The last commands stay beside the slots that remain.
        if let Some(slot) = self.formation.slots.iter().position(|&k| k == i) {
            self.formation.slots.remove(slot);
            if slot < self.formation.last_commands.len() {
                self.formation.last_commands.remove(slot);
            }
        }
        self.formation.rescan();
        let n = self.formation.slots.len();
        match self.lim.on_lost {
            OnVehicleLost::Reform if n >= 2 => {
                let leader = self.vehicles[self.formation.slots[leader_index(n)]].sys();
                // Followers keep their last command; the new V is anchored on the new leader.
                self.out.event(Event::Reformed {
                    vehicles: n,
                    leader,
                });
            }
            OnVehicleLost::Reform => self.finish(Outcome::VehicleLost(format!(
                "system {sys} {why}; fewer than 2 vehicles left"
            ))),
            OnVehicleLost::HoldAll => self.finish(Outcome::VehicleLost(format!(
                "system {sys} {why}; all vehicles hold"
            ))),
            OnVehicleLost::LandAll => {
                self.lim.land = true;
                self.finish(Outcome::VehicleLost(format!(
                    "system {sys} {why}; all vehicles land"
                )));
            }
        }
    }
}
