//! The tokio driver under the flight core: one UDP socket per link, the clock, Ctrl-C and the
//! files. Every decision is the core's; this only moves bytes and says what time it is.

use super::event::Outcome;
use super::flight::{CoreOptions, FlightCore, SoakRun};
use super::outbox::{Output, Transmit};
pub(crate) use super::progress::ProgressLine;
use super::record::FlightRecord;
use super::spec::VehicleSpec;
use crate::metrics::Summary;
use anyhow::{Context, Result, bail};
use proto::Scenario;
use proto::autopilot::Flavour;
#[cfg(feature = "sitl")]
use proto::clock::SharedClock;
use proto::endpoint::Endpoint;
use proto::wire::Packer;
use std::collections::VecDeque;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

#[cfg(feature = "sitl")]
pub use sitl_sim::rig::RigOptions as SitlOptions;

#[derive(Clone, Debug)]
pub struct FlyOptions {
    pub scenario: Scenario,
    pub seed: u64,
    pub out: PathBuf,
    pub land: bool,
    /// Flavour for every vehicle instead of the heartbeat's.
    pub flavour: Option<Flavour>,
    /// Fly the bundled SITL started in-process instead of the scenario's vehicles.
    #[cfg(feature = "sitl")]
    pub sitl: Option<SitlOptions>,
    /// With `sitl`: no sockets, the core and the simulated fleet wired in memory on one
    /// virtual clock (deterministic, as fast as the host computes).
    #[cfg(feature = "sitl")]
    pub in_memory: bool,
    /// MAVLink 2 signing of every link (the bundled SITL needs its own copy in `sitl`).
    pub signing_key: Option<proto::signing::Key>,
    /// Turn off the streams the companion never reads; `None`: on with the bundled SITL, off
    /// for real vehicles (whose link a ground station may share).
    pub quiet_streams: Option<bool>,
    /// Fly the course back and forth for this long (`companion soak`).
    pub soak: Option<SoakRun>,
}

impl FlyOptions {
    /// Real vehicles as the scenario lists them.
    pub fn new(scenario: Scenario, seed: u64, out: PathBuf) -> Self {
        Self {
            scenario,
            seed,
            out,
            land: false,
            flavour: None,
            #[cfg(feature = "sitl")]
            sitl: None,
            #[cfg(feature = "sitl")]
            in_memory: false,
            signing_key: None,
            quiet_streams: None,
            soak: None,
        }
    }

    /// Whether the streams the companion never reads are turned off.
    pub fn quiet_streams(&self) -> bool {
        #[cfg(feature = "sitl")]
        let sitl = self.sitl.is_some();
        #[cfg(not(feature = "sitl"))]
        let sitl = false;
        self.quiet_streams.unwrap_or(sitl)
    }
}

/// How a flight went.
#[derive(Debug)]
pub struct FlyReport {
    pub outcome: Outcome,
    pub summary: Summary,
    #[cfg(feature = "sitl")]
    pub sitl: Option<sitl_sim::Summary>,
    pub port_map: String,
    /// Every event but the samples, in order.
    pub events: Vec<super::event::Event>,
    /// A soak's verdict on its thresholds.
    pub verdict: Option<crate::timing::verdict::Verdict>,
    /// A soak's legs flown (a lap is two).
    pub legs: u64,
}

impl FlyReport {
    pub(super) fn new(
        f: super::record::Finished,
        port_map: String,
        #[cfg(feature = "sitl")] sitl: Option<sitl_sim::Summary>,
    ) -> Self {
        Self {
            outcome: f.outcome,
            summary: f.summary,
            #[cfg(feature = "sitl")]
            sitl,
            port_map,
            events: f.events,
            verdict: f.verdict,
            legs: f.legs,
        }
    }
}

/// The flight's clock: wall time, or the in-process SITL's sim time.
#[derive(Clone, Debug)]
pub(crate) enum Clock {
    Wall {
        start: Instant,
    },
    #[cfg(feature = "sitl")]
    Sim(SharedClock),
}

impl Clock {
    pub(crate) fn now(&self) -> Duration {
        match self {
            Clock::Wall { start } => start.elapsed(),
            #[cfg(feature = "sitl")]
            Clock::Sim(c) => c.now(),
        }
    }

    fn name(&self) -> &'static str {
        match self {
            Clock::Wall { .. } => "wall",
            #[cfg(feature = "sitl")]
            Clock::Sim(_) => "sim",
        }
    }

    /// The wall instant to wake at for flight-time `deadline`. Sim time moves on its own, so
    /// a sim clock is looked at again every millisecond.
    pub(crate) fn wake_at(&self, deadline: Duration) -> Instant {
        let now = Instant::now();
        match self {
            Clock::Wall { start } => start
                .checked_add(deadline)
                .unwrap_or(now + Duration::from_secs(3600)),
            #[cfg(feature = "sitl")]
            Clock::Sim(c) if deadline <= c.now() => now,
            #[cfg(feature = "sitl")]
            Clock::Sim(_) => now + Duration::from_millis(1),
        }
    }
}

