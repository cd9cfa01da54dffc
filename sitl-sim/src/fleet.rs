//! All vehicles of a run, their links, collision detection and the lock-step gate. Pure:
//! the driver hands in datagrams and sim times and takes datagrams out.

use crate::faults::{FaultPipe, FaultSpec, FaultStats};
use crate::monitor::Monitor;
pub use crate::monitor::{CollisionEvent, CollisionKind};
use crate::unknown::{COMMAND_ACK_ID, unknown_commands};
use crate::vehicle::{Vehicle, VehicleConfig, VehicleStats};
use crate::wire::{self, Frame, WireStats};
use mavlink::dialects::ardupilotmega::{MavMessage, MavResult};
use mavlink::{MavHeader, Message};
use proto::autopilot::{AUTOPILOT_COMPONENT, NETWORK_SIZE, answers};
use proto::signing::{Key, Signing, SigningStats, Stamp, Verdict};
use proto::{Vec2, World};
use std::collections::VecDeque;
use std::time::Duration;

/// How often the fleet looks for collisions (sim time).
pub const COLLISION_PERIOD: Duration = Duration::from_millis(10);
/// Lock-step: consecutive unanswered telemetry samples after which a vehicle's client counts
/// as silent and the vehicle stops holding the clock, until the client echoes again.
const OPT_OUT_AFTER_TIMEOUTS: u32 = 3;
/// The link id of the vehicles' signatures (each vehicle is its own system).
const SIGNING_LINK_ID: u8 = 0;

/// Where a datagram came in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    /// On vehicle `i`'s own port: frames for other system ids are ignored.
    Vehicle(usize),
    /// On network `k`'s shared port: frames go to the vehicle of that network their target
    /// system names; frames without a target (heartbeats) go to every vehicle of it.
    Shared(usize),
}

/// The vehicles (by index) of network `k` in a fleet of `n`.
fn network_members(k: usize, n: usize) -> std::ops::Range<usize> {
    (k * NETWORK_SIZE).min(n)..((k + 1) * NETWORK_SIZE).min(n)
}

/// The vehicle of network `k` with system id `sys`, if any.
fn network_vehicle(k: usize, n: usize, sys: u8) -> Option<usize> {
    let i = (k * NETWORK_SIZE + usize::from(sys)).checked_sub(1)?;
    (sys >= 1 && network_members(k, n).contains(&i)).then_some(i)
}

/// Per-vehicle counters.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct VehicleSummary {
    pub index: usize,
    pub system_id: u8,
    pub dead: bool,
    pub final_position_formation: [f64; 3],
    pub vehicle: VehicleStats,
    pub wire: WireStats,
    pub inbound_faults: FaultStats,
    pub outbound_faults: FaultStats,
    pub lockstep_timeouts: u64,
    /// Frames whose target system was another vehicle (ignored).
    pub frames_for_others: u64,
    /// Frames accepted and refused by signature, when the run has a key.
    pub signing: Option<SigningStats>,
}

/// What a run leaves behind: written as JSON by the binary, returned by `SimHandle::stop`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Summary {
    pub sim_time_s: f64,
    pub collisions: Vec<CollisionEvent>,
    pub collision_count: usize,
    /// Smallest 3D distance between two vehicles over the run (m).
    pub min_pair_distance_m: f64,
    /// Smallest obstacle clearance of any vehicle over the run (m; negative means inside).
    pub min_obstacle_clearance_m: f64,
    pub r_a: f64,
    pub lockstep_steps: u64,
    pub lockstep_timeouts: u64,
    /// Datagrams on the shared port whose frames named no vehicle of this run.
    pub unroutable: u64,
    pub vehicles: Vec<VehicleSummary>,
}

#[derive(Debug)]
struct LockState {
    /// time_boot_ms of the last LOCAL_POSITION_NED that left (after faults).
    last_telemetry_ms: Option<u32>,
    /// time_boot_ms carried by the last set-point that arrived on the wire (before faults).
    last_echo_ms: Option<u32>,
    /// The client echoes: it takes part in lock-step even outside OFFBOARD/GUIDED.
    opted_in: bool,
    /// The client left several samples unanswered in a row; not waited for until it echoes.
    silent: bool,
    consecutive_timeouts: u32,
    timeouts: u64,
}

