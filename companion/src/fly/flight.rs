//! The flight core: every decision of a flight, as one state machine with no IO and no clock.
//!
//! In the style of quinn-proto's `Connection` and str0m's `Rtc`: a driver hands in datagrams
//! with their receive time ([`FlightCore::handle_datagram`]) and wakes it at its deadline
//! ([`FlightCore::handle_timeout`]); [`FlightCore::poll_output`] hands out datagrams to send,
//! typed events and the next deadline. Routing by system id, pinned peers, sequence numbers,
//! frame parsing and the .tlog record are all inside, so a flight in memory against the pure
//! simulated fleet is the same flight as one over UDP.

use super::ending;
use super::event::{Event, Outcome};
use super::formation::Formation;
pub use super::options::{CoreOptions, Phase, SoakRun};
use super::outbox::{Outbox, Output, SIGNING_LINK_ID, TlogBuffer};
use super::routing::{DuplicateSystem, Route, RouteStats, Routing};
use super::spec::{HEARTBEAT_PERIOD, Limits, VehicleSpec};
use super::startup;
use super::vehicle::{Cx, Fail, State, Timer, Vehicle};
use crate::stepper::Stepper;
use crate::timing::{SourceKey, Timing, TimingConfig, WindowReport};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use proto::autopilot::{Mode, gcs_heartbeat};
use proto::endpoint::Endpoint;
use proto::link::{LinkEvent, VehicleLink};
use proto::scenario::Scenario;
use proto::signing::{Signing, SigningStats, Stamp, Verdict};
use proto::timers::Timers;
use proto::wire::{self, Frame, WireStats};
use std::net::SocketAddr;
use std::time::Duration;

pub struct FlightCore {
    pub(super) lim: Limits,
    pub(super) vehicles: Vec<Vehicle>,
    pub(super) out: Outbox,
    pub(super) timers: Timers<Timer>,
    pub(super) phase: Phase,
    pub(super) formation: Formation,
    pub(super) stepper: Stepper,
    pub(super) outcome: Option<Outcome>,
    pub(super) now: Duration,
    wire: WireStats,
    frames: Vec<(MavHeader, Option<MavMessage>, u32)>,
    link_events: Vec<LinkEvent>,
}

impl FlightCore {
    pub fn new(
        scenario: &Scenario,
        vehicles: Vec<VehicleSpec>,
        opts: CoreOptions,
    ) -> Result<Self, DuplicateSystem> {
        let mut lim = Limits::new(&scenario.file.mission, scenario.run.dt, opts.land);
        lim.quiet_streams = opts.quiet_streams;
        let routing = Routing::new(
            vehicles.iter().map(|v| (v.system_id, v.endpoint)),
            lim.hb_timeout,
        )?;
        let n = vehicles.len();
        let mut cfg = TimingConfig::from_soak(&scenario.soak, scenario.run.dt);
        // The vehicles' own streams, with room for a few other components each.
        cfg.max_streams = 32 * n + 64;
        let mut timing = Timing::new(cfg);
        for v in &vehicles {
            timing.add_vehicle(v.system_id);
        }
        let mut timers = Timers::new();
        timers.set(Timer::GcsHeartbeat, Duration::ZERO);
        timers.set(Timer::Connect, lim.connect);
        timers.set(Timer::Window, timing.deadline());
        Ok(Self {
            out: Outbox::new(
                routing,
                timing,
                opts.tlog.then(|| TlogBuffer::new(opts.epoch_us)),
                opts.signing_key
                    .map(|k| Signing::new(k, SIGNING_LINK_ID, Stamp::of_unix_us(opts.epoch_us))),
            ),
            vehicles: vehicles.into_iter().map(Vehicle::new).collect(),
            formation: Formation::new(scenario, n, opts.soak),
            stepper: Stepper::for_flight(scenario),
            lim,
            timers,
            phase: Phase::Startup,
            outcome: None,
            now: Duration::ZERO,
            wire: WireStats::default(),
            frames: Vec::new(),
            link_events: Vec::new(),
        })
    }