pub(crate) struct Datagram {
    pub link: usize,
    pub from: SocketAddr,
    pub bytes: Vec<u8>,
    /// Wall instant of receipt, for latency.
    pub at: Instant,
    /// Flight-clock time of receipt.
    pub t: Duration,
}

pub(crate) async fn read_loop(
    link: usize,
    sock: Arc<UdpSocket>,
    clock: Clock,
    tx: mpsc::Sender<Datagram>,
) {
    let mut buf = vec![0u8; 65_536];
    loop {
        match sock.recv_from(&mut buf).await {
            Ok((len, from)) => {
                let d = Datagram {
                    link,
                    from,
                    bytes: buf[..len].to_vec(),
                    at: Instant::now(),
                    t: clock.now(),
                };
                if tx.send(d).await.is_err() {
                    return;
                }
            }
            Err(e) => {
                // An ICMP "port unreachable" for an earlier send: not fatal, but do not spin.
                tracing::debug!(error = %e, "recv_from failed");
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
        }
    }
}

/// A reader task per socket, all feeding one channel (datagrams carry their link index).
pub(crate) fn spawn_readers(
    sockets: &[Arc<UdpSocket>],
    clock: &Clock,
) -> (mpsc::Receiver<Datagram>, Vec<tokio::task::JoinHandle<()>>) {
    let (tx, rx) = mpsc::channel::<Datagram>(8192);
    let readers = sockets
        .iter()
        .enumerate()
        .map(|(k, s)| tokio::spawn(read_loop(k, s.clone(), clock.clone(), tx.clone())))
        .collect();
    (rx, readers)
}

/// The scenario's `[[vehicles]]`.
fn scenario_vehicles(sc: &Scenario) -> Result<Vec<VehicleSpec>> {
    if sc.file.vehicles.is_empty() {
        bail!(
            "{}: the scenario lists no [[vehicles]]: add them (system_id, url, origin) or fly the bundled SITL with --sitl",
            sc.source.display()
        );
    }
    sc.file
        .vehicles
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let endpoint: Endpoint = v
                .url
                .parse()
                .with_context(|| format!("{}: field `vehicles[{k}].url`", sc.source.display()))?;
            Ok(VehicleSpec {
                system_id: v.system_id,
                origin: proto::v2(v.origin[0], v.origin[1]),
                flavour: v.flavour.as_deref().and_then(|f| f.parse().ok()),
                endpoint,
            })
        })
        .collect()
}

/// One line per vehicle: slot, system id, endpoint, local socket, origin.
pub fn port_map(specs: &[VehicleSpec], local: impl Fn(usize) -> String) -> String {
    let mut s = String::from("port map:\n");
    for (i, v) in specs.iter().enumerate() {
        s.push_str(&format!(
            "  slot {i}: system {} via {} (local {}), origin ({:.3}, {:.3})\n",
            v.system_id,
            v.endpoint,
            local(i),
            v.origin.x,
            v.origin.y
        ));
    }
    s
}

pub(crate) async fn bind(ep: Endpoint) -> Result<UdpSocket> {
    let addr = match ep {
        Endpoint::UdpIn(a) => a,
        Endpoint::UdpOut(a) => {
            let host = if a.ip().is_loopback() {
                IpAddr::V4(Ipv4Addr::LOCALHOST)
            } else {
                IpAddr::V4(Ipv4Addr::UNSPECIFIED)
            };
            SocketAddr::new(host, 0)
        }
    };
    UdpSocket::bind(addr).await.with_context(|| {
        format!("cannot bind {ep} (local {addr}): is another program using the port?")
    })
}

/// The runtime a flight runs on. Lock-stepped with the bundled SITL, the two take turns, so a
/// second thread would only add a cross-thread wake-up per turn (the narrow passage: 0.17-0.21 s
/// on one thread, 0.46-0.55 s on two); otherwise two workers.
pub fn runtime(opts: &FlyOptions) -> std::io::Result<tokio::runtime::Runtime> {
    #[cfg(feature = "sitl")]
    let one_thread = opts.sitl.as_ref().is_some_and(|s| s.lockstep);
    #[cfg(not(feature = "sitl"))]
    let one_thread = {
        let _ = opts;
        false
    };
    if one_thread {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
    } else {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
    }
}

