//! The companion under load: 100 vehicles at 50 Hz against the bundled SITL on loopback, in
//! real time, with the SITL on its own thread so the companion's CPU can be measured alone,
//! beside the floors of its latency and of its CPU (`cpu_floor`); and the lock-stepped
//! narrow-passage flight of 5 vehicles.
//!
//! `cargo bench -p companion --bench fly_load` (FLY_LOAD_SECONDS, default 20, sets the real-time
//! flight; FLY_LOAD_ONLY=narrow, scale or realtime runs one part, FLY_LOAD_N one scale,
//! FLY_LOAD_QUIET=1 the real-time flight with the unread streams off, FLY_LOAD_KEEP=1 keeps its
//! run directory).

mod cpu_floor;

use companion::fly::{FlyOptions, SitlOptions, fly};
use proto::Scenario;
use proto::autopilot::Flavour;
use proto::scenario::VehicleSection;
use sitl_sim::{Sim, SimConfig, StreamPhases, TimeMode};
use std::path::Path;
use std::time::{Duration, Instant};

/// CPU time of the calling thread so far, in user space and in the kernel (seconds).
#[derive(Clone, Copy)]
struct Cpu {
    user: f64,
    system: f64,
    /// Times the thread went to sleep waiting (`voluntary_ctxt_switches`): its wake-ups.
    sleeps: u64,
}

impl Cpu {
    fn now() -> Self {
        let (user, system) =
            companion::timing::log::thread_cpu_seconds().expect("/proc/thread-self/stat");
        let status = std::fs::read_to_string("/proc/thread-self/status").unwrap_or_default();
        let sleeps = status
            .lines()
            .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0);
        Self {
            user,
            system,
            sleeps,
        }
    }

    /// The CPU spent since `earlier`.
    fn since(self, earlier: Cpu) -> Cpu {
        Cpu {
            user: self.user - earlier.user,
            system: self.system - earlier.system,
            sleeps: self.sleeps - earlier.sleeps,
        }
    }

    fn total(self) -> f64 {
        self.user + self.system
    }

    /// Percent of one core over `wall`.
    fn percent(self, wall: Duration) -> f64 {
        100.0 * self.total() / wall.as_secs_f64()
    }

    /// "x % of one core (user y %, kernel z %)" over `wall`.
    fn share(self, wall: Duration) -> String {
        let w = wall.as_secs_f64();
        format!(
            "{:.1} % of one core (user {:.1} %, kernel {:.1} %; {:.0} wake-ups a second)",
            self.percent(wall),
            100.0 * self.user / w,
            100.0 * self.system / w,
            self.sleeps as f64 / w
        )
    }
}

fn percentile(mut xs: Vec<f64>, q: f64) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len()) - 1]
}

/// `n` vehicles in open space heading for a far goal, for `seconds` of formation flight.
fn open_field(root: &Path, n: usize, seconds: f64) -> proto::scenario::ScenarioFile {
    let mut file = Scenario::load(&root.join("configs/narrow-passage.toml"))
        .unwrap()
        .file;
    file.formation.n = n;
    file.world.narrow_passage = None;
    file.world.bounds = None;
    file.start.center = [0.0, 0.0];
    file.start.spread = (0.5 * (n as f64).sqrt()).ceil().max(4.0);
    file.goal.position = [10_000.0, 0.0];
    file.run.max_steps = (seconds / file.run.dt) as u64;
    file
}

