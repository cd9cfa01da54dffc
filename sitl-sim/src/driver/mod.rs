//! The thin tokio layer: UDP sockets, the clock, and control of a running simulation.
//!
//! Everything that decides anything lives in [`crate::fleet`] and below; this module only
//! moves datagrams between sockets and the fleet and decides what "now" is:
//! - real time, or sped up by K: sim time = K x wall time since start;
//! - lock-step: sim time jumps from deadline to deadline as fast as the host allows, but
//!   stops while a controlled vehicle waits for the set-point answering its latest
//!   telemetry (see `docs/sitl.md`), with a wall-clock timeout;
//! - turns: exact lock-step with one in-process client ([`crate::turns`]).

pub use crate::config::{
    PortMap, RemotePlan, SimConfig, SimError, StreamPhases, TimeMode, VehiclePorts,
};
use crate::faults::FaultSpec;
use crate::fleet::{Fleet, Route, Summary};
use crate::turns::Turns;

mod turn_loop;
use proto::autopilot::{network, system_id};
use proto::clock::SharedClock;
use proto::wire;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;

enum Ctrl {
    Stop,
    Kill(usize),
    Faults(Option<usize>, FaultSpec),
    Now(oneshot::Sender<Duration>),
}

/// Entry point for running the simulator in-process.
pub struct Sim;

impl Sim {
    /// Binds every socket, then runs the simulation on the current tokio runtime until
    /// [`SimHandle::stop`] (or `stop_at`). Fails when a port is taken.
    pub async fn spawn(cfg: SimConfig) -> Result<SimHandle, SimError> {
        cfg.validate()?;
        let n = cfg.origins.len();
        let mut sockets: Vec<Arc<UdpSocket>> = Vec::new();
        let mut vehicles = Vec::new();
        // One shared port per network (port + k, or ephemeral ports).
        let mut shared: Vec<Arc<UdpSocket>> = Vec::new();
        if let Some(p) = cfg.shared_port {
            for k in 0..=network(n - 1) {
                let port = if p == 0 {
                    0
                } else {
                    p.saturating_add(k as u16)
                };
                let addr = SocketAddr::new(cfg.bind_host, port);
                let s = UdpSocket::bind(addr)
                    .await
                    .map_err(|source| SimError::Bind {
                        what: format!("the shared port of network {k}"),
                        addr,
                        source,
                    })?;
                shared.push(Arc::new(s));
            }
        }
        for i in 0..n {
            let local = match shared.get(network(i)) {
                Some(s) => s.local_addr().expect("bound socket has an address"),
                None => {
                    let addr = cfg.bind_addr(i);
                    let s = UdpSocket::bind(addr)
                        .await
                        .map_err(|source| SimError::Bind {
                            what: format!("vehicle {i}"),
                            addr,
                            source,
                        })?;
                    let a = s.local_addr().expect("bound socket has an address");
                    sockets.push(Arc::new(s));
                    a
                }
            };
            vehicles.push(VehiclePorts {
                index: i,
                system_id: system_id(i),
                local,
                remote: cfg.remote_addr(i),
            });
        }
        let ports = PortMap {
            flavour: cfg.flavour.to_string(),
            shared: shared
                .iter()
                .map(|s| s.local_addr().expect("bound"))
                .collect(),
            vehicles,
        };

        let fleet = Fleet::new(cfg.fleet_config(proto::clock::unix_us()));

        let (data_tx, data_rx) = mpsc::channel::<Datagram>(8192);
        let mut readers = Vec::new();
        // Taking turns, the driver reads the sockets itself on its turn (`run_turns`).
        if cfg.time != TimeMode::Turns {
            for (k, s) in shared.iter().enumerate() {
                readers.push(tokio::spawn(read_loop(
                    s.clone(),
                    Route::Shared(k),
                    data_tx.clone(),
                )));
            }
            for (i, s) in sockets.iter().enumerate() {
                readers.push(tokio::spawn(read_loop(
                    s.clone(),
                    Route::Vehicle(i),
                    data_tx.clone(),
                )));
            }
        }
        drop(data_tx);
        let (ctrl_tx, ctrl_rx) = mpsc::unbounded_channel();
        let clock = SharedClock::new();
        let turns = (cfg.time == TimeMode::Turns).then(Turns::new);
        let remotes = ports.vehicles.iter().map(|v| v.remote).collect();
        let driver = Driver {
            fleet,
            sockets,
            shared,
            peers: remotes,
            time: cfg.time,
            stop_at: cfg.stop_at,
            unsent: 0,
            clock: clock.clone(),
            turns: turns.clone(),
        };
        let task = tokio::spawn(async move {
            let s = driver.run(data_rx, ctrl_rx).await;
            for r in readers {
                r.abort();
            }
            s
        });
        Ok(SimHandle {
            ports,
            ctrl: ctrl_tx,
            task,
            clock,
            turns,
        })
    }
}