    /// One per link: the driver binds a socket for each (`udpin`: the address; `udpout`: an
    /// ephemeral port) and passes the link's index with every datagram.
    pub fn endpoints(&self) -> &[Endpoint] {
        self.out.routing.endpoints()
    }

    pub fn link_of(&self, vehicle: usize) -> usize {
        self.out.routing.link_of(vehicle)
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn len(&self) -> usize {
        self.vehicles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.vehicles.is_empty()
    }

    pub fn spec(&self, i: usize) -> &VehicleSpec {
        &self.vehicles[i].spec
    }

    pub fn link(&self, i: usize) -> &VehicleLink {
        &self.vehicles[i].link
    }

    /// Control steps flown so far.
    pub fn step_index(&self) -> u64 {
        self.stepper.step_index()
    }

    pub fn wire_stats(&self) -> WireStats {
        self.wire
    }

    /// Frames accepted and refused by signature; `None` when the flight is not signed.
    pub fn signing_stats(&self) -> Option<SigningStats> {
        self.out.signing.as_ref().map(|s| s.verifier.stats)
    }

    pub fn route_stats(&self) -> RouteStats {
        self.out.routing.stats
    }

    /// The latest time the core was handed.
    pub fn now(&self) -> Duration {
        self.now
    }

    /// The flight's message timing so far.
    pub fn timing(&self) -> &Timing {
        &self.out.timing
    }

    /// Closes the open timing window at the core's time: the last, partial one at the end of
    /// a run.
    pub fn close_window(&mut self) -> WindowReport {
        self.out.timing.close_window(self.now)
    }

    /// The wall time from the telemetry that completed a step to vehicle `i`'s set-point
    /// leaving (the driver measures it; the core has no wall clock).
    pub fn record_latency(&mut self, i: usize, us: u64) {
        self.out.timing.latency(i, us);
    }

    /// The .tlog bytes recorded since the last call, for the driver to append to its file.
    pub fn tlog_bytes(&mut self) -> Option<&mut Vec<u8>> {
        self.out.tlog.as_mut().map(|t| &mut t.bytes)
    }

    pub fn tlog_frames(&self) -> u64 {
        self.out.tlog.as_ref().map_or(0, |t| t.frames)
    }

    /// Formation-frame position of the current leader as last reported.
    pub fn leader_position(&self) -> Option<proto::Vec2> {
        let slots = self.formation.slots();
        if slots.is_empty() {
            return None;
        }
        self.vehicles[slots[proto::vshape::leader_index(slots.len())]].position()
    }

    /// Whether `poll_output` has more than the next deadline to hand out: a driver with more
    /// datagrams queued takes them in only while this is false, so what a datagram caused is
    /// never held back behind the next ones.
    pub fn has_output(&self) -> bool {
        !self.out.queue.is_empty()
    }

    pub fn poll_output(&mut self) -> Output {
        if let Some(o) = self.out.queue.pop_front() {
            return o;
        }
        Output::Timeout(self.timers.next_deadline().unwrap_or(Duration::MAX))
    }

    fn advance_clock(&mut self, now: Duration) -> Duration {
        self.now = self.now.max(now);
        self.now
    }

    /// Takes in one datagram received on `link` from `from` at `now` (its receive time: a
    /// busy driver must not make a live vehicle look silent).
    pub fn handle_datagram(&mut self, now: Duration, link: usize, from: SocketAddr, bytes: &[u8]) {
        let now = self.advance_clock(now);
        let mut frames = std::mem::take(&mut self.frames);
        let tlog = &mut self.out.tlog;
        let signing = &mut self.out.signing;
        wire::parse_frames(bytes, &mut self.wire, |f| {
            let (h, m, id, raw) = match f {
                Frame::Message(h, m, raw) => {
                    let id = mavlink::Message::message_id(&m);
                    (h, Some(m), id, raw)
                }
                Frame::Unknown(h, id, raw) => (h, None, id, raw),
            };
            if let Some(t) = tlog.as_mut() {
                t.record(now, raw);
            }
            if signing
                .as_mut()
                .is_some_and(|s| s.check(now, raw) != Verdict::Accepted)
            {
                return;
            }
            frames.push((h, m, id));
        });
        for (h, m, id) in frames.drain(..) {
            let Ok(sys) = u8::try_from(h.system_id) else {
                self.out.routing.stats.unknown_system += 1;
                continue;
            };
            let i = match self.out.routing.route(now, link, from, sys) {
                Route::Vehicle(i) => i,
                Route::Repinned { vehicle, from: old } => {
                    self.out.event(Event::Repinned {
                        system_id: sys,
                        from: old,
                        to: from,
                    });
                    vehicle
                }
                Route::UnknownSystem | Route::Foreign => continue,
            };
            let key = SourceKey {
                link,
                system_id: sys,
                component_id: h.component_id,
            };
            self.out.timing.heard(now, key, h.sequence, id);
            match m {
                Some(m) => self.on_message(i, &h, &m),
                None => self.vehicles[i].link.handle_unknown(now, &h),
            }
            if self.vehicles[i].link.last_heard.is_some() {
                self.timers
                    .set_earliest(Timer::Liveness(i), now + self.lim.hb_timeout);
            }
        }
        self.frames = frames;
    }

    /// Runs every timer due at `now`.
    pub fn handle_timeout(&mut self, now: Duration) {
        let now = self.advance_clock(now);
        while let Some(t) = self.timers.pop_expired(now) {
            self.on_timer(t);
        }
    }

    /// Stop now: zero velocity to every vehicle we control, then hold mode (Ctrl-C).
    pub fn interrupt(&mut self, now: Duration) {
        self.advance_clock(now);
        if matches!(self.phase, Phase::Ending | Phase::Finished) {
            return;
        }
        self.out.event(Event::Interrupted);
        self.finish(Outcome::Interrupted);
    }

    /// The context for vehicle `i`'s handlers (split borrows of the core's fields).
    pub(super) fn split_vehicle(&mut self, i: usize) -> (&mut Vehicle, Cx<'_>) {
        (
            &mut self.vehicles[i],
            Cx {
                now: self.now,
                i,
                lim: &self.lim,
                out: &mut self.out,
                timers: &mut self.timers,
            },
        )
    }

    fn on_message(&mut self, i: usize, h: &MavHeader, m: &MavMessage) {
        let mut events = std::mem::take(&mut self.link_events);
        events.clear();
        let now = self.now;
        self.vehicles[i].link.handle(now, h, m, &mut events);
        if matches!(m, MavMessage::HEARTBEAT(_)) && self.vehicles[i].link.is_ours(h) {
            let (v, mut cx) = self.split_vehicle(i);
            startup::on_heartbeat(v, &mut cx);
        }
        for e in events.drain(..) {
            self.on_link_event(i, e);
        }
        self.link_events = events;
        self.rearm_command(i);
    }

    /// The resend timer follows the link's command in flight (an IN_PROGRESS answer moves it).
    fn rearm_command(&mut self, i: usize) {
        match self.vehicles[i].link.next_deadline() {
            Some(d) => self.timers.set(Timer::Command(i), d),
            None => self.timers.clear(Timer::Command(i)),
        }
    }

    fn on_link_event(&mut self, i: usize, e: LinkEvent) {
        let sys = self.vehicles[i].sys();
        let land = self.landing();
        match e {
            LinkEvent::FirstHeartbeat(flavour) => self.out.event(Event::Heard {
                system_id: sys,
                flavour,
            }),
            LinkEvent::ModeChanged(m) => {
                let name = self.vehicles[i].mode_name();
                self.out.event(Event::ModeChanged {
                    system_id: sys,
                    mode: name.clone(),
                });
                if self.vehicles[i].state.controlled() && m != Some(Mode::Offboard) {
                    let f = self.vehicles[i].flavour();
                    let why = format!("left {} (now {name})", Mode::Offboard.name(f));
                    self.lost_control(i, why);
                }
                let (v, mut cx) = self.split_vehicle(i);
                ending::on_mode(v, &mut cx, land);
            }
            LinkEvent::ArmedChanged(armed) => {
                self.out.event(Event::ArmedChanged {
                    system_id: sys,
                    armed,
                });
                if armed {
                    let (v, mut cx) = self.split_vehicle(i);
                    startup::on_armed(v, &mut cx);
                } else if self.vehicles[i].state.controlled() {
                    self.lost_control(i, "disarmed".into());
                } else {
                    let (v, mut cx) = self.split_vehicle(i);
                    ending::check_landed(v, &mut cx);
                }
            }
            LinkEvent::StatusText(text) => self.out.event(Event::StatusText {
                system_id: sys,
                text,
            }),
            LinkEvent::Telemetry => self.on_telemetry(i),
            LinkEvent::CommandDone(cmd, outcome) => {
                let (v, mut cx) = self.split_vehicle(i);
                let r = match v.state {
                    State::Hold { .. } | State::Land => {
                        ending::on_command_done(v, &mut cx, cmd, outcome, land);
                        Ok(())
                    }
                    State::Connect(_) | State::Px4(_) | State::ArduPilot(_) | State::Ready => {
                        startup::on_command_done(v, &mut cx, cmd, outcome)
                    }
                    // An answer, or its absence, from a vehicle we are done with: a vehicle
                    // sent to hold as it fell silent and then lost is no start-up failure.
                    State::Formation | State::Out | State::Done => {
                        tracing::debug!(system = sys, ?cmd, ?outcome, "late command outcome");
                        Ok(())
                    }
                };
                self.check(r);
            }
        }
        self.check_end();
    }

    fn on_telemetry(&mut self, i: usize) {
        match self.vehicles[i].state {
            State::Formation => {
                if self.phase == Phase::Formation && self.formation.all_fresh(&self.vehicles) {
                    self.formation_step();
                }
            }
            // Ending: keep answering with zero velocity until the hold or the landing is
            // confirmed. The hold modes ignore it; a lock-stepped SITL need not wait for us.
            State::Hold { .. } | State::Land => {
                let (v, mut cx) = self.split_vehicle(i);
                v.send_hold(&mut cx, 0.0);
            }
            _ => {
                let (v, mut cx) = self.split_vehicle(i);
                let r = startup::on_telemetry(v, &mut cx);
                self.check(r);
                self.maybe_start_formation(false);
            }
        }
    }

    /// A start-up step failed: the whole flight fails.
    fn check(&mut self, r: Result<(), Fail>) {
        if let Err(why) = r {
            self.fail(why);
        }
    }

    pub(super) fn fail(&mut self, why: String) {
        if matches!(self.phase, Phase::Ending | Phase::Finished) {
            return;
        }
        self.out.event(Event::Failed(why.clone()));
        self.finish(Outcome::Failed(why));
    }

    /// A controlled vehicle left our control (failsafe, pilot, disarm) or went silent.
    fn lost_control(&mut self, i: usize, why: String) {
        if self.phase == Phase::Formation && self.vehicles[i].state == State::Formation {
            self.vehicle_out(i, why);
        } else if self.phase == Phase::Startup {
            let sys = self.vehicles[i].sys();
            self.fail(format!("system {sys} {why} before the formation started"));
        }
    }

    fn on_timer(&mut self, t: Timer) {
        let now = self.now;
        match t {
            Timer::GcsHeartbeat => {
                if self.phase == Phase::Finished {
                    return;
                }
                let hb = gcs_heartbeat();
                let to = (0..self.vehicles.len()).filter(|&i| self.vehicles[i].state != State::Out);
                let to: Vec<usize> = to.collect();
                self.out.send_once_per_destination(now, to, &hb);
                self.timers.set(Timer::GcsHeartbeat, now + HEARTBEAT_PERIOD);
            }
            Timer::Connect => self.connect_deadline(),
            Timer::FormationStart => self.maybe_start_formation(true),
            Timer::Step => {
                if self.phase == Phase::Formation {
                    self.formation_step();
                }
            }
            Timer::End => self.end_deadline(),
            Timer::Command(i) => {
                let mut events = std::mem::take(&mut self.link_events);
                events.clear();
                if let Some(msg) = self.vehicles[i].link.poll_command(now, &mut events) {
                    self.out.send(now, i, &msg, false);
                }
                self.rearm_command(i);
                for e in events.drain(..) {
                    self.on_link_event(i, e);
                }
                self.link_events = events;
            }
            Timer::Phase(i) | Timer::Retry(i) => {
                let (v, mut cx) = self.split_vehicle(i);
                let r = startup::on_timer(v, &mut cx, t);
                self.check(r);
                self.maybe_start_formation(false);
            }
            Timer::Liveness(i) => self.liveness(i),
            Timer::Window => {
                let w = self.out.timing.close_window(now);
                self.out.event(Event::Window(Box::new(w)));
                self.timers.set(Timer::Window, self.out.timing.deadline());
            }
            Timer::SoakEnd => {
                if self.phase == Phase::Formation {
                    self.finish(Outcome::Completed);
                }
            }
        }
    }

    /// A vehicle not heard for the liveness timeout is lost.
    fn liveness(&mut self, i: usize) {
        let now = self.now;
        let v = &self.vehicles[i];
        if v.link.alive(now, self.lim.hb_timeout) {
            if let Some(t) = v.link.last_heard {
                self.timers.set(
                    Timer::Liveness(i),
                    t + self.lim.hb_timeout + Duration::from_nanos(1),
                );
            }
            return;
        }
        let why = format!(
            "lost (nothing heard for {} s)",
            self.lim.hb_timeout.as_secs_f64()
        );
        match v.state {
            State::Hold { .. } | State::Land => {
                self.out.event(Event::EndCommandFailed {
                    system_id: v.sys(),
                    what: why,
                });
                self.vehicles[i].state = State::Done;
                self.check_end();
            }
            s if s.controlled() => self.lost_control(i, why),
            _ => {}
        }
    }

    /// Whether vehicles land at the end of this flight.
    fn landing(&self) -> bool {
        self.lim.land
            && matches!(
                self.outcome,
                Some(Outcome::Reached | Outcome::VehicleLost(_))
            )
    }

    /// The flight is over: every vehicle is sent to its hold mode.
    pub(super) fn finish(&mut self, outcome: Outcome) {
        if self.outcome.is_none() {
            self.outcome = Some(outcome);
        }
        if matches!(self.phase, Phase::Ending | Phase::Finished) {
            return;
        }
        self.phase = Phase::Ending;
        self.out.timing.set_checking(self.now, false);
        self.timers.clear(Timer::Step);
        self.timers.clear(Timer::SoakEnd);
        self.timers.clear(Timer::FormationStart);
        self.timers.set(Timer::End, self.now + self.lim.end);
        let land = self.landing();
        for i in 0..self.vehicles.len() {
            for t in [Timer::Phase(i), Timer::Retry(i)] {
                self.timers.clear(t);
            }
            let (v, mut cx) = self.split_vehicle(i);
            ending::begin_hold(v, &mut cx, land);
        }
        self.check_end();
    }

    /// Finished once every vehicle confirmed its final mode.
    fn check_end(&mut self) {
        if self.phase == Phase::Ending
            && self
                .vehicles
                .iter()
                .all(|v| matches!(v.state, State::Done | State::Out))
        {
            self.finished();
        }
    }

    fn end_deadline(&mut self) {
        if self.phase != Phase::Ending {
            return;
        }
        let unconfirmed: Vec<u8> = self
            .vehicles
            .iter()
            .filter(|v| !matches!(v.state, State::Done | State::Out))
            .map(|v| v.sys())
            .collect();
        if !unconfirmed.is_empty() {
            self.out.event(Event::Unconfirmed {
                system_ids: unconfirmed,
            });
        }
        self.finished();
    }

    fn finished(&mut self) {
        self.phase = Phase::Finished;
        self.timers = Timers::new();
        let outcome = self
            .outcome
            .clone()
            .unwrap_or(Outcome::Failed("ended without outcome".into()));
        self.out.event(Event::Finished(outcome));
    }
}
