//! The tokio driver under the flight core: one UDP socket per link, the clock, Ctrl-C and the
//! files. Every decision is the core's; this only moves bytes and says what time it is.

use super::event::Outcome;
use super::flight::{CoreOptions, FlightCore, SoakRun};
use super::outbox::{Output, Transmit};
pub(crate) use super::progress::ProgressLine;
use super::record::FlightRecord;
use super::sockets::{Inbox, Outgoing, SEND_BATCH, Sockets};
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
use std::path::PathBuf;
use std::time::{Duration, Instant};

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

/// Datagrams taken in per wake-up at most, so timers and Ctrl-C are still seen under a flood.
const RECEIVE_BATCH: usize = 64;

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

/// Sends at most `limit` datagrams of `pending`, consecutive frames for one destination
/// from one link packed together (`proto::wire::Packer`); returns how many datagrams left.
/// A set-point's latency is taken when its datagram has left.
async fn send_packed(
    sockets: &Sockets,
    pending: &mut VecDeque<Transmit>,
    limit: usize,
    core: &mut FlightCore,
    trigger: Option<Instant>,
) -> u64 {
    let mut batch: Vec<Outgoing> = Vec::new();
    // Per datagram of `batch`, the vehicles whose set-points it carries.
    let mut setpoints: Vec<(usize, usize)> = Vec::new();
    let mut packer = Packer::default();
    let mut dest = None;
    while let Some(t) = pending.pop_front() {
        let key = (t.link, t.to);
        if !packer.is_empty() && (dest != Some(key) || !packer.fits(&t.bytes)) {
            let (link, to) = dest.expect("a packed datagram has a destination");
            batch.push(Outgoing {
                link,
                to,
                bytes: packer.take(),
            });
            if batch.len() >= limit {
                pending.push_front(t);
                break;
            }
        }
        if t.setpoint {
            setpoints.push((batch.len(), t.vehicle));
        }
        dest = Some(key);
        packer.push(&t.bytes);
    }
    if let (false, Some((link, to))) = (packer.is_empty(), dest) {
        batch.push(Outgoing {
            link,
            to,
            bytes: packer.take(),
        });
    }
    let mut sent = 0;
    let mut marks = setpoints.iter().peekable();
    for (c, chunk) in batch.chunks(SEND_BATCH).enumerate() {
        sent += sockets.send(chunk).await;
        let end = c * SEND_BATCH + chunk.len();
        while let Some(&(_, v)) = marks.next_if(|(k, _)| *k < end) {
            if let Some(at) = trigger {
                core.record_latency(v, at.elapsed().as_micros() as u64);
            }
        }
    }
    sent
}

fn on_ctrl_c(core: &mut FlightCore, now: Duration) {
    crate::errln!("Ctrl-C: stopping every vehicle (zero velocity, then hold mode)");
    core.interrupt(now);
}

/// Runs `work` as a task of the runtime, not as the future the caller blocks on: a runtime
/// wakes the future it blocks on through its driver (an eventfd write and an extra epoll
/// round per wake-up, or a wake-up of another thread), while a task woken by its sockets
/// or the SITL's turns on the same thread only joins the run queue. A panic in the
/// task is the caller's panic.
pub(crate) async fn as_task<T: Send + 'static>(
    work: impl Future<Output = Result<T>> + Send + 'static,
) -> Result<T> {
    match tokio::spawn(work).await {
        Ok(r) => r,
        Err(e) if e.is_panic() => std::panic::resume_unwind(e.into_panic()),
        Err(e) => Err(anyhow::anyhow!("the task was cancelled: {e}")),
    }
}

/// Hands the core what the inbox has already read, a batch at most, until the core has
/// something to say (a set-point then leaves before the next datagram is looked at);
/// `trigger` becomes the last one's arrival.
fn hand_over(inbox: &mut Inbox, core: &mut FlightCore, trigger: &mut Option<Instant>) {
    for _ in 0..RECEIVE_BATCH {
        let Some(d) = inbox.next() else { break };
        core.handle_datagram(d.t, d.link, d.from, d.bytes);
        *trigger = Some(d.at);
        if core.has_output() {
            break;
        }
    }
}

/// Flies the scenario; returns when the core has finished.
pub async fn fly(opts: FlyOptions) -> Result<FlyReport> {
    as_task(fly_task(opts)).await
}

async fn fly_task(opts: FlyOptions) -> Result<FlyReport> {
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

    let real_time = {
        #[cfg(feature = "sitl")]
        let r = opts.sitl.as_ref().is_none_or(|s| !s.lockstep);
        #[cfg(not(feature = "sitl"))]
        let r = true;
        r
    };
    // Kernel arrival stamps where latency means something: on the wall clock. In lock-step a
    // datagram waits in its socket for the other side's turn to end, by design.
    let sockets = Sockets::bind(core.endpoints(), real_time).await?;
    let map = port_map(&specs, |i| sockets.local_addr(core.link_of(i)));
    crate::err!("{map}");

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
    // Taking turns, the flight reads its sockets on its turn; else whenever they hold datagrams.
    let mut inbox = sockets.inbox(&clock);
    #[cfg(feature = "sitl")]
    let mut my_turn = true;
    let mut datagrams_sent = 0u64;
    #[cfg(feature = "sitl")]
    let mut sent_at_handover = 0u64;
    let mut pending: VecDeque<Transmit> = VecDeque::new();
    let mut events = Vec::new();
    let sleep = tokio::time::sleep_until(Instant::now().into());
    tokio::pin!(sleep);
    loop {
        // Everything the core has to say, then when it next needs us.
        let deadline = loop {
            match core.poll_output() {
                Output::Transmit(t) => pending.push_back(t),
                Output::Event(e) => events.push(e),
                Output::Timeout(d) => break d,
            }
        };
        // Set-points go out before the step's record is written (latency); taking turns, at
        // most a turn's worth at once (below), except the last words after the outcome.
        #[cfg(feature = "sitl")]
        let taking_turns = turns.is_some();
        #[cfg(not(feature = "sitl"))]
        let taking_turns = false;
        if !taking_turns {
            datagrams_sent +=
                send_packed(&sockets, &mut pending, usize::MAX, &mut core, trigger).await;
        }
        for e in events.drain(..) {
            rec.on_event(e)?;
        }
        if taking_turns && rec.outcome().is_some() {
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
                    for d in inbox.read_turn(n).await {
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
        // What the last read brought and the core has not had yet, before waiting again.
        if inbox.pending() {
            hand_over(&mut inbox, &mut core, &mut trigger);
            continue;
        }
        let wake = clock.wake_at(deadline).into();
        if sleep.deadline() != wake {
            sleep.as_mut().reset(wake);
        }
        tokio::select! {
            _ = inbox.fill() => hand_over(&mut inbox, &mut core, &mut trigger),
            _ = &mut sleep => {
                core.handle_timeout(clock.now());
            }
            r = &mut ctrl_c, if !interrupted => {
                r.context("cannot listen for Ctrl-C")?;
                interrupted = true;
                on_ctrl_c(&mut core, clock.now());
            }
        }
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