/// A running simulation.
pub struct SimHandle {
    ports: PortMap,
    ctrl: mpsc::UnboundedSender<Ctrl>,
    task: tokio::task::JoinHandle<Summary>,
    clock: SharedClock,
    turns: Option<Turns>,
}

impl SimHandle {
    pub fn ports(&self) -> &PortMap {
        &self.ports
    }

    /// The simulation's clock, for an in-process client whose timeouts must run on sim time.
    pub fn clock(&self) -> SharedClock {
        self.clock.clone()
    }

    /// With [`TimeMode::Turns`]: the client's end of the turn-taking, which it must use.
    pub fn turns(&self) -> Option<Turns> {
        self.turns.clone()
    }

    /// Vehicle `i` dies now: all its traffic stops.
    pub fn kill(&self, i: usize) {
        let _ = self.ctrl.send(Ctrl::Kill(i));
    }

    /// Replaces the link faults of vehicle `i` (all vehicles when `None`) from now on.
    pub fn set_faults(&self, i: Option<usize>, spec: FaultSpec) {
        let _ = self.ctrl.send(Ctrl::Faults(i, spec));
    }

    /// Current sim time.
    pub async fn sim_time(&self) -> Option<Duration> {
        let (tx, rx) = oneshot::channel();
        self.ctrl.send(Ctrl::Now(tx)).ok()?;
        rx.await.ok()
    }

    /// Asks the run to stop without waiting; [`SimHandle::wait`] then returns its summary.
    pub fn request_stop(&self) {
        let _ = self.ctrl.send(Ctrl::Stop);
    }

    /// Stops the run and returns its summary (collisions, counters).
    pub async fn stop(mut self) -> Summary {
        self.request_stop();
        self.wait().await
    }

    /// Waits for the run to end (`stop_at`, or after [`SimHandle::request_stop`]) and returns
    /// its summary. Cancel-safe; do not call it again once it has returned.
    pub async fn wait(&mut self) -> Summary {
        match (&mut self.task).await {
            Ok(s) => s,
            Err(e) => std::panic::resume_unwind(e.into_panic()),
        }
    }
}

struct Datagram {
    route: Route,
    from: SocketAddr,
    bytes: Vec<u8>,
}

async fn read_loop(sock: Arc<UdpSocket>, route: Route, tx: mpsc::Sender<Datagram>) {
    let mut buf = vec![0u8; 65_536];
    loop {
        match sock.recv_from(&mut buf).await {
            Ok((len, from)) => {
                let d = Datagram {
                    route,
                    from,
                    bytes: buf[..len].to_vec(),
                };
                if tx.send(d).await.is_err() {
                    return;
                }
            }
            Err(e) => {
                // ICMP port-unreachable from an earlier send shows up here on some hosts;
                // it says nothing about this socket, so keep reading, but do not spin.
                tracing::debug!(error = %e, "recv_from failed");
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
        }
    }
}

/// A socket of the simulation: a vehicle's own, or a network's shared one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Sock {
    Vehicle(usize),
    Network(usize),
}

struct Driver {
    fleet: Fleet,
    sockets: Vec<Arc<UdpSocket>>,
    /// The shared port of each network (empty: a port per vehicle).
    shared: Vec<Arc<UdpSocket>>,
    /// Where each vehicle sends: the last address that talked to it, else its remote.
    peers: Vec<Option<SocketAddr>>,
    time: TimeMode,
    stop_at: Option<Duration>,
    unsent: u64,
    /// Sim time for in-process clients (see [`SimHandle::clock`]).
    clock: SharedClock,
    turns: Option<Turns>,
}

