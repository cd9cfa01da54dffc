//! `sitl-sim`: N simulated PX4 or ArduPilot vehicles on UDP. See `docs/sitl.md`.

use anyhow::{Context, Result, bail};
use clap::Parser;
use proto::Scenario;
use proto::autopilot::Flavour;
use proto::flags::{millis, positive, probability, seconds, within};
use proto::signing::Key;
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
    /// In real time, keep every vehicle's streams on one schedule, so that a period's
    /// telemetry of the whole fleet comes as one burst. By default each vehicle sends on its
    /// own phase, drawn from the seed, as independent autopilots do.
    #[arg(long)]
    aligned_streams: bool,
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
    /// MAVLink 2 signing key file (64 hex digits or 32 raw bytes): every vehicle signs what it
    /// sends and acts only on correctly signed, fresh frames. Overrides the scenario's
    /// `mission.signing_key`.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
    /// Where to write the run summary (collisions, counters) at exit.
    #[arg(long, default_value = "sitl-summary.json")]
    summary: PathBuf,
}

/// The longest sim time a flag may name: a week.
const MAX_SIM_SECONDS: f64 = 7.0 * 86_400.0;

fn build(args: &Args) -> Result<SimConfig> {
    let mut cfg = match &args.scenario {
        Some(p) => {
            let s = Scenario::load(p)?;
            let seed = args.seed.unwrap_or(s.run.seed);
            let mut c = SimConfig::from_scenario_seeded(args.flavour, &s, seed)?;
            if let Some(k) = s.signing_key_file() {
                c.signing_key = Some(Key::load(&k).with_context(|| {
                    format!("{}: field `mission.signing_key`", s.source.display())
                })?);
            }
            if let Some(n) = args.vehicles
                && n != s.n
            {
                bail!("--vehicles {n} disagrees with the scenario's n = {}", s.n);
            }
            c
        }
        None => SimConfig::new(args.flavour, args.vehicles.unwrap_or(1)),
    };
    if let Some(k) = &args.signing_key {
        cfg.signing_key = Some(Key::load(k).context("--signing-key")?);
    }
    cfg.bind_host = args.bind_host;
    if let Some(b) = args.bind_base {
        cfg.bind_base = (b != 0).then_some(b);
    }
    if let Some(s) = args.port_stride {
        if s == 0 && cfg.origins.len() > 1 && args.shared_port.is_none() && cfg.bind_base.is_some()
        {
            bail!(
                "--port-stride 0 would bind every vehicle to one port: give a stride of 1 or more, or put them behind one port with --shared-port"
            );
        }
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
    if args.aligned_streams {
        cfg.stream_phases = sitl_sim::StreamPhases::Aligned;
    }
    if let Some(b) = args.boot_delay {
        cfg.boot_delay = Some(seconds("--boot-delay", b, 3600.0)?);
    }
    if args.tau.is_some() || args.accel_max.is_some() {
        let tau = seconds("--tau", args.tau.unwrap_or(0.5), 60.0)?.as_secs_f64();
        let a = args.accel_max.unwrap_or(3.0);
        let a = if a == f64::INFINITY {
            a
        } else {
            positive("--accel-max", a, 1e3)?
        };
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
        cfg.model.v_max_h = positive("--v-max", v, 100.0)?;
    }
    positive("--physics-ms", args.physics_ms, 100.0)?;
    cfg.physics_dt = millis("--physics-ms", args.physics_ms, 100.0)?;
    if let Some(h) = &args.home {
        cfg.home = sitl_sim::GeoPoint {
            lat_deg: within("--home latitude", h[0], -90.0, 90.0)?,
            lon_deg: within("--home longitude", h[1], -180.0, 180.0)?,
            alt_m: within("--home altitude", h[2], -500.0, 10_000.0)?,
        };
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    cfg.faults = FaultSpec {
        loss: probability("--loss", args.loss)?,
        latency: millis("--latency-ms", args.latency_ms, 60_000.0)?,
        jitter: millis("--jitter-ms", args.jitter_ms, 60_000.0)?,
        duplicate: probability("--duplicate", args.duplicate)?,
        reorder: probability("--reorder", args.reorder)?,
        link_down: match &args.link_down {
            Some(s) => {
                let (a, b) = s
                    .split_once(':')
                    .context("--link-down takes FROM:TO seconds")?;
                let n = |v: &str| {
                    v.trim()
                        .parse::<f64>()
                        .with_context(|| format!("--link-down {s}: `{v}` is not a number"))
                };
                Some((
                    seconds("--link-down", n(a)?, MAX_SIM_SECONDS)?,
                    seconds("--link-down", n(b)?, MAX_SIM_SECONDS)?,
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
        let t: f64 = t
            .trim()
            .parse()
            .with_context(|| format!("--kill {k}: `{t}` is not a number of seconds"))?;
        let t = seconds("--kill", t, MAX_SIM_SECONDS)?;
        match cfg.vehicle_faults.iter_mut().find(|(j, _)| *j == i) {
            Some((_, f)) => f.die_at = Some(t),
            None => {
                let mut f = cfg.faults.clone();
                f.die_at = Some(t);
                cfg.vehicle_faults.push((i, f));
            }
        }
    }
    let speedup = args
        .speedup
        .map(|k| positive("--speedup", k, 10_000.0))
        .transpose()?;
    cfg.time = if args.lockstep {
        TimeMode::Lockstep {
            timeout: Duration::from_millis(args.lockstep_timeout_ms.clamp(1, 60_000)),
            pace: speedup,
        }
    } else {
        TimeMode::RealTime {
            speedup: speedup.unwrap_or(1.0),
        }
    };
    if let Some(d) = args.duration {
        cfg.stop_at = Some(seconds("--duration", d, MAX_SIM_SECONDS)?);
    }
    cfg.check()?;
    Ok(cfg)
}

/// Exit codes: 0 a clean run, 2 bad input (a flag, the scenario, a port), 1 a failure while
/// running.
const EXIT_BAD_INPUT: u8 = 2;
const EXIT_FAILED: u8 = 1;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // A line that cannot be written is dropped rather than reported with a panicking
        // `eprintln!`: a closed stderr must not stop the vehicles mid-run.
        .log_internal_errors(false)
        .init();
    let args = Args::parse();
    // Everything the run needs is checked before it starts: the settings, and that the
    // summary can be written.
    let prepared = build(&args).and_then(|cfg| {
        let file = std::fs::File::create(&args.summary)
            .with_context(|| format!("--summary: cannot create {}", args.summary.display()))?;
        Ok((cfg, file))
    });
    let (cfg, file) = match prepared {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e:#}");
            return std::process::ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    let rt = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return std::process::ExitCode::from(EXIT_FAILED);
        }
    };
    match rt.block_on(run(&args, cfg, file)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(RunError::BadInput(e)) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(EXIT_BAD_INPUT)
        }
        Err(RunError::Failed(e)) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(EXIT_FAILED)
        }
    }
}

enum RunError {
    /// A port that cannot be bound: the user's to fix.
    BadInput(anyhow::Error),
    Failed(anyhow::Error),
}

async fn run(args: &Args, cfg: SimConfig, file: std::fs::File) -> Result<(), RunError> {
    let mut sim = Sim::spawn(cfg)
        .await
        .map_err(|e| RunError::BadInput(e.into()))?;
    print!("{}", sim.ports());
    use std::io::Write;
    std::io::stdout().flush().ok();
    // Ends at --duration (sim time) or on Ctrl-C, whichever comes first.
    let finished = tokio::select! {
        s = sim.wait() => Some(s),
        r = tokio::signal::ctrl_c() => {
            r.context("waiting for Ctrl-C").map_err(RunError::Failed)?;
            None
        }
    };
    let summary = match finished {
        Some(s) => s,
        None => sim.stop().await,
    };
    let mut out = std::io::BufWriter::new(file);
    serde_json::to_writer_pretty(&mut out, &summary)
        .map_err(anyhow::Error::from)
        .and_then(|()| writeln!(out).map_err(anyhow::Error::from))
        .and_then(|()| out.flush().map_err(anyhow::Error::from))
        .with_context(|| format!("writing the summary to {}", args.summary.display()))
        .map_err(RunError::Failed)?;
    tracing::info!(
        collisions = summary.collision_count,
        min_pair_distance = summary.min_pair_distance_m,
        sim_time = summary.sim_time_s,
        "summary written to {}",
        args.summary.display()
    );
    Ok(())
}
