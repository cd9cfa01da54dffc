//! `companion`: run the V-shape formation offline or against MAVLink vehicles.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use companion::simulate::simulate_to_dir;
use proto::Scenario;
#[cfg(feature = "sitl")]
use proto::flags;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "companion",
    version,
    about = "Self-reconfigurable V-shape formation controller for MAVLink vehicles"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fly the formation over MAVLink: against the vehicles the scenario lists, or with
    /// --sitl against the bundled simulated autopilots on loopback.
    Fly(Box<FlyArgs>),
    /// Run a scenario in the offline simulator (eq. 1 at dt) and write a run directory.
    Simulate {
        /// Scenario file (TOML).
        scenario: PathBuf,
        /// Output directory for trajectory.csv, metrics.csv and summary.json.
        #[arg(long)]
        out: PathBuf,
        /// Seed of the start sampling (overrides the file's run.seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Do not draw the figures and index.html into the run directory.
        #[arg(long)]
        no_plots: bool,
    },
    /// Draw the figures and index.html of a run directory (from `simulate` or `fly`).
    Report {
        /// Run directory holding trajectory.csv, metrics.csv, summary.json and scenario.toml.
        run_dir: PathBuf,
    },
    /// Run scenarios over many seeds on all cores; write table.md (Table I's layout), table.csv, runs.csv.
    Sweep {
        /// Scenario files, or directories whose *.toml files are all run.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Seeds per scenario.
        #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..))]
        seeds: u64,
        /// First seed; the runs use first_seed .. first_seed + seeds - 1.
        #[arg(long, default_value_t = 1)]
        first_seed: u64,
        /// Output directory (runs/<case>/seed-<k>/ and the tables).
        #[arg(long)]
        out: PathBuf,
        /// Sweep one parameter: NAME=START:STOP:STEP or NAME=V1,V2,... with NAME one of
        /// passage_width, d, n, alpha_deg.
        #[arg(long, value_name = "NAME=START:STOP:STEP")]
        vary: Option<companion::sweep::Vary>,
        /// Also draw every run's figures.
        #[arg(long)]
        plots: bool,
        /// Worker threads (default: one per core).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1024))]
        jobs: Option<u64>,
    },
}

#[derive(clap::Args)]
struct FlyArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Output directory: trajectory.csv, metrics.csv, summary.json, flight.tlog, timing.json.
    #[arg(long, default_value = "out/fly")]
    out: PathBuf,
    /// Start the bundled SITL in-process with the scenario's vehicles (real UDP on loopback).
    #[arg(long)]
    sitl: bool,
    /// Autopilot the bundled SITL imitates: px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    sitl_flavour: proto::autopilot::Flavour,
    /// Deterministic lock-step with the bundled SITL (it waits for each set-point).
    #[arg(long, requires = "sitl")]
    lockstep: bool,
    /// Sim seconds per wall second for the bundled SITL.
    #[arg(long, default_value_t = 1.0, requires = "sitl")]
    speedup: f64,
    /// Bundled SITL: ideal single-integrator vehicles (the paper's model).
    #[arg(long, requires = "sitl")]
    ideal: bool,
    /// Bundled SITL: probability that a datagram is lost.
    #[arg(long, default_value_t = 0.0, requires = "sitl")]
    loss: f64,
    /// Bundled SITL: added uniform jitter on every datagram (ms).
    #[arg(long, default_value_t = 0.0, requires = "sitl")]
    jitter_ms: f64,
    /// Bundled SITL: kill vehicle INDEX at sim time SECONDS (INDEX@SECONDS; repeatable).
    #[arg(long, value_name = "INDEX@SECONDS", requires = "sitl")]
    kill: Vec<String>,
    /// Bundled SITL: seconds from boot until the position estimate is ready (arming is
    /// refused before); the autopilot's own default when absent.
    #[arg(long, value_name = "SECONDS", requires = "sitl")]
    sitl_boot_delay: Option<f64>,
    /// Bundled SITL: all vehicles behind one UDP port, told apart by system id.
    #[arg(long, requires = "sitl")]
    sitl_shared_port: bool,
    /// MAVLink 2 signing key file (64 hex digits or 32 raw bytes): everything sent is signed
    /// and only correctly signed, fresh frames are accepted. Overrides the scenario's
    /// `mission.signing_key`; with --sitl the bundled SITL holds the same key.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
    /// Turn off, at connect, the streams the companion never reads (ATTITUDE,
    /// GLOBAL_POSITION_INT, SYS_STATUS, HOME_POSITION). Default: true with --sitl, false for
    /// real vehicles, whose link a ground station may share.
    #[arg(long, value_name = "BOOL")]
    quiet_streams: Option<bool>,
    /// Treat every vehicle as this autopilot instead of detecting it from HEARTBEAT.
    #[arg(long)]
    flavour: Option<proto::autopilot::Flavour>,
    /// Land every vehicle once the leader reached the goal.
    #[arg(long)]
    land: bool,
    /// Seed of the start positions (overrides the file's run.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Do not draw the figures and index.html into the output directory.
    #[arg(long)]
    no_plots: bool,
    /// With --sitl: no sockets; the companion and the simulated vehicles in one process on
    /// one virtual clock (deterministic, as fast as the host computes).
    #[arg(long, requires = "sitl")]
    in_memory: bool,
}