#[derive(Debug)]
struct Member {
    v: Vehicle,
    origin: Vec2,
    inbound: FaultPipe<(MavHeader, MavMessage)>,
    outbound: FaultPipe<(Option<u32>, Vec<u8>)>,
    die_at: Option<Duration>,
    dead: bool,
    seq: u8,
    wire: WireStats,
    lock: LockState,
    frames_for_others: u64,
    /// The autopilot's signing: it signs what it sends and accepts only signed frames.
    signing: Option<Signing>,
}

impl Member {
    /// One frame from this vehicle, signed when it has a key.
    fn frame(&mut self, now: Duration, msg: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: u32::from(self.v.config().system_id),
            component_id: AUTOPILOT_COMPONENT,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        match &mut self.signing {
            Some(s) => s.frame(now, header, msg),
            None => wire::frame(header, msg),
        }
    }

    /// Whether the frame `raw` heard at `now` may be acted on.
    fn admits(&mut self, now: Duration, raw: &[u8]) -> bool {
        self.signing
            .as_mut()
            .is_none_or(|s| s.check(now, raw) == Verdict::Accepted)
    }
}

/// The whole simulated fleet.
#[derive(Debug)]
pub struct Fleet {
    members: Vec<Member>,
    world: World,
    r_a: f64,
    now: Duration,
    next_check: Duration,
    monitor: Monitor,
    out: VecDeque<(usize, Vec<u8>)>,
    lockstep_steps: u64,
    /// Scratch of `on_datagram`: which vehicles a datagram reached.
    hit: Vec<bool>,
    /// Scratch of the collision checks: every vehicle's formation-frame position.
    positions: Vec<[f64; 3]>,
    /// Turn-taking lock-step: turns that went on without datagrams the client sent.
    turn_timeouts: u64,
    unroutable: u64,
}

/// What makes a fleet: one entry per vehicle.
#[derive(Clone, Debug)]
pub struct FleetConfig {
    pub vehicles: Vec<VehicleConfig>,
    /// Each vehicle's local origin (spawn point) in the formation frame.
    pub origins: Vec<Vec2>,
    pub faults: Vec<FaultSpec>,
    pub world: World,
    pub r_a: f64,
    pub seed: u64,
    /// MAVLink 2 signing key of every vehicle.
    pub signing_key: Option<Key>,
    /// Unix time (us) at sim time zero: the vehicles' signing clock.
    pub epoch_us: u64,
}

