//! A small MAVLink client for the conformance suite: a real UDP socket on loopback, a reader
//! thread that logs every frame with its arrival time, and helpers for commands and
//! set-point streams. It talks to the bundled SITL or to a real PX4 / ArduPilot SITL (see
//! docs/sitl.md).

use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, Message};
use proto::autopilot::{Flavour, Mode};
use sitl_sim::wire;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The vehicle clock (ms since boot) a message carries, for the streams that carry one.
fn boot_ms(m: &MavMessage) -> Option<u32> {
    match m {
        MavMessage::LOCAL_POSITION_NED(l) => Some(l.time_boot_ms),
        MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
        MavMessage::GLOBAL_POSITION_INT(g) => Some(g.time_boot_ms),
        _ => None,
    }
}

/// One received frame.
#[derive(Clone, Debug)]
pub struct Rx {
    pub at: Instant,
    pub header: MavHeader,
    pub msg: MavMessage,
}

/// The vehicle under test: where it is and how fast its clock runs.
#[derive(Clone, Debug)]
pub struct Target {
    pub flavour: Flavour,
    /// Address the client binds (the autopilot sends here).
    pub listen: SocketAddr,
    /// Where the client sends; `None`: answer whoever sends to `listen` first.
    pub send: Option<SocketAddr>,
    pub system_id: u8,
    /// Sim seconds per wall second (1 for a real autopilot).
    pub speed: f64,
    /// A real autopilot, not the bundled SITL.
    pub external: bool,
}

pub struct Client {
    sock: Arc<UdpSocket>,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    log: Arc<Mutex<Vec<Rx>>>,
    stop: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
    seq: Mutex<u8>,
    /// What the reader could not use (MAVLink 1 frames, bad CRCs, ...), for failure messages.
    wire: Arc<Mutex<wire::WireStats>>,
    pub target: Target,
}

