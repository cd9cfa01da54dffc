//! `companion`: run the V-shape formation offline or against MAVLink vehicles.

use anyhow::Result;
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
            Ok(if s.reached_goal {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_NOT_REACHED)
            })
        }
    }
}