/// The turn-taking ends with the driver, however it ends: a client waiting for its turn
/// then hears that the sim is gone (a panic in the driver's task would otherwise leave it
/// waiting forever, as a lock-stepped client has no clock of its own to time out on).
impl Drop for Driver {
    fn drop(&mut self) {
        if let Some(t) = &self.turns {
            t.close();
        }
    }
}

impl Driver {
    /// Advances the fleet and publishes the new sim time.
    fn advance(&mut self, now: Duration) {
        self.fleet.advance(now);
        self.clock.set(self.fleet.now());
    }

    fn ingest(&mut self, d: Datagram) {
        let peers = &mut self.peers;
        self.fleet
            .on_datagram(d.route, &d.bytes, |i| peers[i] = Some(d.from));
    }

    /// Sends what the fleet has to send; returns how many datagrams left.
    fn flush(&mut self) -> u64 {
        self.flush_at_most(usize::MAX)
    }

    /// Sends at most `limit` datagrams of what the fleet has, frames for one destination from
    /// one socket packed together ([`wire::Packer`]); the rest stay queued, in order. Returns
    /// how many datagrams left.
    fn flush_at_most(&mut self, limit: usize) -> u64 {
        let mut sent = 0u64;
        let mut datagrams = 0usize;
        let mut packer = wire::Packer::default();
        // (socket, destination) of what is packed.
        let mut dest: Option<(Sock, SocketAddr)> = None;
        while let Some((i, bytes)) = self.fleet.poll_transmit() {
            let Some(to) = self.peers[i] else {
                self.unsent += 1;
                continue;
            };
            let sock = if self.shared.is_empty() {
                Sock::Vehicle(i)
            } else {
                Sock::Network(network(i))
            };
            let key = (sock, to);
            if !packer.is_empty() && (dest != Some(key) || !packer.fits(&bytes)) {
                sent += self.send_packed(&mut packer, dest);
                datagrams += 1;
                if datagrams >= limit {
                    self.fleet.requeue_front(i, bytes);
                    return sent;
                }
            }
            dest = Some(key);
            packer.push(&bytes);
        }
        sent + self.send_packed(&mut packer, dest)
    }

    /// Sends what `packer` holds to `dest`; 1 when it left.
    fn send_packed(&mut self, packer: &mut wire::Packer, dest: Option<(Sock, SocketAddr)>) -> u64 {
        let (Some((sock, to)), false) = (dest, packer.is_empty()) else {
            return 0;
        };
        let frames = packer.frames() as u64;
        let bytes = packer.take();
        let sock = match sock {
            Sock::Vehicle(i) => &self.sockets[i],
            Sock::Network(k) => &self.shared[k],
        };
        match sock.try_send_to(&bytes, to) {
            Ok(_) => 1,
            Err(e) => {
                self.unsent += frames;
                tracing::debug!(%to, error = %e, "send failed");
                0
            }
        }
    }

    /// Returns false when the run must end.
    fn control(&mut self, c: Option<Ctrl>) -> bool {
        match c {
            None | Some(Ctrl::Stop) => false,
            Some(Ctrl::Kill(i)) => {
                self.fleet.kill(i);
                true
            }
            Some(Ctrl::Faults(i, f)) => {
                self.fleet.set_faults(i, f);
                true
            }
            Some(Ctrl::Now(tx)) => {
                let _ = tx.send(self.fleet.now());
                true
            }
        }
    }

    fn finished(&self) -> bool {
        self.stop_at.is_some_and(|s| self.fleet.now() >= s)
    }

    async fn run(
        mut self,
        mut data: mpsc::Receiver<Datagram>,
        mut ctrl: mpsc::UnboundedReceiver<Ctrl>,
    ) -> Summary {
        match self.time {
            TimeMode::RealTime { speedup } => {
                self.run_realtime(speedup, &mut data, &mut ctrl).await
            }
            TimeMode::Lockstep { timeout, pace } => {
                self.run_lockstep(timeout, pace, &mut data, &mut ctrl).await
            }
            TimeMode::Turns => self.run_turns(&mut ctrl).await,
        }
        if self.unsent > 0 {
            tracing::debug!(
                unsent = self.unsent,
                "datagrams not sent (no peer yet, or send error)"
            );
        }
        self.fleet.summary()
    }