/// Lock-stepped flights of `n` vehicles behind shared ports (one per network of 250; 20 s
/// of formation flight): x real time, and the ratio to the socket floor of n datagrams each
/// way per control period.
fn lockstep_scale(root: &Path) {
    // FLY_LOAD_N=250 runs one size.
    let only: Option<usize> = std::env::var("FLY_LOAD_N")
        .ok()
        .and_then(|v| v.parse().ok());
    for n in [100, 250, 1000]
        .into_iter()
        .filter(|n| only.is_none_or(|o| o == *n))
    {
        let sc = Scenario::from_file(open_field(root, n, 20.0), Path::new("open.toml")).unwrap();
        let (mut walls, mut speed) = (Vec::new(), Vec::new());
        for k in 0..3 {
            let mut o = SitlOptions::new(Flavour::Px4);
            o.lockstep = true;
            o.shared_port = true;
            let (wall, sim, _) = timed_flight(&sc, o, &format!("scale-{k}"));
            walls.push(wall);
            speed.push(sim / wall);
        }
        let (m, fastest) = (percentile(walls.clone(), 0.5), percentile(walls, 0.0));
        let (x, best) = (percentile(speed.clone(), 0.5), percentile(speed, 1.0));
        let rounds = (x * m / sc.run.dt) as usize;
        let floor = socket_floor(n, rounds);
        println!(
            "fly_load/lockstep_{n}_px4_shared_ports: median {m:.2} s wall over 3 runs (fastest {fastest:.2} s), {x:.1}x real time (best {best:.1}x); socket floor for {rounds} periods of {n} + {n} datagrams {floor:.2} s: {:.2}x the floor",
            m / floor
        );
    }
}

fn load_100(root: &Path, seconds: f64) {
    let n = 100;
    let mut file = open_field(root, n, seconds);
    file.start.spread = 4.0;
    let sc0 = Scenario::from_file(file.clone(), Path::new("load-100.toml")).unwrap();
    let origins = sc0.start_positions(1).unwrap();

    let fleet = Fleet::start(n, &origins);
    let ports: Vec<String> = fleet.ports.iter().map(|a| format!("udpout:{a}")).collect();
    file.vehicles = ports
        .iter()
        .enumerate()
        .map(|(i, url)| VehicleSection {
            system_id: (i + 1) as u8,
            url: url.clone(),
            origin: [origins[i].x, origins[i].y],
            flavour: None,
        })
        .collect();
    let sc = Scenario::from_file(file, Path::new("load-100.toml")).unwrap();
    let out = std::env::temp_dir().join(format!("fly-load-{}", std::process::id()));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (cpu0, wall0) = (Cpu::now(), Instant::now());
    let mut fo = FlyOptions::new(sc.clone(), 1, out.clone());
    let quiet = std::env::var("FLY_LOAD_QUIET").is_ok_and(|v| v == "1");
    fo.quiet_streams = Some(quiet);
    let r = rt.block_on(fly(fo)).unwrap();
    let (cpu, wall) = (Cpu::now().since(cpu0), wall0.elapsed());
    let sitl_summary = fleet.stop();
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    let vs = timing["vehicles"].as_array().unwrap();
    let col =
        |k: &str, q: &str| -> Vec<f64> { vs.iter().map(|v| v[k][q].as_f64().unwrap()).collect() };
    let rate: Vec<f64> = vs
        .iter()
        .map(|v| v["telemetry_rate_hz"].as_f64().unwrap())
        .collect();
    println!(
        "fly_load/100_vehicles_50Hz_realtime: {:?} ({} formation steps), outcome {:?}",
        wall, r.summary.steps, r.outcome
    );
    println!(
        "  companion CPU: {} ({:.2} s CPU over {:.2} s wall, start-up included)",
        cpu.share(wall),
        cpu.total(),
        wall.as_secs_f64()
    );
    println!(
        "  telemetry -> set-point latency: median of vehicles' p50 {:.0} us, median p99 {:.0} us, worst p99 {:.0} us, worst max {:.0} us",
        percentile(col("telemetry_to_setpoint_us", "p50"), 0.5),
        percentile(col("telemetry_to_setpoint_us", "p99"), 0.5),
        percentile(col("telemetry_to_setpoint_us", "p99"), 1.0),
        percentile(col("telemetry_to_setpoint_us", "max"), 1.0),
    );
    println!(
        "  telemetry rate per vehicle: median {:.1} Hz, min {:.1} Hz; set-point jitter p99 (median over vehicles) {:.2} ms; SITL collisions {}",
        percentile(rate.clone(), 0.5),
        percentile(rate, 0.0),
        percentile(col("setpoint_jitter_ms", "p99"), 0.5),
        sitl_summary.collisions.len()
    );
    for v in vs
        .iter()
        .filter(|v| v["telemetry_rate_hz"].as_f64() < Some(45.0))
    {
        println!(
            "  slow telemetry: system {} {} Hz, {} samples, sequence gaps {}, inter-arrival {}",
            v["system_id"],
            v["telemetry_rate_hz"],
            v["telemetry_samples"],
            v["sequence_gaps"],
            v["telemetry_inter_arrival_ms"]
        );
    }
    if std::env::var_os("FLY_LOAD_KEEP").is_some() {
        println!("  run directory kept: {}", out.display());
    } else {
        let _ = std::fs::remove_dir_all(&out);
    }
    let periods = r.summary.steps.clamp(100, 1000) as usize;
    let (median, worst) = (
        percentile(col("telemetry_to_setpoint_us", "p99"), 0.5),
        percentile(col("telemetry_to_setpoint_us", "p99"), 1.0),
    );
    for (name, live) in [
        ("nobody waiting on the receivers", false),
        (
            "receivers read by another thread's event loop, as the SITL's",
            true,
        ),
    ] {
        let floor = send_floor(n, periods, live);
        let floor_p99: Vec<f64> = (0..n).map(|k| percentile(floor[k].clone(), 0.99)).collect();
        let (median_floor, worst_floor) = (
            percentile(floor_p99.clone(), 0.5),
            percentile(floor_p99, 1.0),
        );
        println!(
            "  floor, the same {n} frames back to back from {n} sockets at 50 Hz ({periods} periods; {name}): p99 median vehicle {median_floor:.0} us, worst {worst_floor:.0} us; latency p99 / floor: median vehicle {:.2}x, worst vehicle {:.2}x",
            median / median_floor,
            worst / worst_floor
        );
    }
    // The CPU floor: a fresh fleet, the same streams asked for, answered by a client that
    // does nothing else, for the formation flight's duration.
    let fleet = Fleet::start(n, &origins);
    let quiet: &[u32] = if quiet {
        &companion::fly::spec::QUIET_STREAMS
    } else {
        &[]
    };
    let interval_us = (sc.run.dt * 1e6) as f32;
    let floor = cpu_floor::respond(&fleet.ports, interval_us, quiet, seconds);
    fleet.stop();
    println!(
        "  CPU floor, a client that only answers each LOCAL_POSITION_NED with a set-point ({} datagrams in, {} set-points out in {:.1} s): {}; companion CPU / floor: {:.2}x",
        floor.received,
        floor.answered,
        floor.wall.as_secs_f64(),
        floor.cpu.share(floor.wall),
        cpu.percent(wall) / floor.cpu.percent(floor.wall)
    );
}

