//! `companion`: run the V-shape formation offline or against MAVLink vehicles.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use companion::simulate::simulate_to_dir;
use proto::Scenario;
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
        #[arg(long)]
        jobs: Option<usize>,
    },
}

/// Exit codes: 0 the goal was reached, 1 it was not, 2 bad input or an error.
const EXIT_NOT_REACHED: u8 = 1;
const EXIT_ERROR: u8 = 2;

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
            Ok(if s.reached_goal {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_NOT_REACHED)
            })
        }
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
fn sweep(cfg: &companion::sweep::SweepConfig, jobs: Option<usize>) -> Result<()> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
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