impl Client {
    pub fn connect(target: Target) -> Client {
        let sock = UdpSocket::bind(target.listen).expect("bind the client socket");
        sock.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let sock = Arc::new(sock);
        let peer = Arc::new(Mutex::new(target.send));
        let log = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let wire_stats = Arc::new(Mutex::new(wire::WireStats::default()));
        let reader = {
            let (sock, peer, log, stop) = (sock.clone(), peer.clone(), log.clone(), stop.clone());
            let shared_stats = wire_stats.clone();
            let sysid = target.system_id;
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 65536];
                let mut stats = wire::WireStats::default();
                while !stop.load(Ordering::Relaxed) {
                    *shared_stats.lock().unwrap() = stats;
                    let Ok((n, from)) = sock.recv_from(&mut buf) else {
                        continue;
                    };
                    let at = Instant::now();
                    let mut got = vec![];
                    wire::parse_datagram(&buf[..n], &mut stats, |h, m| {
                        if h.system_id == u32::from(sysid) {
                            got.push(Rx {
                                at,
                                header: h,
                                msg: m,
                            });
                        }
                    });
                    if !got.is_empty() {
                        let mut p = peer.lock().unwrap();
                        if p.is_none() {
                            *p = Some(from);
                        }
                        log.lock().unwrap().extend(got);
                    }
                }
            })
        };
        Client {
            sock,
            peer,
            log,
            stop,
            reader: Some(reader),
            seq: Mutex::new(0),
            wire: wire_stats,
            target,
        }
    }

    pub fn flavour(&self) -> Flavour {
        self.target.flavour
    }

    /// Wall time that corresponds to `secs` of the vehicle's clock.
    pub fn wall(&self, secs: f64) -> Duration {
        Duration::from_secs_f64(secs / self.target.speed)
    }

    /// Vehicle-clock seconds between two wall instants.
    pub fn sim_secs(&self, a: Instant, b: Instant) -> f64 {
        b.saturating_duration_since(a).as_secs_f64() * self.target.speed
    }

    pub fn sleep(&self, secs: f64) {
        std::thread::sleep(self.wall(secs));
    }

    /// Sends a frame as a GCS (system 255, component 190).
    pub fn send(&self, msg: &MavMessage) {
        let mut seq = self.seq.lock().unwrap();
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        self.send_raw(&wire::frame(header, msg));
    }

    pub fn send_raw(&self, bytes: &[u8]) {
        let to = self
            .peer
            .lock()
            .unwrap()
            .expect("no peer yet: nothing has been heard");
        let _ = self.sock.send_to(bytes, to);
    }

    /// Waits (wall) until the vehicle has been heard, so replies have an address.
    pub fn wait_peer(&self, secs: f64) -> bool {
        let end = Instant::now() + Duration::from_secs_f64(secs);
        while Instant::now() < end {
            if self.peer.lock().unwrap().is_some() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    pub fn heartbeat(&self) {
        self.send(&proto::autopilot::gcs_heartbeat());
    }

    /// Sends a GCS heartbeat at 1 Hz (vehicle time) from a background thread until the
    /// client is dropped, as a companion does.
    pub fn start_heartbeats(&self) {
        let sock = self.sock.clone();
        let peer = self.peer.clone();
        let stop = self.stop.clone();
        let period = self.wall(1.0);
        std::thread::spawn(move || {
            let mut seq = 0u8;
            while !stop.load(Ordering::Relaxed) {
                if let Some(to) = *peer.lock().unwrap() {
                    let hb = proto::autopilot::gcs_heartbeat();
                    let h = MavHeader {
                        system_id: 255,
                        component_id: 191,
                        sequence: seq,
                    };
                    seq = seq.wrapping_add(1);
                    let _ = sock.send_to(&wire::frame(h, &hb), to);
                }
                std::thread::sleep(period);
            }
        });
    }

    /// Waits until the vehicle's position estimate is ready (it then answers a HOME_POSITION
    /// request with the message), as MAVSDK does before it calls a vehicle healthy.
    pub fn wait_ready(&self, secs: f64) -> bool {
        let end = Instant::now() + self.wall(secs);
        let answered = |id: u32| {
            let mark = self.mark();
            let _ = self.command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [id as f32, 0., 0., 0., 0., 0., 0.],
            );
            self.wait_for(mark, 0.5, |m| m.message_id() == id).is_some()
        };
        while Instant::now() < end {
            // ArduPilot has a home (EKF origin) some 20 s before its EKF uses GPS; only then does
            // it report positions and allow arming. A one-off request asks without starting a
            // stream.
            let position = self.flavour() == Flavour::Px4 || answered(LOCAL_POSITION_NED_DATA::ID);
            if position && answered(HOME_POSITION_DATA::ID) {
                return true;
            }
            std::thread::sleep(self.wall(0.5));
        }
        false
    }

    /// The reader's counts of frames it could not use.
    pub fn wire_stats(&self) -> wire::WireStats {
        *self.wire.lock().unwrap()
    }

    /// Index of the next frame to arrive.
    pub fn mark(&self) -> usize {
        self.log.lock().unwrap().len()
    }

    pub fn since(&self, mark: usize) -> Vec<Rx> {
        self.log.lock().unwrap()[mark..].to_vec()
    }

    /// First frame from `mark` on that satisfies `pred`, waiting up to `secs` of vehicle time.
    pub fn wait_for(
        &self,
        mark: usize,
        secs: f64,
        pred: impl Fn(&MavMessage) -> bool,
    ) -> Option<Rx> {
        let end = Instant::now() + self.wall(secs);
        let mut from = mark;
        loop {
            {
                let log = self.log.lock().unwrap();
                if let Some(r) = log[from..].iter().find(|r| pred(&r.msg)) {
                    return Some(r.clone());
                }
                from = log.len();
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Sends COMMAND_LONG and returns the result of its COMMAND_ACK (None: no ACK in time).
    /// Sends a COMMAND_LONG and waits for its ACK, resending as the MAVLink command protocol
    /// says (confirmation counting up) when none comes: a real autopilot still working through
    /// a burst of traffic answers late, or its socket buffer dropped the command.
    pub fn command(&self, command: MavCmd, p: [f32; 7]) -> Option<MavResult> {
        let wait = 1.5_f64.max(1.5 * self.target.speed);
        for confirmation in 0..3u8 {
            let mark = self.mark();
            self.send(&proto::link::command_long(
                self.target.system_id,
                command,
                p,
                confirmation,
            ));
            let ack = self
                .wait_for(
                    mark,
                    wait,
                    |m| matches!(m, MavMessage::COMMAND_ACK(a) if a.command == command),
                )
                .and_then(|r| match r.msg {
                    MavMessage::COMMAND_ACK(a) => Some(a.result),
                    _ => None,
                });
            if ack.is_some() {
                return ack;
            }
        }
        None
    }

    pub fn arm(&self, arm: bool) -> Option<MavResult> {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [if arm { 1.0 } else { 0.0 }, 0., 0., 0., 0., 0., 0.],
        )
    }

    pub fn set_mode(&self, m: Mode) -> Option<MavResult> {
        let (a, b, c) = m
            .do_set_mode_params(self.flavour())
            .expect("mode exists on this autopilot");
        self.command(MavCmd::MAV_CMD_DO_SET_MODE, [a, b, c, 0., 0., 0., 0.])
    }

    pub fn set_interval(&self, msg_id: u32, hz: f64) -> Option<MavResult> {
        let us = if hz > 0.0 { 1e6 / hz } else { -1.0 };
        self.command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [msg_id as f32, us as f32, 0., 0., 0., 0., 0.],
        )
    }

    /// Latest LOCAL_POSITION_NED.
    pub fn last_position(&self) -> Option<LOCAL_POSITION_NED_DATA> {
        self.log
            .lock()
            .unwrap()
            .iter()
            .rev()
            .find_map(|r| match &r.msg {
                MavMessage::LOCAL_POSITION_NED(l) => Some(l.clone()),
                _ => None,
            })
    }

    pub fn last_heartbeat(&self) -> Option<HEARTBEAT_DATA> {
        self.log
            .lock()
            .unwrap()
            .iter()
            .rev()
            .find_map(|r| match &r.msg {
                MavMessage::HEARTBEAT(h) => Some(h.clone()),
                _ => None,
            })
    }

    /// The mode the vehicle's latest heartbeat shows.
    pub fn mode(&self) -> Option<Mode> {
        self.last_heartbeat()
            .and_then(|h| Mode::decode(self.flavour(), h.custom_mode))
    }

    pub fn armed(&self) -> bool {
        self.last_heartbeat().is_some_and(|h| {
            h.base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
        })
    }

    /// Waits until a heartbeat shows `mode`; returns when it arrived.
    pub fn wait_mode(&self, mark: usize, secs: f64, mode: Mode) -> Option<Instant> {
        let f = self.flavour();
        self.wait_for(mark, secs, |m| {
            matches!(m, MavMessage::HEARTBEAT(h) if Mode::decode(f, h.custom_mode) == Some(mode))
        })
        .map(|r| r.at)
    }

    /// A velocity set-point (LOCAL_NED) that echoes the latest telemetry's time_boot_ms.
    pub fn velocity_setpoint(&self, v: [f32; 3]) -> MavMessage {
        let echo = self
            .last_position()
            .map_or(0, |l| proto::autopilot::lockstep_echo(l.time_boot_ms));
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: echo,
            vx: v[0],
            vy: v[1],
            vz: v[2],
            type_mask: PositionTargetTypemask::from_bits_truncate(
                proto::autopilot::type_mask::VELOCITY,
            ),
            target_system: self.target.system_id,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        })
    }

    /// Streams velocity set-points at `hz` (vehicle time) for `secs`; returns the wall
    /// instant of the last one sent.
    pub fn stream_velocity(&self, v: [f32; 3], hz: f64, secs: f64) -> Instant {
        let period = self.wall(1.0 / hz);
        let end = Instant::now() + self.wall(secs);
        let mut next = Instant::now();
        let mut last = Instant::now();
        while Instant::now() < end {
            self.send(&self.velocity_setpoint(v));
            last = Instant::now();
            next += period;
            if let Some(d) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
        last
    }

    /// Waits (up to `secs`) until a heartbeat shows `mode` and returns how long that took on
    /// the vehicle's own clock: from the first timestamped frame after `mark` to the last one
    /// before that heartbeat. A loaded host slows the wall clock's view, not the vehicle's.
    pub fn mode_delay(&self, mark: usize, secs: f64, mode: Mode) -> Option<f64> {
        self.wait_mode(mark, secs, mode)?;
        let f = self.flavour();
        let mut first = None;
        let mut last = None;
        for r in self.since(mark) {
            if matches!(&r.msg, MavMessage::HEARTBEAT(h) if Mode::decode(f, h.custom_mode) == Some(mode))
            {
                break;
            }
            if let Some(t) = boot_ms(&r.msg) {
                first.get_or_insert(t);
                last = Some(t);
            }
        }
        Some(match (first, last) {
            (Some(a), Some(b)) => f64::from(b.saturating_sub(a)) / 1000.0,
            _ => 0.0,
        })
    }

    /// Rate (Hz, vehicle clock) of message `id` from the time_boot_ms it carries, or from
    /// arrival times for messages without one, over the frames since `mark`.
    pub fn rate(&self, mark: usize, id: u32) -> f64 {
        let rx: Vec<Rx> = self
            .since(mark)
            .into_iter()
            .filter(|r| r.msg.message_id() == id)
            .collect();
        if rx.len() < 3 {
            return 0.0;
        }
        let ms = boot_ms;
        let n = (rx.len() - 1) as f64;
        match (ms(&rx[0].msg), ms(&rx[rx.len() - 1].msg)) {
            (Some(a), Some(b)) if b > a => n / (f64::from(b - a) / 1000.0),
            _ => n / self.sim_secs(rx[0].at, rx[rx.len() - 1].at),
        }
    }

    /// Brings the vehicle back to the ground, disarmed, for the next test on a real autopilot.
    pub fn land_and_disarm(&self, secs: f64) {
        if !self.armed() {
            return;
        }
        let _ = self.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
        let end = Instant::now() + self.wall(secs);
        while Instant::now() < end && self.armed() {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

/// Message id helpers for readability in tests.
pub mod ids {
    use super::*;
    pub const HEARTBEAT: u32 = HEARTBEAT_DATA::ID;
    pub const LOCAL_POSITION_NED: u32 = LOCAL_POSITION_NED_DATA::ID;
    pub const ATTITUDE: u32 = ATTITUDE_DATA::ID;
    pub const AUTOPILOT_VERSION: u32 = AUTOPILOT_VERSION_DATA::ID;
    pub const HOME_POSITION: u32 = HOME_POSITION_DATA::ID;
    pub const EXTENDED_SYS_STATE: u32 = EXTENDED_SYS_STATE_DATA::ID;
}