/// A simulated PX4 fleet of `n` vehicles at `origins` in real time, a port each (or one
/// shared port with FLY_LOAD_SHARED=1), on its own thread and runtime.
struct Fleet {
    ports: Vec<std::net::SocketAddr>,
    stop: tokio::sync::oneshot::Sender<()>,
    thread: std::thread::JoinHandle<sitl_sim::Summary>,
}

impl Fleet {
    fn start(n: usize, origins: &[proto::Vec2]) -> Self {
        let (tx, rx) = std::sync::mpsc::channel();
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let origins = origins.to_vec();
        let thread = std::thread::Builder::new()
            .name("sitl".into())
            .spawn(move || {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .unwrap();
                rt.block_on(async move {
                    let mut cfg = SimConfig::loopback(Flavour::Px4, n);
                    cfg.origins = origins;
                    cfg.time = TimeMode::RealTime { speedup: 1.0 };
                    cfg.boot_delay = Some(Duration::from_secs(2));
                    if std::env::var("FLY_LOAD_SHARED").is_ok_and(|v| v == "1") {
                        cfg.shared_port = Some(0);
                    }
                    if std::env::var("FLY_LOAD_ALIGNED").is_ok_and(|v| v == "1") {
                        cfg.stream_phases = StreamPhases::Aligned;
                    }
                    let h = Sim::spawn(cfg).await.unwrap();
                    tx.send(h.ports().vehicles.iter().map(|v| v.local).collect())
                        .unwrap();
                    let _ = stop_rx.await;
                    h.stop().await
                })
            })
            .unwrap();
        Self {
            ports: rx.recv().unwrap(),
            stop,
            thread,
        }
    }