impl Fleet {
    pub fn new(cfg: FleetConfig) -> Self {
        assert_eq!(cfg.vehicles.len(), cfg.origins.len());
        assert_eq!(cfg.vehicles.len(), cfg.faults.len());
        let members = cfg
            .vehicles
            .into_iter()
            .zip(cfg.origins)
            .zip(cfg.faults)
            .enumerate()
            .map(|(i, ((vc, origin), f))| Member {
                v: Vehicle::new(vc),
                origin,
                inbound: FaultPipe::new(f.clone(), cfg.seed, 2 * i as u64),
                outbound: FaultPipe::new(f.clone(), cfg.seed, 2 * i as u64 + 1),
                die_at: f.die_at,
                dead: false,
                seq: 0,
                wire: WireStats::default(),
                lock: LockState {
                    last_telemetry_ms: None,
                    last_echo_ms: None,
                    opted_in: false,
                    silent: false,
                    consecutive_timeouts: 0,
                    timeouts: 0,
                },
                frames_for_others: 0,
                signing: cfg
                    .signing_key
                    .clone()
                    .map(|k| Signing::new(k, SIGNING_LINK_ID, Stamp::of_unix_us(cfg.epoch_us))),
            })
            .collect();
        Self {
            members,
            world: cfg.world,
            r_a: cfg.r_a,
            now: Duration::ZERO,
            next_check: Duration::ZERO,
            monitor: Monitor::new(),
            out: VecDeque::new(),
            lockstep_steps: 0,
            hit: Vec::new(),
            positions: Vec::new(),
            turn_timeouts: 0,
            unroutable: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.members.len()
    }

    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    pub fn now(&self) -> Duration {
        self.now
    }

    pub fn vehicle(&self, i: usize) -> &Vehicle {
        &self.members[i].v
    }

    pub fn is_dead(&self, i: usize) -> bool {
        self.members[i].dead
    }

    /// Position of vehicle `i` in the formation frame: (x, y, height).
    pub fn formation_position(&self, i: usize) -> [f64; 3] {
        let m = &self.members[i];
        let s = m.v.snapshot();
        let (p, h) = proto::frame::ned_to_formation(s.pos_ned, m.origin);
        [p.x, p.y, h]
    }

    /// Kills vehicle `i` now: all its traffic stops.
    pub fn kill(&mut self, i: usize) {
        let now = self.now;
        if let Some(m) = self.members.get_mut(i) {
            m.die_at = Some(m.die_at.map_or(now, |d| d.min(now)));
        }
        self.apply_deaths();
    }

    /// Replaces the link faults of vehicle `i` (or all when `None`).
    pub fn set_faults(&mut self, i: Option<usize>, spec: FaultSpec) {
        for (k, m) in self.members.iter_mut().enumerate() {
            if i.is_none_or(|i| i == k) {
                m.inbound.set_spec(spec.clone());
                m.outbound.set_spec(spec.clone());
                if spec.die_at.is_some() {
                    m.die_at = spec.die_at;
                }
            }
        }
    }

    fn apply_deaths(&mut self) {
        for (i, m) in self.members.iter_mut().enumerate() {
            if !m.dead && m.die_at.is_some_and(|d| d <= self.now) {
                m.dead = true;
                m.inbound.clear();
                m.outbound.clear();
                m.v.power_off(self.now);
                tracing::warn!(
                    vehicle = i,
                    t = self.now.as_secs_f64(),
                    "vehicle died: all traffic stops"
                );
            }
        }
    }

    /// A datagram arrived at sim time `now` (which must not be before the last `advance`).
    /// `routed(i)` is called for each vehicle that got at least one good frame, so the
    /// driver can answer the address that talks to it.
    pub fn on_datagram(&mut self, route: Route, bytes: &[u8], mut routed: impl FnMut(usize)) {
        let now = self.now;
        let n = self.members.len();
        let mut stats = WireStats::default();
        let mut hit = std::mem::take(&mut self.hit);
        hit.clear();
        hit.resize(n, false);
        let members = &mut self.members;
        let mut unroutable = 0u64;
        wire::parse_frames(bytes, &mut stats, |f| {
            let Frame::Message(h, msg, raw) = f else {
                return;
            };
            let target = msg.target_system_id();
            // Every destination set is a range of vehicles: no allocation per frame.
            let dests = match (route, target) {
                (Route::Vehicle(i), _) => i..i + 1,
                (Route::Shared(k), Some(0) | None) => network_members(k, n),
                (Route::Shared(k), Some(t)) => match network_vehicle(k, n, t) {
                    Some(i) => i..i + 1,
                    None => {
                        unroutable += 1;
                        0..0
                    }
                },
            };
            for i in dests {
                let m = &mut members[i];
                if m.dead || !m.admits(now, raw) {
                    continue;
                }
                if let Some(t) = target
                    && t != 0
                    && t != m.v.config().system_id
                {
                    m.frames_for_others += 1;
                    continue;
                }
                if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) = &msg
                    && sp.target_system == m.v.config().system_id
                {
                    // The lock-step gate looks at the wire, before link faults: a lost
                    // answer must not stall the clock (docs/sitl.md).
                    m.lock.last_echo_ms = Some(
                        m.lock
                            .last_echo_ms
                            .map_or(sp.time_boot_ms, |e| e.max(sp.time_boot_ms)),
                    );
                    m.lock.opted_in = true;
                    m.lock.silent = false;
                    m.lock.consecutive_timeouts = 0;
                }
                hit[i] = true;
                m.inbound.push(now, (h, msg.clone()));
            }
        });
        self.unroutable += unroutable;
        if stats.undecodable > 0 {
            self.answer_unknown_commands(route, bytes);
        }
        match route {
            Route::Vehicle(i) => self.members[i].wire.add(&stats),
            // Errors on a shared port are booked on the network's first vehicle.
            Route::Shared(k) => {
                let first = network_members(k, n).start.min(n - 1);
                self.members[first].wire.add(&stats)
            }
        }
        for (i, h) in hit.iter().enumerate() {
            if *h {
                routed(i);
            }
        }
        self.hit = hit;
    }

