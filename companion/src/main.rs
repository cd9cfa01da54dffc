//! `companion`: run the V-shape formation offline or against MAVLink vehicles.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use companion::simulate::simulate_to_dir;
use proto::Scenario;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

mod cli;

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
    /// Fly the course back and forth for hours (start -> goal -> start ...) and judge every
    /// stream's timing against the scenario's [soak] thresholds: exit 0 pass, 1 fail, 2 bad
    /// input.
    Soak(Box<cli::soak::SoakArgs>),
    /// Listen to MAVLink links without commanding anything and judge every stream's timing
    /// (a GCS heartbeat only with --heartbeat): exit 0 pass, 1 fail, 2 bad input.
    Monitor(cli::monitor::MonitorArgs),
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
    /// Output directory: trajectory.csv, metrics.csv, summary.json, flight.tlog, timing.json,
    /// timing.jsonl.
    #[arg(long, default_value = "out/fly")]
    out: PathBuf,
    #[command(flatten)]
    flight: cli::flight::FlightArgs,
}

/// Exit codes: 0 the goal was reached safely (no pair inside r_a after the start, no obstacle
/// entered), 1 it was not reached, 2 bad input or a start-up failure, 3 reached but unsafe,
/// 130 interrupted.
const EXIT_NOT_REACHED: u8 = 1;
const EXIT_ERROR: u8 = 2;
const EXIT_UNSAFE: u8 = 3;

fn main() -> ExitCode {
    companion::console::init_logging();
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            companion::errln!("error: {e:#}");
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
            companion::outln!("{}", serde_json::to_string_pretty(&s)?);
            if !no_plots {
                report(&out).context("the run finished but its report failed")?;
            }
            Ok(match (s.reached_goal, s.safe) {
                (true, true) => ExitCode::SUCCESS,
                (true, false) => {
                    companion::errln!(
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
        Command::Soak(args) => cli::soak::soak(*args),
        Command::Monitor(args) => cli::monitor::monitor(args),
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
    companion::console::out(format_args!("{}", std::fs::read_to_string(&o.table_md)?));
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

/// `companion fly`: see [`EXIT_UNSAFE`] and the README for the exit codes.
fn fly(a: FlyArgs) -> Result<ExitCode> {
    use companion::fly::Outcome;
    let sc = Scenario::load(&a.scenario)?;
    let r = cli::flight::run_flight(a.flight.options(sc, a.out.clone())?)?;
    companion::outln!("{}", serde_json::to_string_pretty(&r.summary)?);
    if !a.flight.no_plots {
        report(&a.out).context("the flight finished but its report failed")?;
    }
    let safe = cli::flight::safe(&r);
    Ok(match r.outcome {
        Outcome::Reached | Outcome::Completed if safe => ExitCode::SUCCESS,
        Outcome::Reached | Outcome::Completed => {
            companion::errln!(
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
            companion::errln!("error: {why}");
            ExitCode::from(EXIT_ERROR)
        }
        Outcome::StepLimit => {
            companion::errln!(
                "flight ended after run.max_steps = {} steps without reaching the goal",
                r.summary.steps
            );
            ExitCode::from(EXIT_NOT_REACHED)
        }
        Outcome::Failed(why) | Outcome::VehicleLost(why) => {
            companion::errln!("flight ended early: {why}");
            ExitCode::from(EXIT_NOT_REACHED)
        }
    })
}