    fn stop(self) -> sitl_sim::Summary {
        let _ = self.stop.send(());
        self.thread.join().unwrap()
    }
}

/// The floor of the telemetry-to-set-point latency: every 20 ms, one frame from each of `n`
/// sockets (one per vehicle, as before the shared socket), back to back; per vehicle, the time
/// from the start of the period until its frame has left, over `periods` periods (us). With
/// `live` the receiving sockets are read as they fill by a tokio runtime on another thread,
/// as the SITL's are, so each send also pays for waking a waiting reader; otherwise they are
/// drained between periods, off the clock.
fn send_floor(n: usize, periods: usize, live: bool) -> Vec<Vec<f64>> {
    let bind = || std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let from: Vec<_> = (0..n).map(|_| bind()).collect();
    let to: Vec<_> = (0..n).map(|_| bind()).collect();
    let addrs: Vec<_> = to.iter().map(|s| s.local_addr().unwrap()).collect();
    for s in &to {
        s.set_nonblocking(true).unwrap();
    }
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let readers = live.then(|| {
        let socks: Vec<_> = to.iter().map(|s| s.try_clone().unwrap()).collect();
        std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                for s in socks {
                    let s = tokio::net::UdpSocket::from_std(s).unwrap();
                    tokio::spawn(async move {
                        let mut buf = [0u8; 2048];
                        while s.recv(&mut buf).await.is_ok() {}
                    });
                }
                let _ = stop_rx.await;
            })
        })
    });
    let frame = [0u8; 63];
    let mut buf = [0u8; 2048];
    let mut out = vec![Vec::with_capacity(periods); n];
    let start = Instant::now();
    for k in 0..periods {
        let at = start + Duration::from_millis(20 * k as u64);
        std::thread::sleep(at.saturating_duration_since(Instant::now()));
        let t0 = Instant::now();
        for (i, s) in from.iter().enumerate() {
            s.send_to(&frame, addrs[i]).unwrap();
            out[i].push(t0.elapsed().as_secs_f64() * 1e6);
        }
        if !live {
            for s in &to {
                while s.recv(&mut buf).is_ok() {}
            }
        }
    }
    let _ = stop_tx.send(());
    if let Some(r) = readers {
        r.join().unwrap();
    }
    out
}

/// One flight of `sc` against the bundled SITL as `o` says, on the runtime `fly` would use:
/// (wall s, sim s, whether the goal was reached).
fn timed_flight(sc: &Scenario, o: SitlOptions, name: &str) -> (f64, f64, bool) {
    let out = std::env::temp_dir().join(format!("fly-{name}-{}", std::process::id()));
    let mut fo = FlyOptions::new(sc.clone(), 1, out.clone());
    fo.sitl = Some(o);
    let rt = companion::fly::runtime(&fo).unwrap();
    let t0 = Instant::now();
    let r = rt.block_on(fly(fo)).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&out);
    let sim = r.sitl.as_ref().map_or(f64::NAN, |s| s.sim_time_s);
    (wall, sim, r.summary.reached_goal)
}

