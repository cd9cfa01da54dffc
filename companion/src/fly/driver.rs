//! The thin tokio layer under the mission: UDP sockets per endpoint, routing by system id,
//! the clock, the .tlog and the run outputs. Every decision is the mission's.

use super::mission::{Event, Mission, Outcome, Phase, VehicleSpec};
use super::timing::VehicleTiming;
use super::tlog::Tlog;
use crate::metrics::{RunEnd, Summary};
use crate::output::RunWriter;
use anyhow::{Context, Result, bail};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use proto::Scenario;
use proto::autopilot::Flavour;
use proto::clock::SharedClock;
use proto::endpoint::Endpoint;
use proto::wire::{self, WireStats};
use sitl_sim::{FaultSpec, ModelParams, Sim, SimConfig, SimHandle, TimeMode};
use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

/// Our MAVLink identity: a GCS-type companion both autopilots accept.
pub const OUR_SYSTEM_ID: u32 = 255;
pub const OUR_COMPONENT_ID: u8 = 190;

/// Fastest sim speed (x real time) of a lock-stepped bundled SITL.
pub const LOCKSTEP_PACE: f64 = 100.0;

/// The bundled SITL, started in-process on loopback.
#[derive(Clone, Debug)]
pub struct SitlOptions {
    pub flavour: Flavour,
    pub lockstep: bool,
    /// Sim seconds per wall second when not in lock-step.
    pub speedup: f64,
    /// The paper's ideal single integrator (no velocity lag, no acceleration limit).
    pub ideal: bool,
    pub faults: FaultSpec,
    /// Vehicles (by index) that die at a sim time: all their traffic stops.
    pub kill: Vec<(usize, Duration)>,
    pub boot_delay: Option<Duration>,
    /// All vehicles behind one port, told apart by system id (as behind a router).
    pub shared_port: bool,
}

impl SitlOptions {
    pub fn new(flavour: Flavour) -> Self {
        Self {
            flavour,
            lockstep: false,
            speedup: 1.0,
            ideal: false,
            faults: FaultSpec::default(),
            kill: Vec::new(),
            boot_delay: None,
            shared_port: false,
        }
    }
}

#[derive(Clone, Debug)]
pub struct FlyOptions {
    pub scenario: Scenario,
    pub seed: u64,
    pub out: PathBuf,
    pub land: bool,
    /// Flavour for every vehicle instead of the heartbeat's.
    pub flavour: Option<Flavour>,
    pub sitl: Option<SitlOptions>,
}

/// How a flight went.
#[derive(Debug)]
pub struct FlyReport {
    pub outcome: Outcome,
    pub summary: Summary,
    pub sitl: Option<sitl_sim::Summary>,
    pub port_map: String,
}

/// The flight's clock: wall time, or the in-process SITL's sim time.
#[derive(Clone, Debug)]
enum Clock {
    Wall { start: Instant },
    Sim(SharedClock),
}

impl Clock {
    fn now(&self) -> Duration {
        match self {
            Clock::Wall { start } => start.elapsed(),
            Clock::Sim(c) => c.now(),
        }
    }

    /// The wall instant to wake at for sim-time `deadline`. Sim time moves on its own, so
    /// a sim clock is looked at again every millisecond.
    fn wake_at(&self, deadline: Duration) -> Instant {
        match self {
            Clock::Wall { start } => *start + deadline,
            Clock::Sim(c) => {
                let now = Instant::now();
                if deadline <= c.now() {
                    now
                } else {
                    now + Duration::from_millis(1)
                }
            }
        }
    }
}

/// One socket and the vehicles behind it.
struct Link {
    endpoint: Endpoint,
    socket: Arc<UdpSocket>,
    /// udpin: where each system speaks from (we answer there).
    peers: HashMap<u32, SocketAddr>,
    seq: u8,
}

struct Datagram {
    link: usize,
    from: SocketAddr,
    bytes: Vec<u8>,
    /// Wall instant of receipt, for latency.
    at: Instant,
    /// Flight-clock time of receipt: messages are handled at the time they arrived, not at
    /// the time the loop got to them, so a busy host cannot make a live vehicle look silent
    /// while a fast sim clock runs on.
    t: Duration,
}