    /// COMMAND_LONG frames whose command id the dialect does not know are dropped by the
    /// decoder, yet the real autopilots answer them UNSUPPORTED. The ACK is built by hand
    /// because the generated types cannot hold an unknown command either.
    fn answer_unknown_commands(&mut self, route: Route, bytes: &[u8]) {
        let now = self.now;
        for (sys, comp, command, frame) in unknown_commands(bytes) {
            let target = match route {
                Route::Vehicle(i) => Some(i),
                Route::Shared(k) => network_vehicle(k, self.members.len(), sys),
            };
            let Some(i) = target else { continue };
            let m = &mut self.members[i];
            let me = m.v.config().system_id;
            if m.dead
                || !(sys == me || sys == 0)
                || !(comp == AUTOPILOT_COMPONENT || comp == 0)
                || !m.admits(now, &bytes[frame])
            {
                continue;
            }
            m.v.count_unsupported_command();
            tracing::debug!(vehicle = i, command, "unknown command id: UNSUPPORTED");
            let mut f = vec![0xFD, 3, 0, 0, m.seq, me, AUTOPILOT_COMPONENT];
            m.seq = m.seq.wrapping_add(1);
            let id = COMMAND_ACK_ID.to_le_bytes();
            f.extend_from_slice(&id[..3]);
            f.extend_from_slice(&command.to_le_bytes());
            f.push(MavResult::MAV_RESULT_UNSUPPORTED as u8);
            let crc = proto::wire::crc(&f[1..], MavMessage::extra_crc(COMMAND_ACK_ID));
            f.extend_from_slice(&crc.to_le_bytes());
            if let Some(s) = &mut m.signing {
                let stamp = s.epoch.after(now);
                f = s
                    .signer
                    .sign_frame(stamp, &f)
                    .expect("a whole COMMAND_ACK frame");
            }
            m.outbound.push(now, (None, f));
        }
    }

    /// Advances the fleet to sim time `now`: collision checks, deliveries, vehicle ticks.
    pub fn advance(&mut self, now: Duration) {
        debug_assert!(now >= self.now);
        self.now = now.max(self.now);
        self.apply_deaths();
        while self.next_check <= self.now {
            let t = self.next_check;
            // Dead vehicles keep their physics: they fall, and can still be hit.
            for m in self.members.iter_mut() {
                m.v.advance_physics(t);
            }
            let mut pos = std::mem::take(&mut self.positions);
            pos.clear();
            pos.extend((0..self.members.len()).map(|i| self.formation_position(i)));
            self.monitor.check(t, &pos, &self.world, self.r_a);
            self.positions = pos;
            self.next_check += COLLISION_PERIOD;
        }
        let now = self.now;
        for (i, m) in self.members.iter_mut().enumerate() {
            if m.dead {
                continue;
            }
            while let Some((h, msg)) = m.inbound.pop_due(now) {
                m.v.handle_message(now, h, &msg);
            }
            if m.v.poll_timeout() <= now {
                m.v.handle_timeout(now);
            }
            while let Some(msg) = m.v.poll_transmit() {
                let lpn = match &msg {
                    MavMessage::LOCAL_POSITION_NED(l) => Some(l.time_boot_ms),
                    _ => None,
                };
                let frame = m.frame(now, &msg);
                m.outbound.push(now, (lpn, frame));
            }
            while let Some((lpn, bytes)) = m.outbound.pop_due(now) {
                if let Some(ms) = lpn {
                    m.lock.last_telemetry_ms = Some(ms);
                }
                self.out.push_back((i, bytes));
            }
        }
    }