/// The socket floor of a lock-stepped flight: `rounds` control periods in each of which
/// `vehicles` telemetry datagrams go one way and as many set-points come back, on one thread
/// over loopback, with nothing computed. That is what a step really needs.
fn socket_floor(vehicles: usize, rounds: usize) -> f64 {
    let a = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let b = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let (aa, ba) = (a.local_addr().unwrap(), b.local_addr().unwrap());
    let frame = [0u8; 60];
    let mut buf = [0u8; 2048];
    let t0 = Instant::now();
    // In bursts a socket buffer holds (as the turns send them).
    let burst = |from: &std::net::UdpSocket, to, rx: &std::net::UdpSocket, buf: &mut [u8]| {
        let mut left = vehicles;
        while left > 0 {
            let k = left.min(sitl_sim::turns::MAX_DATAGRAMS_PER_TURN);
            for _ in 0..k {
                from.send_to(&frame, to).unwrap();
            }
            for _ in 0..k {
                rx.recv_from(buf).unwrap();
            }
            left -= k;
        }
    };
    for _ in 0..rounds {
        burst(&a, ba, &b, &mut buf);
        burst(&b, aa, &a, &mut buf);
    }
    t0.elapsed().as_secs_f64()
}

/// The lock-stepped narrow passage, 5 runs each: without faults and with 5 % loss and 20 ms
/// jitter on every link, a port per vehicle (the default, as separate autopilots have);
/// then without faults with every vehicle behind one port (`--sitl-shared-port`, as behind
/// a router). Wall time, sim time over wall time (x real time), and the ratio to the socket
/// floor of the same number of control periods.
fn lockstep_narrow_passage(root: &Path) {
    let sc = Scenario::load(&root.join("configs/narrow-passage.toml")).unwrap();
    let mut medians = Vec::new();
    for (name, loss, jitter_ms, shared) in [
        ("no faults", 0.0, 0, false),
        ("loss 0.05, jitter 20 ms", 0.05, 20, false),
        ("one shared port, no faults", 0.0, 0, true),
    ] {
        let (mut walls, mut speed) = (Vec::new(), Vec::new());
        for k in 0..5 {
            let mut o = SitlOptions::new(Flavour::Px4);
            o.lockstep = true;
            o.shared_port = shared;
            o.faults.loss = loss;
            o.faults.jitter = Duration::from_millis(jitter_ms);
            let (wall, sim, reached) = timed_flight(&sc, o, &format!("lockstep-{k}"));
            walls.push(wall);
            speed.push(sim / wall);
            assert!(reached);
        }
        let m = percentile(walls.clone(), 0.5);
        medians.push(m);
        let x = percentile(speed, 0.5);
        let rounds = (x * m / sc.run.dt) as usize;
        let floor = percentile((0..5).map(|_| socket_floor(5, rounds)).collect(), 0.5);
        println!(
            "fly_load/lockstep_narrow_passage_5_px4 ({name}): median {m:.3} s wall (min {:.3}, max {:.3}), {x:.0}x real time over the whole flight (start-up, 1.6k formation steps, outputs); socket floor for {rounds} periods of 5 + 5 datagrams {floor:.3} s: {:.1}x the floor",
            percentile(walls.clone(), 0.0),
            percentile(walls, 1.0),
            m / floor
        );
        if shared {
            // Behind one port the SITL packs the five vehicles' frames into one datagram:
            // the floor of what this layout moves is nearer one datagram each way.
            let one = percentile((0..5).map(|_| socket_floor(1, rounds)).collect(), 0.5);
            println!(
                "  floor for {rounds} periods of 1 + 1 datagrams {one:.3} s: {:.1}x that floor",
                m / one
            );
        }
    }
    println!(
        "fly_load/lockstep_narrow_passage_5_px4: with faults / without = {:.2}",
        medians[1] / medians[0]
    );
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` passes nothing: then do nothing.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let seconds: f64 = std::env::var("FLY_LOAD_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0);
    // FLY_LOAD_ONLY=narrow|scale|realtime runs one part.
    let only = std::env::var("FLY_LOAD_ONLY").ok();
    let run = |part: &str| only.as_deref().is_none_or(|o| o == part);
    if run("narrow") {
        lockstep_narrow_passage(&root);
    }
    if run("scale") {
        lockstep_scale(&root);
    }
    if run("realtime") {
        load_100(&root, seconds);
    }
}
