//! `companion monitor`: passive timing statistics of MAVLink links.

use super::soak::parse_duration;
use anyhow::{Context, Result};
use companion::monitor::driver::{MonitorOptions, monitor as run_monitor};
use proto::Scenario;
use proto::endpoint::Endpoint;
use proto::scenario::Soak;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(clap::Args)]
pub struct MonitorArgs {
    /// Links to listen on: `udpin:ADDR:PORT` (bind there; a vehicle or a router sends to us)
    /// or `udpout:ADDR:PORT` (the vehicle's port; we send it heartbeats with --heartbeat).
    #[arg(required = true, value_name = "URL")]
    urls: Vec<String>,
    /// Stop after this long (wall time), e.g. 10m, 2h; otherwise at Ctrl-C.
    #[arg(long, value_parser = parse_duration)]
    duration: Option<Duration>,
    /// Send a GCS heartbeat to every link each second (some autopilots only stream to a
    /// ground station they hear). Nothing else is ever sent.
    #[arg(long)]
    heartbeat: bool,
    /// Scenario whose `[soak]` section gives the windows and thresholds (defaults otherwise).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Output directory: timing.jsonl, timing.json (with the verdict), monitor.tlog.
    #[arg(long, default_value = "out/monitor")]
    out: PathBuf,
}

/// Exit code 0: every threshold passed; 1: one failed; 2 (from the caller): bad input.
pub fn monitor(a: MonitorArgs) -> Result<ExitCode> {
    let soak = match &a.scenario {
        Some(p) => Scenario::load(p)?.soak,
        None => Soak::defaults(),
    };
    let endpoints = a
        .urls
        .iter()
        .map(|u| u.parse::<Endpoint>().with_context(|| format!("link `{u}`")))
        .collect::<Result<Vec<_>>>()?;
    let opts = MonitorOptions {
        endpoints,
        duration: a.duration,
        heartbeat: a.heartbeat,
        soak,
        out: a.out.clone(),
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let r = rt.block_on(run_monitor(opts))?;
    let senders = r.run.sources.len();
    let frames: u64 = r.run.sources.iter().map(|s| s.frames).sum();
    companion::outln!(
        "monitor: {:.0} s, {senders} sender(s), {frames} frames, CPU {}",
        r.wall_s,
        r.cpu_s.map_or("-".into(), |c| format!(
            "{c:.2} s ({:.2} % of a core)",
            100.0 * c / r.wall_s.max(1e-9)
        ))
    );
    for l in r.verdict.lines() {
        companion::outln!("{l}");
    }
    companion::outln!(
        "{}: {}",
        if r.verdict.pass { "PASS" } else { "FAIL" },
        a.out.join("timing.json").display()
    );
    Ok(if r.verdict.pass {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