    /// Next sim time at which [`Fleet::advance`] has work.
    pub fn poll_timeout(&self) -> Duration {
        let mut t = self.next_check;
        for m in &self.members {
            if m.dead {
                continue;
            }
            t = t.min(m.v.poll_timeout());
            if let Some(d) = m.inbound.next_due() {
                t = t.min(d);
            }
            if let Some(d) = m.outbound.next_due() {
                t = t.min(d);
            }
            if let Some(d) = m.die_at {
                t = t.min(d);
            }
        }
        t.max(self.now)
    }

    /// Datagram to send: (vehicle index, bytes).
    pub fn poll_transmit(&mut self) -> Option<(usize, Vec<u8>)> {
        self.out.pop_front()
    }

    /// Puts back a datagram [`Fleet::poll_transmit`] gave, to go first next time.
    pub fn requeue_front(&mut self, vehicle: usize, bytes: Vec<u8>) {
        self.out.push_front((vehicle, bytes));
    }

    /// Whether [`Fleet::poll_transmit`] has something.
    pub fn has_transmit(&self) -> bool {
        !self.out.is_empty()
    }

    fn gated(m: &Member) -> bool {
        !m.dead
            && !m.lock.silent
            && !m.v.lockstep_exempt()
            && (m.v.under_offboard_control() || m.lock.opted_in)
    }

    fn waiting(m: &Member) -> bool {
        Self::gated(m)
            && match m.lock.last_telemetry_ms {
                Some(t) => !m.lock.last_echo_ms.is_some_and(|e| answers(e, t)),
                None => false,
            }
    }

    /// Lock-step: whether some controlled vehicle still waits for the set-point answering
    /// its latest telemetry (the clock must not advance).
    pub fn lockstep_waiting(&self) -> bool {
        self.members.iter().any(Self::waiting)
    }

    /// Lock-step: the wall-clock wait ran out. Vehicles still waiting are counted and
    /// released for this sample.
    pub fn lockstep_timeout(&mut self) {
        for (i, m) in self.members.iter_mut().enumerate() {
            if Self::waiting(m) {
                m.lock.timeouts += 1;
                m.lock.consecutive_timeouts += 1;
                m.lock.last_echo_ms = m.lock.last_telemetry_ms;
                tracing::debug!(vehicle = i, "lock-step: no answer to telemetry in time");
                if m.lock.consecutive_timeouts >= OPT_OUT_AFTER_TIMEOUTS {
                    m.lock.silent = true;
                    tracing::info!(
                        vehicle = i,
                        "lock-step: client silent, no longer waiting for it"
                    );
                }
            }
        }
    }

    /// Turn-taking lock-step: a turn went on without every datagram the client sent.
    pub fn lockstep_timeout_missing(&mut self) {
        self.turn_timeouts += 1;
    }

    /// Counts one lock-step clock advance.
    pub fn count_lockstep_step(&mut self) {
        self.lockstep_steps += 1;
    }

    pub fn summary(&self) -> Summary {
        let vehicles: Vec<VehicleSummary> = self
            .members
            .iter()
            .enumerate()
            .map(|(i, m)| VehicleSummary {
                index: i,
                system_id: m.v.config().system_id,
                dead: m.dead,
                final_position_formation: self.formation_position(i),
                vehicle: m.v.stats(),
                wire: m.wire,
                inbound_faults: m.inbound.stats(),
                outbound_faults: m.outbound.stats(),
                lockstep_timeouts: m.lock.timeouts,
                frames_for_others: m.frames_for_others,
                signing: m.signing.as_ref().map(|s| s.verifier.stats),
            })
            .collect();
        Summary {
            sim_time_s: self.now.as_secs_f64(),
            collision_count: self.monitor.events().len(),
            collisions: self.monitor.events().to_vec(),
            min_pair_distance_m: self.monitor.min_pair(),
            min_obstacle_clearance_m: self.monitor.min_clearance(),
            r_a: self.r_a,
            lockstep_steps: self.lockstep_steps,
            lockstep_timeouts: vehicles.iter().map(|v| v.lockstep_timeouts).sum::<u64>()
                + self.turn_timeouts,
            unroutable: self.unroutable,
            vehicles,
        }
    }
}

#[cfg(test)]
mod tests;