/// Sends at most `limit` datagrams of `pending`, consecutive frames for one destination from
/// one socket packed together (`proto::wire::Packer`); returns how many datagrams left.
async fn send_packed(
    sockets: &[Arc<UdpSocket>],
    pending: &mut VecDeque<Transmit>,
    limit: usize,
    core: &mut FlightCore,
    trigger: Option<Instant>,
) -> u64 {
    let mut sent = 0;
    let mut datagrams = 0;
    let mut packer = Packer::default();
    let mut dest = None;
    while datagrams < limit
        && let Some(t) = pending.pop_front()
    {
        let key = (t.link, t.to);
        if !packer.is_empty() && (dest != Some(key) || !packer.fits(&t.bytes)) {
            sent += send_datagram(sockets, dest, packer.take()).await;
            datagrams += 1;
            if datagrams >= limit {
                pending.push_front(t);
                return sent;
            }
        }
        if let (true, Some(at)) = (t.setpoint, trigger) {
            core.record_latency(t.vehicle, at.elapsed().as_micros() as u64);
        }
        dest = Some(key);
        packer.push(&t.bytes);
    }
    if !packer.is_empty() {
        sent += send_datagram(sockets, dest, packer.take()).await;
    }
    sent
}

/// Sends one datagram (waiting for the socket if it is full); 1 when it left.
async fn send_datagram(
    sockets: &[Arc<UdpSocket>],
    dest: Option<(usize, SocketAddr)>,
    bytes: Vec<u8>,
) -> u64 {
    let Some((link, to)) = dest else { return 0 };
    let sock = &sockets[link];
    let sent = match sock.try_send_to(&bytes, to) {
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
            sock.send_to(&bytes, to).await.map(|_| ())
        }
        r => r.map(|_| ()),
    };
    match sent {
        Ok(()) => 1,
        Err(e) => {
            tracing::debug!(error = %e, %to, "send failed");
            0
        }
    }
}

fn on_ctrl_c(core: &mut FlightCore, now: Duration) {
    eprintln!("Ctrl-C: stopping every vehicle (zero velocity, then hold mode)");
    core.interrupt(now);
}

