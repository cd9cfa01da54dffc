//! `sitl-sim`: N simulated PX4 or ArduPilot vehicles on UDP. See `docs/sitl.md`.

use anyhow::{Context, Result, bail};
use clap::Parser;
use proto::Scenario;
use proto::autopilot::Flavour;
use sitl_sim::driver::RemotePlan;
use sitl_sim::{FaultSpec, Sim, SimConfig, TimeMode};
use std::net::IpAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Simulated PX4 / ArduPilot vehicles speaking MAVLink 2 over UDP"
)]
struct Args {
    /// Number of vehicles (default: the scenario's n, else 1).
    #[arg(long)]
    vehicles: Option<usize>,
    /// px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    flavour: Flavour,
    /// Scenario file: spawn points, obstacles and r_a.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Run K times faster than real time (every rate and timeout runs on sim time). With
    /// --lockstep: the most the clock may run ahead of real time.
    #[arg(long)]
    speedup: Option<f64>,
    /// Advance the clock only when every controlled vehicle has answered its latest
    /// LOCAL_POSITION_NED (echoing its time_boot_ms in the set-point).
    #[arg(long)]
    lockstep: bool,
    /// Lock-step: wall-clock ms to wait for an answer before advancing anyway.
    #[arg(long, default_value_t = 250)]
    lockstep_timeout_ms: u64,
    /// Address to bind.
    #[arg(long, default_value = "127.0.0.1")]
    bind_host: IpAddr,
    /// Port of vehicle 0 (vehicle i: base + i * stride); 0 for ephemeral ports. Default:
    /// the autopilot's convention (PX4 14580; ArduPilot ephemeral).
    #[arg(long)]
    bind_base: Option<u16>,
    /// Where vehicle 0 sends until a client talks to it (PX4 14540, ArduPilot 14550).
    #[arg(long)]
    remote_base: Option<u16>,
    /// Port step between vehicles (PX4 1, ArduPilot 10).
    #[arg(long)]
    port_stride: Option<u16>,
    #[arg(long, default_value = "127.0.0.1")]
    remote_host: IpAddr,
    /// Do not send anything before a client talks to a vehicle.
    #[arg(long)]
    no_remote: bool,
    /// All vehicles behind this one port (as a router does), told apart by system id.
    #[arg(long)]
    shared_port: Option<u16>,
    /// Seconds from boot until arming is allowed (PX4 default 3.5, ArduPilot 5; the real
    /// ArduPilot takes about 40).
    #[arg(long)]
    boot_delay: Option<f64>,
    /// Velocity response time constant (s); 0 makes an ideal single integrator.
    #[arg(long)]
    tau: Option<f64>,
    /// Acceleration limit (m/s^2; "inf" for none).
    #[arg(long)]
    accel_max: Option<f64>,
    /// Horizontal speed limit (m/s).
    #[arg(long)]
    v_max: Option<f64>,
    /// Physics step (ms).
    #[arg(long, default_value_t = 2.5)]
    physics_ms: f64,
    /// Home of the formation origin: latitude, longitude (deg) and altitude (m AMSL).
    #[arg(long, num_args = 3, value_names = ["LAT", "LON", "ALT"], allow_negative_numbers = true)]
    home: Option<Vec<f64>>,
    /// Seed of the start positions (when the scenario lists none) and of the link faults
    /// (default: the scenario's run.seed, else 1).
    #[arg(long)]
    seed: Option<u64>,
    /// Packet loss probability on every link.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Added one-way latency (ms, sim time).
    #[arg(long, default_value_t = 0.0)]
    latency_ms: f64,
    /// Uniform jitter on top of the latency (ms).
    #[arg(long, default_value_t = 0.0)]
    jitter_ms: f64,
    /// Duplication probability.
    #[arg(long, default_value_t = 0.0)]
    duplicate: f64,
    /// Reordering probability.
    #[arg(long, default_value_t = 0.0)]
    reorder: f64,
    /// Link down for all vehicles during FROM:TO seconds of sim time.
    #[arg(long, value_name = "FROM:TO")]
    link_down: Option<String>,
    /// Per-vehicle faults as JSON, e.g. `2={"loss":0.1,"die_at":30}` (fields as in FaultSpec;
    /// unspecified ones are 0). Repeatable.
    #[arg(long = "vehicle-faults", value_name = "I=JSON")]
    vehicle_faults: Vec<String>,
    /// Vehicle I dies (all its traffic stops) at T seconds of sim time: `I@T`. Repeatable.
    #[arg(long = "kill", value_name = "I@T")]
    kill: Vec<String>,
    /// Stop after this many seconds of sim time.
    #[arg(long)]
    duration: Option<f64>,
    /// Where to write the run summary (collisions, counters) at exit.
    #[arg(long, default_value = "sitl-summary.json")]
    summary: PathBuf,
}

fn secs(v: f64, what: &str) -> Result<Duration> {
    Duration::try_from_secs_f64(v)
        .with_context(|| format!("{what} must be a non-negative number of seconds (got {v})"))
}