/// Exit codes: 0 the goal was reached safely (no pair inside r_a after the start, no obstacle
/// entered), 1 it was not reached, 2 bad input or a start-up failure, 3 reached but unsafe,
/// 130 interrupted.
const EXIT_NOT_REACHED: u8 = 1;
const EXIT_ERROR: u8 = 2;
const EXIT_UNSAFE: u8 = 3;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(EXIT_ERROR)
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Simulate {
            scenario,
            out,
            seed,
            no_plots,
        } => {
            let sc = Scenario::load(&scenario)?;
            let seed = seed.unwrap_or(sc.run.seed);
            let t0 = Instant::now();
            let s = simulate_to_dir(&sc, seed, &out, || t0.elapsed().as_secs_f64())?;
            tracing::info!(
                scenario = %sc.name, seed, reached_goal = s.reached_goal, steps = s.steps,
                min_pair_distance_after_start = s.min_pair_distance_after_start,
                collisions = s.collisions, out = %out.display(), "run finished"
            );
            println!("{}", serde_json::to_string_pretty(&s)?);
            if !no_plots {
                report(&out).context("the run finished but its report failed")?;
            }
            Ok(match (s.reached_goal, s.safe) {
                (true, true) => ExitCode::SUCCESS,
                (true, false) => {
                    eprintln!(
                        "the leader reached the goal, but the run was not safe: {} collision(s), closest pair after the start {:.3} m (r_a {}), least obstacle clearance {:.3} m",
                        s.collisions,
                        s.min_pair_distance_after_start,
                        s.r_a,
                        s.min_obstacle_clearance
                    );
                    ExitCode::from(EXIT_UNSAFE)
                }
                (false, _) => ExitCode::from(EXIT_NOT_REACHED),
            })
        }
        Command::Fly(args) => fly(*args),
        Command::Report { run_dir } => {
            report(&run_dir)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Sweep {
            inputs,
            seeds,
            first_seed,
            out,
            vary,
            plots,
            jobs,
        } => {
            let cfg = companion::sweep::SweepConfig {
                inputs,
                seeds,
                first_seed,
                out,
                vary,
                plots,
            };
            sweep(&cfg, jobs)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// Runs a sweep on `jobs` threads (all cores by default) and prints its table.
fn sweep(cfg: &companion::sweep::SweepConfig, jobs: Option<u64>) -> Result<()> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.map_or(0, |j| j as usize))
        .build()
        .context("cannot start the sweep's threads")?;
    let o = pool.install(|| companion::sweep::run_sweep(cfg))?;
    tracing::info!(
        runs = o.runs.len(), cases = o.cases.len(), seconds = o.wall_time_s,
        table = %o.table_md.display(), "sweep finished"
    );
    print!("{}", std::fs::read_to_string(&o.table_md)?);
    Ok(())
}

/// Draws the report of `run_dir` and says where it is.
fn report(run_dir: &std::path::Path) -> Result<()> {
    let t0 = Instant::now();
    let r = companion::report::write_report(run_dir)
        .with_context(|| format!("cannot report on {}", run_dir.display()))?;
    tracing::info!(
        index = %r.index.display(), figures = r.figures.len(),
        seconds = t0.elapsed().as_secs_f64(), "report written"
    );
    Ok(())
}

#[cfg(feature = "sitl")]
fn parse_kill(s: &str) -> Result<(usize, std::time::Duration)> {
    let (i, t) = s
        .split_once('@')
        .with_context(|| format!("--kill {s}: expected INDEX@SECONDS"))?;
    let i: usize = i
        .parse()
        .with_context(|| format!("--kill {s}: bad vehicle index"))?;
    let t: f64 = t.parse().with_context(|| format!("--kill {s}: bad time"))?;
    Ok((i, flags::seconds("--kill", t, MAX_SIM_SECONDS)?))
}

/// Longest sim time a flag may name (a week).
#[cfg(feature = "sitl")]
const MAX_SIM_SECONDS: f64 = 7.0 * 86_400.0;