/// Flies the scenario; returns when the core has finished.
pub async fn fly(opts: FlyOptions) -> Result<FlyReport> {
    #[cfg(feature = "sitl")]
    if opts.in_memory {
        return super::harness::fly_in_memory(&opts);
    }
    let sc = &opts.scenario;
    let wall_start = Instant::now();
    #[cfg(feature = "sitl")]
    let rig = match &opts.sitl {
        Some(o) => Some(
            sitl_sim::rig::Rig::start(sc, opts.seed, o)
                .await
                .context("cannot start the bundled SITL")?,
        ),
        None => None,
    };
    #[cfg(feature = "sitl")]
    let (mut specs, clock) = match &rig {
        Some(r) => (
            r.vehicles()
                .iter()
                .map(|v| VehicleSpec {
                    system_id: v.system_id,
                    origin: v.origin,
                    flavour: None,
                    endpoint: Endpoint::UdpOut(v.address),
                })
                .collect::<Vec<_>>(),
            Clock::Sim(r.clock()),
        ),
        None => (
            scenario_vehicles(sc)?,
            Clock::Wall {
                start: Instant::now(),
            },
        ),
    };
    #[cfg(not(feature = "sitl"))]
    let (mut specs, clock) = (
        scenario_vehicles(sc)?,
        Clock::Wall {
            start: Instant::now(),
        },
    );
    if let Some(f) = opts.flavour {
        for s in &mut specs {
            s.flavour = Some(f);
        }
    }
    let epoch = proto::clock::unix_us().saturating_sub(clock.now().as_micros() as u64);
    let mut core = FlightCore::new(
        sc,
        specs.clone(),
        CoreOptions {
            land: opts.land,
            epoch_us: epoch,
            tlog: true,
            signing_key: opts.signing_key.clone(),
            quiet_streams: opts.quiet_streams(),
            soak: opts.soak,
        },
    )
    .with_context(|| format!("{}: field `vehicles`", sc.source.display()))?;

    let mut sockets = Vec::new();
    for ep in core.endpoints().to_vec() {
        sockets.push(Arc::new(bind(ep).await?));
    }
    let map = port_map(&specs, |i| {
        sockets[core.link_of(i)]
            .local_addr()
            .map(|a| a.to_string())
            .unwrap_or_default()
    });
    eprint!("{map}");

    let (mut rx, readers) = spawn_readers(&sockets, &clock);
    let real_time = {
        #[cfg(feature = "sitl")]
        let r = opts.sitl.as_ref().is_none_or(|s| !s.lockstep);
        #[cfg(not(feature = "sitl"))]
        let r = true;
        r
    };
    let mut rec = FlightRecord::create(sc, &opts.out, opts.soak.is_some(), real_time)?;
    let mut progress = opts.soak.is_some().then(ProgressLine::new);

    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut interrupted = false;
    let mut next_progress = Instant::now();
    let mut trigger: Option<Instant> = None;
    // A lock-stepped bundled SITL takes turns with us: we speak first, then each side acts
    // on its turn on what the other sent (sitl_sim::turns).
    #[cfg(feature = "sitl")]
    let mut turns = rig.as_ref().and_then(|r| r.turns());
    #[cfg(feature = "sitl")]
    let mut my_turn = true;
    let mut datagrams_sent = 0u64;
    #[cfg(feature = "sitl")]
    let mut sent_at_handover = 0u64;
    let mut pending: VecDeque<Transmit> = VecDeque::new();
    loop {
        // Everything the core has to say, then when it next needs us.
        let deadline = loop {
            match core.poll_output() {
                Output::Transmit(t) => pending.push_back(t),
                Output::Event(e) => rec.on_event(e)?,
                Output::Timeout(d) => break d,
            }
        };
        // Taking turns, at most a turn's worth goes out at once (below).
        #[cfg(feature = "sitl")]
        let taking_turns = turns.is_some() && rec.outcome().is_none();
        #[cfg(not(feature = "sitl"))]
        let taking_turns = false;
        if !taking_turns {
            datagrams_sent +=
                send_packed(&sockets, &mut pending, usize::MAX, &mut core, trigger).await;
        }
        rec.flush_tlog(&mut core)?;
        if rec.outcome().is_some() {
            break;
        }
        if let Some(p) = &mut progress {
            p.show(&rec);
        } else if Instant::now() >= next_progress {
            next_progress = Instant::now() + Duration::from_secs(1);
            let leader = core
                .leader_position()
                .map_or(f64::NAN, |p| (p - sc.goal).norm());
            tracing::info!(
                phase = core.phase().name(),
                step = core.step_index(),
                leader_to_goal_m = format!("{leader:.2}"),
                closest_pair_m = format!("{:.3}", rec.closest_pair()),
                t = format!("{:.1}", clock.now().as_secs_f64()),
                "progress"
            );
        }
        if deadline <= clock.now() {
            core.handle_timeout(clock.now());
            continue;
        }
        #[cfg(feature = "sitl")]
        if let Some(t) = turns.as_mut() {
            if my_turn {
                let k = sitl_sim::turns::MAX_DATAGRAMS_PER_TURN;
                datagrams_sent += send_packed(&sockets, &mut pending, k, &mut core, trigger).await;
                // More to send at this instant: the sim must not move its clock yet.
                let deadline = if pending.is_empty() {
                    deadline
                } else {
                    clock.now()
                };
                t.give_sim(datagrams_sent - sent_at_handover, deadline);
                sent_at_handover = datagrams_sent;
                my_turn = false;
                trigger = None;
            }
            tokio::select! {
                n = t.client_turn() => {
                    let Some(n) = n else { bail!("the bundled SITL stopped before the flight ended") };
                    my_turn = true;
                    let batch = match sitl_sim::turns::receive_batch(&mut rx, n, |d| d.link).await {
                        Ok(b) | Err(Some(b)) => b,
                        Err(None) => bail!("every socket closed"),
                    };
                    for d in batch {
                        core.handle_datagram(clock.now(), d.link, d.from, &d.bytes);
                        trigger = Some(d.at);
                    }
                }
                r = &mut ctrl_c, if !interrupted => {
                    r.context("cannot listen for Ctrl-C")?;
                    interrupted = true;
                    on_ctrl_c(&mut core, clock.now());
                }
            }
            continue;
        }
        trigger = None;
        tokio::select! {
            d = rx.recv() => {
                let Some(d) = d else { bail!("every socket closed") };
                core.handle_datagram(d.t, d.link, d.from, &d.bytes);
                trigger = Some(d.at);
            }
            _ = tokio::time::sleep_until(clock.wake_at(deadline).into()) => {
                core.handle_timeout(clock.now());
            }
            r = &mut ctrl_c, if !interrupted => {
                r.context("cannot listen for Ctrl-C")?;
                interrupted = true;
                on_ctrl_c(&mut core, clock.now());
            }
        }
    }
    for r in readers {
        r.abort();
    }
    tracing::debug!(datagrams = datagrams_sent, "sent");
    if let Some(p) = &progress {
        p.done();
    }
    let finished = rec.finish(
        &mut core,
        sc,
        opts.seed,
        clock.name(),
        wall_start.elapsed().as_secs_f64(),
    )?;
    #[cfg(feature = "sitl")]
    let sitl = match rig {
        Some(r) => Some(r.stop().await),
        None => None,
    };
    Ok(FlyReport::new(
        finished,
        map,
        #[cfg(feature = "sitl")]
        sitl,
    ))
}