async fn read_loop(link: usize, sock: Arc<UdpSocket>, clock: Clock, tx: mpsc::Sender<Datagram>) {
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

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Starts the bundled SITL with the scenario's vehicles at their start positions.
async fn start_sitl(
    sc: &Scenario,
    seed: u64,
    o: &SitlOptions,
) -> Result<(SimHandle, Vec<VehicleSpec>, Vec<String>)> {
    let origins = sc.start_positions(seed)?;
    let mut cfg = SimConfig::loopback(o.flavour, sc.n);
    cfg.origins = origins.clone();
    cfg.world = sc.world.clone();
    cfg.r_a = sc.params.r_a;
    cfg.seed = seed;
    cfg.faults = o.faults.clone();
    // Deaths are faults in sim time, so a lock-stepped run stays deterministic.
    cfg.vehicle_faults = o
        .kill
        .iter()
        .map(|&(i, at)| {
            let mut f = o.faults.clone();
            f.die_at = Some(at);
            (i, f)
        })
        .collect();
    cfg.boot_delay = o.boot_delay;
    if o.shared_port {
        cfg.shared_port = Some(0);
    }
    if o.ideal {
        cfg.model = ModelParams {
            tau: 0.0,
            a_max: f64::INFINITY,
            v_max_h: cfg.model.v_max_h.max(sc.params.v_max),
            ..cfg.model
        };
    }
    cfg.time = if o.lockstep {
        // The clock runs free while no vehicle waits for set-points (boot, ArduPilot's takeoff);
        // the pace keeps it within what the companion can follow then.
        TimeMode::Lockstep {
            timeout: Duration::from_millis(500),
            pace: Some(LOCKSTEP_PACE),
        }
    } else {
        TimeMode::RealTime { speedup: o.speedup }
    };
    let handle = Sim::spawn(cfg)
        .await
        .context("cannot start the bundled SITL")?;
    let mut specs = Vec::new();
    let mut urls = Vec::new();
    for (i, v) in handle.ports().vehicles.iter().enumerate() {
        let url = format!("udpout:{}", handle.ports().shared.unwrap_or(v.local));
        specs.push(VehicleSpec {
            system_id: v.system_id,
            origin: origins[i],
            flavour: None,
            label: url.clone(),
        });
        urls.push(url);
    }
    Ok((handle, specs, urls))
}

/// Flies the scenario; returns when the mission has finished.
pub async fn fly(opts: FlyOptions) -> Result<FlyReport> {
    let sc = &opts.scenario;
    let wall_start = Instant::now();
    let (sitl, mut specs, urls, clock) = match &opts.sitl {
        Some(o) => {
            let (h, specs, urls) = start_sitl(sc, opts.seed, o).await?;
            let clock = Clock::Sim(h.clock());
            (Some(h), specs, urls, clock)
        }
        None => {
            if sc.file.vehicles.is_empty() {
                bail!(
                    "{}: the scenario lists no [[vehicles]]: add them (system_id, url, origin) or fly the bundled SITL with --sitl",
                    sc.source.display()
                );
            }
            let specs = sc
                .file
                .vehicles
                .iter()
                .map(|v| VehicleSpec {
                    system_id: v.system_id,
                    origin: proto::v2(v.origin[0], v.origin[1]),
                    flavour: v.flavour.as_deref().and_then(|f| f.parse().ok()),
                    label: v.url.clone(),
                })
                .collect();
            let urls = sc.file.vehicles.iter().map(|v| v.url.clone()).collect();
            (
                None,
                specs,
                urls,
                Clock::Wall {
                    start: Instant::now(),
                },
            )
        }
    };
    if let Some(f) = opts.flavour {
        for s in &mut specs {
            s.flavour = Some(f);
        }
    }

    // One socket per distinct endpoint; vehicles sharing one are told apart by system id.
    let mut links: Vec<Link> = Vec::new();
    let mut vehicle_link = Vec::with_capacity(specs.len());
    for url in &urls {
        let ep: Endpoint = url.parse()?;
        let k = match links.iter().position(|l| l.endpoint == ep) {
            Some(k) => k,
            None => {
                let bind = match ep {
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
                let socket = UdpSocket::bind(bind).await.with_context(|| {
                    format!("cannot bind {ep} (local {bind}): is another program using the port?")
                })?;
                links.push(Link {
                    endpoint: ep,
                    socket: Arc::new(socket),
                    peers: HashMap::new(),
                    seq: 0,
                });
                links.len() - 1
            }
        };
        vehicle_link.push(k);
    }
    let mut port_map = String::from("port map:\n");
    for (i, s) in specs.iter().enumerate() {
        let l = &links[vehicle_link[i]];
        let local = l
            .socket
            .local_addr()
            .map(|a| a.to_string())
            .unwrap_or_default();
        port_map.push_str(&format!(
            "  slot {i}: system {} via {} (local {local}), origin ({:.3}, {:.3})\n",
            s.system_id, l.endpoint, s.origin.x, s.origin.y
        ));
    }
    eprint!("{port_map}");

    let (tx, mut rx) = mpsc::channel::<Datagram>(8192);
    let readers: Vec<_> = links
        .iter()
        .enumerate()
        .map(|(k, l)| tokio::spawn(read_loop(k, l.socket.clone(), clock.clone(), tx.clone())))
        .collect();
    drop(tx);

    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let mut writer = RunWriter::create(&opts.out, &sc.params, sc.goal, sc.run.start_window_s)?;
    crate::simulate::write_scenario_copy(sc, &opts.out)?;
    let mut outbox = Outbox {
        links,
        vehicle_link,
        tlog: Tlog::create(&opts.out.join("flight.tlog"))?,
        buf: Vec::with_capacity(512),
        unroutable: 0,
        setpoint_times: vec![Vec::new(); specs.len()],
        latency_us: vec![Vec::new(); specs.len()],
    };

    let mut mission = Mission::new(sc, specs.clone(), opts.land);
    mission.set_shared_clock(matches!(clock, Clock::Sim(_)));
    let mut stats = WireStats::default();
    let mut closest = f64::INFINITY;
    let mut next_progress = Instant::now();
    let mut steps = 0u64;
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let mut interrupted = false;

    let mut now = clock.now();
    let outcome = loop {
        mission.poll(now);
        outbox.flush(&mut mission, now, None).await?;
        let mut finished = None;
        while let Some(ev) = mission.poll_event() {
            match ev {
                Event::Log(s) => tracing::info!("{s}"),
                Event::Sample {
                    step,
                    t,
                    vehicles,
                    states,
                    commands,
                } => {
                    let m = writer.record_ids(
                        step,
                        t,
                        vehicles.iter().copied(),
                        &states,
                        &commands,
                        &sc.world,
                    )?;
                    closest = closest.min(m.min_pair_distance);
                    steps = step;
                }
                Event::Finished(o) => finished = Some(o),
            }
        }
        if let Some(o) = finished {
            break o;
        }
        if Instant::now() >= next_progress {
            next_progress = Instant::now() + Duration::from_secs(1);
            let leader_dist = leader_distance(&mission, sc);
            tracing::info!(
                phase = mission.phase().name(),
                step = mission.step_index(),
                leader_to_goal_m = format!("{leader_dist:.2}"),
                closest_pair_m = format!("{closest:.3}"),
                sim_t = format!("{:.1}", now.as_secs_f64()),
                "progress"
            );
        }
        let wake = clock.wake_at(mission.poll_timeout());
        let first = tokio::select! {
            d = rx.recv() => match d {
                Some(d) => Some(d),
                None => bail!("every socket closed"),
            },
            _ = tokio::time::sleep_until(wake.into()) => None,
            r = &mut ctrl_c, if !interrupted => {
                r.context("cannot listen for Ctrl-C")?;
                interrupted = true;
                eprintln!("Ctrl-C: stopping every vehicle (zero velocity, then hold mode)");
                mission.interrupt(clock.now());
                None
            }
        };
        // Everything already received is handled before the timers run, each at its own time.
        let mut next = first;
        let mut handled = false;
        loop {
            let d = match next.take() {
                Some(d) => d,
                None => match rx.try_recv() {
                    Ok(d) => d,
                    Err(_) => break,
                },
            };
            handled = true;
            now = now.max(d.t);
            let link = &mut outbox.links[d.link];
            let mut got: Vec<(MavHeader, MavMessage)> = Vec::new();
            wire::parse_frames(&d.bytes, &mut stats, |h, m, raw| {
                let _ = outbox.tlog.record(unix_us(), raw);
                got.push((h, m));
            });
            for (h, m) in got {
                if matches!(link.endpoint, Endpoint::UdpIn(_)) {
                    link.peers.insert(h.system_id, d.from);
                }
                match u8::try_from(h.system_id)
                    .ok()
                    .and_then(|s| mission.vehicle_of(s))
                {
                    Some(i) if outbox.vehicle_link[i] == d.link => mission.handle(now, i, &h, &m),
                    _ => {}
                }
            }
            outbox.flush(&mut mission, now, Some(d.at)).await?;
        }
        if !handled {
            now = now.max(clock.now());
        }
    };

    for r in readers {
        r.abort();
    }
    outbox.tlog.flush()?;
    let reached = outcome == Outcome::Reached;
    let summary = writer.finish(&RunEnd {
        scenario: &sc.name,
        seed: opts.seed,
        n: sc.n,
        reached_goal: reached,
        steps,
        dt: sc.run.dt,
        wall_time_s: wall_start.elapsed().as_secs_f64(),
    })?;
    let dt = Duration::from_secs_f64(sc.run.dt);
    let timing: Vec<VehicleTiming> = (0..mission.len())
        .map(|i| {
            let l = mission.link(i);
            VehicleTiming::new(
                l.system_id,
                &l.stats.telemetry_arrivals,
                l.stats.seq_gaps,
                l.stats.reordered,
                &outbox.setpoint_times[i],
                dt,
                std::mem::take(&mut outbox.latency_us[i]),
            )
        })
        .collect();
    let timing_json = serde_json::json!({
        "clock": match clock { Clock::Wall { .. } => "wall", Clock::Sim(_) => "sim" },
        "dt_ms": dt.as_secs_f64() * 1e3,
        "wire": stats,
        "unroutable_transmits": outbox.unroutable,
        "tlog_frames": outbox.tlog.frames(),
        "vehicles": timing,
    });
    let path = opts.out.join("timing.json");
    std::fs::write(&path, serde_json::to_string_pretty(&timing_json)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    let sitl_summary = match sitl {
        Some(h) => Some(h.stop().await),
        None => None,
    };
    Ok(FlyReport {
        outcome,
        summary,
        sitl: sitl_summary,
        port_map,
    })
}

fn leader_distance(m: &Mission, sc: &Scenario) -> f64 {
    let n = m.len();
    let l = proto::vshape::leader_index(n);
    m.position(l)
        .map(|p| (p - sc.goal).norm())
        .unwrap_or(f64::NAN)
}

/// Everything on the way out: the sockets, the .tlog and the send statistics.
struct Outbox {
    links: Vec<Link>,
    /// Vehicle index -> its link.
    vehicle_link: Vec<usize>,
    tlog: Tlog,
    buf: Vec<u8>,
    /// Messages for a udpin vehicle not heard yet (nowhere to send).
    unroutable: u64,
    setpoint_times: Vec<Vec<Duration>>,
    latency_us: Vec<Vec<f64>>,
}

impl Outbox {
    /// Sends everything the mission queued. `trigger` is when the datagram that caused it
    /// arrived, for the telemetry-to-set-point latency.
    async fn flush(
        &mut self,
        mission: &mut Mission,
        now: Duration,
        trigger: Option<Instant>,
    ) -> Result<()> {
        while let Some(t) = mission.poll_transmit() {
            let link = &mut self.links[self.vehicle_link[t.vehicle]];
            let sys = u32::from(mission.link(t.vehicle).system_id);
            let dest = match link.endpoint {
                Endpoint::UdpOut(a) => Some(a),
                Endpoint::UdpIn(_) => link.peers.get(&sys).copied(),
            };
            let Some(dest) = dest else {
                self.unroutable += 1;
                continue;
            };
            let header = MavHeader {
                system_id: OUR_SYSTEM_ID,
                component_id: OUR_COMPONENT_ID,
                sequence: link.seq,
            };
            link.seq = link.seq.wrapping_add(1);
            self.buf.clear();
            wire::serialize(&mut self.buf, header, &t.msg);
            // Straight into the socket; await only when its buffer is full.
            let sent = match link.socket.try_send_to(&self.buf, dest) {
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    link.socket.send_to(&self.buf, dest).await.map(|_| ())
                }
                r => r.map(|_| ()),
            };
            if let Err(e) = sent {
                tracing::debug!(error = %e, %dest, "send failed");
            }
            self.tlog.record(unix_us(), &self.buf)?;
            if matches!(t.msg, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))
                && mission.phase() == Phase::Formation
            {
                self.setpoint_times[t.vehicle].push(now);
                if let Some(at) = trigger {
                    self.latency_us[t.vehicle].push(at.elapsed().as_secs_f64() * 1e6);
                }
            }
        }
        Ok(())
    }
}