fn build(args: &Args) -> Result<SimConfig> {
    let mut cfg = match &args.scenario {
        Some(p) => {
            let s = Scenario::load(p)?;
            let seed = args.seed.unwrap_or(s.run.seed);
            let c = SimConfig::from_scenario_seeded(args.flavour, &s, seed)?;
            if let Some(n) = args.vehicles
                && n != s.n
            {
                bail!("--vehicles {n} disagrees with the scenario's n = {}", s.n);
            }
            c
        }
        None => SimConfig::new(args.flavour, args.vehicles.unwrap_or(1)),
    };
    cfg.bind_host = args.bind_host;
    if let Some(b) = args.bind_base {
        cfg.bind_base = (b != 0).then_some(b);
    }
    if let Some(s) = args.port_stride {
        cfg.port_stride = s;
        if let Some(r) = &mut cfg.remote {
            r.stride = s;
        }
    }
    if let Some(r) = args.remote_base {
        let stride = args.port_stride.unwrap_or(cfg.port_stride);
        cfg.remote = Some(RemotePlan {
            host: args.remote_host,
            base: r,
            stride,
            cap: None,
        });
    }
    if let Some(r) = &mut cfg.remote {
        r.host = args.remote_host;
    }
    if args.no_remote {
        cfg.remote = None;
    }
    cfg.shared_port = args.shared_port;
    if let Some(b) = args.boot_delay {
        cfg.boot_delay = Some(secs(b, "--boot-delay")?);
    }
    if args.tau.is_some() || args.accel_max.is_some() {
        let tau = args.tau.unwrap_or(0.5);
        let a = args.accel_max.unwrap_or(3.0);
        if !(tau >= 0.0 && tau.is_finite()) {
            bail!("--tau must be a number of seconds >= 0 (got {tau})");
        }
        if a.is_nan() || a <= 0.0 {
            bail!("--accel-max must be > 0 (got {a})");
        }
        cfg.model = if tau == 0.0 {
            sitl_sim::ModelParams::ideal(cfg.model.v_max_h)
        } else {
            sitl_sim::ModelParams {
                horizontal: sitl_sim::Response::first_order(tau, a),
                ..cfg.model
            }
        };
    }
    if let Some(v) = args.v_max {
        if !(v > 0.0 && v.is_finite()) {
            bail!("--v-max must be > 0 (got {v})");
        }
        cfg.model.v_max_h = v;
    }
    cfg.physics_dt = secs(args.physics_ms / 1000.0, "--physics-ms")?;
    if let Some(h) = &args.home {
        cfg.home = sitl_sim::GeoPoint {
            lat_deg: h[0],
            lon_deg: h[1],
            alt_m: h[2],
        };
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    cfg.faults = FaultSpec {
        loss: args.loss,
        latency: secs(args.latency_ms / 1000.0, "--latency-ms")?,
        jitter: secs(args.jitter_ms / 1000.0, "--jitter-ms")?,
        duplicate: args.duplicate,
        reorder: args.reorder,
        link_down: match &args.link_down {
            Some(s) => {
                let (a, b) = s
                    .split_once(':')
                    .context("--link-down takes FROM:TO seconds")?;
                Some((
                    secs(a.trim().parse()?, "--link-down")?,
                    secs(b.trim().parse()?, "--link-down")?,
                ))
            }
            None => None,
        },
        die_at: None,
    };
    for vf in &args.vehicle_faults {
        let (i, json) = vf
            .split_once('=')
            .context("--vehicle-faults takes I=JSON")?;
        let i: usize = i
            .trim()
            .parse()
            .context("--vehicle-faults: bad vehicle index")?;
        let f: FaultSpec = serde_json::from_str(json)
            .with_context(|| format!("--vehicle-faults {i}: bad JSON"))?;
        cfg.vehicle_faults.push((i, f));
    }
    for k in &args.kill {
        let (i, t) = k.split_once('@').context("--kill takes I@SECONDS")?;
        let i: usize = i.trim().parse().context("--kill: bad vehicle index")?;
        let t = secs(t.trim().parse()?, "--kill")?;
        match cfg.vehicle_faults.iter_mut().find(|(j, _)| *j == i) {
            Some((_, f)) => f.die_at = Some(t),
            None => {
                let mut f = cfg.faults.clone();
                f.die_at = Some(t);
                cfg.vehicle_faults.push((i, f));
            }
        }
    }
    cfg.time = if args.lockstep {
        TimeMode::Lockstep {
            timeout: Duration::from_millis(args.lockstep_timeout_ms),
            pace: args.speedup,
        }
    } else {
        TimeMode::RealTime {
            speedup: args.speedup.unwrap_or(1.0),
        }
    };
    if let Some(d) = args.duration {
        cfg.stop_at = Some(secs(d, "--duration")?);
    }
    Ok(cfg)
}

#[tokio::main]
async fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let cfg = build(&args)?;
    let mut sim = Sim::spawn(cfg).await.context("starting the simulator")?;
    print!("{}", sim.ports());
    use std::io::Write;
    std::io::stdout().flush().ok();
    // Ends at --duration (sim time) or on Ctrl-C, whichever comes first.
    let finished = tokio::select! {
        s = sim.wait() => Some(s),
        r = tokio::signal::ctrl_c() => {
            r.context("waiting for Ctrl-C")?;
            None
        }
    };
    let summary = match finished {
        Some(s) => s,
        None => sim.stop().await,
    };
    let json = serde_json::to_string_pretty(&summary)?;
    std::fs::write(&args.summary, json + "\n")
        .with_context(|| format!("writing the summary to {}", args.summary.display()))?;
    tracing::info!(
        collisions = summary.collision_count,
        min_pair_distance = summary.min_pair_distance_m,
        sim_time = summary.sim_time_s,
        "summary written to {}",
        args.summary.display()
    );
    Ok(())
}