    async fn run_realtime(
        &mut self,
        k: f64,
        data: &mut mpsc::Receiver<Datagram>,
        ctrl: &mut mpsc::UnboundedReceiver<Ctrl>,
    ) {
        let start = Instant::now();
        let sim_now = |fleet: &Fleet| start.elapsed().mul_f64(k).max(fleet.now());
        loop {
            self.flush();
            if self.finished() {
                return;
            }
            let mut next = self.fleet.poll_timeout();
            if let Some(s) = self.stop_at {
                next = next.min(s);
            }
            // Far-future deadlines (nothing scheduled) are capped so the arithmetic stays sane.
            let wall = start + next.min(Duration::from_secs(86_400 * 365)).div_f64(k);
            tokio::select! {
                biased;
                c = ctrl.recv() => {
                    let now = sim_now(&self.fleet);
                    self.advance(now);
                    if !self.control(c) {
                        return;
                    }
                }
                d = data.recv() => {
                    let Some(d) = d else { return };
                    let now = sim_now(&self.fleet);
                    self.advance(now);
                    self.ingest(d);
                    while let Ok(d) = data.try_recv() {
                        self.ingest(d);
                    }
                    self.advance(now);
                }
                _ = tokio::time::sleep_until(wall) => {
                    let now = next.max(self.fleet.now());
                    self.advance(now);
                }
            }
        }
    }

    async fn run_lockstep(
        &mut self,
        timeout: Duration,
        pace: Option<f64>,
        data: &mut mpsc::Receiver<Datagram>,
        ctrl: &mut mpsc::UnboundedReceiver<Ctrl>,
    ) {
        let start = Instant::now();
        let mut wait_began: Option<Instant> = None;
        let mut spins = 0u32;
        // The clock starts when every vehicle has heard from a client (or after a while), so
        // that a client's first messages land at t = 0 however long it took to start.
        let start_deadline = start + timeout.saturating_mul(20).max(Duration::from_secs(5));
        self.advance(Duration::ZERO);
        let mut heard = vec![false; self.peers.len()];
        while !heard.iter().all(|h| *h) && Instant::now() < start_deadline {
            self.flush();
            tokio::select! {
                biased;
                c = ctrl.recv() => if !self.control(c) { return },
                d = data.recv() => {
                    let Some(d) = d else { return };
                    let peers = &mut self.peers;
                    self.fleet.on_datagram(d.route, &d.bytes, |i| {
                        heard[i] = true;
                        peers[i] = Some(d.from);
                    });
                }
                _ = tokio::time::sleep_until(start_deadline) => {}
            }
        }
        if !heard.iter().all(|h| *h) {
            tracing::info!(
                "lock-step: not every vehicle heard from a client; starting the clock anyway"
            );
        }
        loop {
            self.flush();
            if self.finished() {
                return;
            }
            while let Ok(d) = data.try_recv() {
                self.ingest(d);
            }
            while let Ok(c) = ctrl.try_recv() {
                if !self.control(Some(c)) {
                    return;
                }
            }
            if self.fleet.lockstep_waiting() {
                let began = *wait_began.get_or_insert_with(Instant::now);
                tokio::select! {
                    biased;
                    c = ctrl.recv() => if !self.control(c) { return },
                    d = data.recv() => {
                        let Some(d) = d else { return };
                        self.ingest(d);
                    }
                    _ = tokio::time::sleep_until(began + timeout) => {
                        self.fleet.lockstep_timeout();
                    }
                }
                continue;
            }
            wait_began = None;
            let mut next = self.fleet.poll_timeout();
            if let Some(s) = self.stop_at {
                next = next.min(s);
            }
            if let Some(p) = pace {
                let wall = start + next.min(Duration::from_secs(86_400 * 365)).div_f64(p);
                if wall > Instant::now() {
                    tokio::select! {
                        biased;
                        c = ctrl.recv() => { if !self.control(c) { return } continue; }
                        d = data.recv() => { let Some(d) = d else { return }; self.ingest(d); continue; }
                        _ = tokio::time::sleep_until(wall) => {}
                    }
                }
            }
            self.advance(next);
            self.fleet.count_lockstep_step();
            spins += 1;
            if spins.is_multiple_of(32) {
                // Let the socket readers run on a single-threaded runtime.
                tokio::task::yield_now().await;
            }
        }
    }
}