#[cfg(feature = "sitl")]
fn sitl_options(a: &FlyArgs) -> Result<Option<companion::fly::SitlOptions>> {
    if !a.sitl {
        return Ok(None);
    }
    let mut o = companion::fly::SitlOptions::new(a.sitl_flavour);
    o.lockstep = a.lockstep;
    o.speedup = flags::positive("--speedup", a.speedup, 10_000.0)?;
    o.ideal = a.ideal;
    o.faults.loss = flags::probability("--loss", a.loss)?;
    o.faults.jitter = flags::millis("--jitter-ms", a.jitter_ms, 10_000.0)?;
    o.kill = a
        .kill
        .iter()
        .map(|k| parse_kill(k))
        .collect::<Result<_>>()?;
    o.shared_port = a.sitl_shared_port;
    o.boot_delay = a
        .sitl_boot_delay
        .map(|s| flags::seconds("--sitl-boot-delay", s, 3600.0))
        .transpose()?;
    Ok(Some(o))
}

/// The flight's signing key: the flag's file, else the scenario's.
fn signing_key(a: &FlyArgs, sc: &Scenario) -> Result<Option<proto::signing::Key>> {
    use proto::signing::Key;
    if let Some(p) = &a.signing_key {
        return Ok(Some(Key::load(p).context("--signing-key")?));
    }
    match sc.signing_key_file() {
        Some(p) => Ok(Some(Key::load(&p).with_context(|| {
            format!("{}: field `mission.signing_key`", sc.source.display())
        })?)),
        None => Ok(None),
    }
}

/// `companion fly`: see [`EXIT_UNSAFE`] and the README for the exit codes.
fn fly(a: FlyArgs) -> Result<ExitCode> {
    use companion::fly::Outcome;
    let sc = Scenario::load(&a.scenario)?;
    let seed = a.seed.unwrap_or(sc.run.seed);
    let mut opts = companion::fly::FlyOptions::new(sc, seed, a.out.clone());
    opts.land = a.land;
    opts.flavour = a.flavour;
    opts.quiet_streams = a.quiet_streams;
    opts.signing_key = signing_key(&a, &opts.scenario)?;
    #[cfg(feature = "sitl")]
    {
        opts.sitl = sitl_options(&a)?;
        if let Some(s) = &mut opts.sitl {
            s.signing_key = opts.signing_key.clone();
        }
        opts.in_memory = a.in_memory;
    }
    #[cfg(not(feature = "sitl"))]
    anyhow::ensure!(
        !a.sitl,
        "--sitl: this build has no bundled SITL (it was built without the `sitl` feature)"
    );
    let rt = companion::fly::driver::runtime(&opts).context("cannot start the async runtime")?;
    let r = rt.block_on(companion::fly::fly(opts))?;
    #[cfg(feature = "sitl")]
    if let Some(s) = &r.sitl {
        tracing::info!(
            sim_time_s = s.sim_time_s,
            collisions = s.collisions.len(),
            min_pair_distance_m = s.min_pair_distance_m,
            min_obstacle_clearance_m = s.min_obstacle_clearance_m,
            "bundled SITL finished"
        );
    }
    println!("{}", serde_json::to_string_pretty(&r.summary)?);
    if !a.no_plots {
        report(&a.out).context("the flight finished but its report failed")?;
    }
    #[cfg(feature = "sitl")]
    let safe = r.summary.safe && r.sitl.as_ref().is_none_or(|s| s.collisions.is_empty());
    #[cfg(not(feature = "sitl"))]
    let safe = r.summary.safe;
    Ok(match r.outcome {
        Outcome::Reached if safe => ExitCode::SUCCESS,
        Outcome::Reached => {
            eprintln!(
                "the leader reached the goal, but the flight was not safe: {} collision(s) in telemetry, closest pair after the start {:.3} m (r_a {}), least obstacle clearance {:.3} m",
                r.summary.collisions,
                r.summary.min_pair_distance_after_start,
                r.summary.r_a,
                r.summary.min_obstacle_clearance
            );
            ExitCode::from(EXIT_UNSAFE)
        }
        Outcome::Interrupted => ExitCode::from(130),
        Outcome::Failed(why) if r.summary.steps == 0 => {
            eprintln!("error: {why}");
            ExitCode::from(EXIT_ERROR)
        }
        Outcome::StepLimit => {
            eprintln!(
                "flight ended after run.max_steps = {} steps without reaching the goal",
                r.summary.steps
            );
            ExitCode::from(EXIT_NOT_REACHED)
        }
        Outcome::Failed(why) | Outcome::VehicleLost(why) => {
            eprintln!("flight ended early: {why}");
            ExitCode::from(EXIT_NOT_REACHED)
        }
    })
}
