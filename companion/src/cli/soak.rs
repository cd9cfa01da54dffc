//! `companion soak`: the formation flies the course back and forth for hours, and its message
//! timing is judged against the scenario's `[soak]` thresholds.

use super::flight::{FlightArgs, MAX_SIM_SECONDS, run_flight, safe};
use anyhow::Result;
use companion::fly::{Outcome, SoakRun};
use proto::Scenario;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(clap::Args)]
pub struct SoakArgs {
    /// Scenario file (TOML); its `[soak]` section holds the thresholds.
    scenario: PathBuf,
    /// How long the formation flies, on the flight's clock (sim time with --sitl): e.g. 2h,
    /// 90m, 600s. The scenario's `soak.duration_s` when absent.
    #[arg(long, value_parser = parse_duration)]
    duration: Option<Duration>,
    /// Round trips (start -> goal -> start) after which the soak ends; 0: no limit. The
    /// scenario's `soak.laps` when absent.
    #[arg(long)]
    laps: Option<u64>,
    /// Output directory: timing.jsonl (a line per window), timing.json (the run and the
    /// verdict), the rotated .tlog files, a decimated trajectory.csv, metrics.csv, summary.json.
    #[arg(long, default_value = "out/soak")]
    out: PathBuf,
    #[command(flatten)]
    flight: FlightArgs,
}

pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let d = match s.parse::<f64>() {
        Ok(secs) if secs.is_finite() && secs > 0.0 => Duration::from_secs_f64(secs),
        Ok(_) => return Err(format!("`{s}` must be a positive time")),
        Err(_) => humantime::parse_duration(s)
            .map_err(|e| format!("`{s}` is not a time such as 2h, 90m or 600s: {e}"))?,
    };
    if d.is_zero() || d.as_secs_f64() > MAX_SIM_SECONDS {
        return Err(format!("`{s}` must be more than 0 and at most a week"));
    }
    Ok(d)
}

/// Exit code 0: the soak flew its time (or was stopped) and every threshold passed; 1: a
/// threshold failed, the flight was unsafe, or it ended early; 2 (from the caller): bad input
/// or a start-up failure.
pub fn soak(a: SoakArgs) -> Result<ExitCode> {
    let sc = Scenario::load(&a.scenario)?;
    let run = SoakRun {
        duration: a.duration.unwrap_or(sc.soak.duration),
        laps: a.laps.unwrap_or(sc.soak.laps),
    };
    let mut opts = a.flight.options(sc, a.out.clone())?;
    opts.soak = Some(run);
    let r = run_flight(opts)?;
    if let Outcome::Failed(why) = &r.outcome
        && r.summary.steps == 0
    {
        companion::errln!("error: {why}");
        return Ok(ExitCode::from(2));
    }
    let mut pass = true;
    let laps = r.legs as f64 / 2.0;
    companion::outln!(
        "soak: {:.0} s of formation flight, {laps:.1} laps, {}",
        r.summary.sim_time_s,
        match &r.outcome {
            Outcome::Completed => "completed".to_owned(),
            Outcome::Interrupted => "stopped by Ctrl-C".to_owned(),
            o => {
                pass = false;
                format!("FAIL ended early: {o:?}")
            }
        }
    );
    if !safe(&r) {
        pass = false;
        companion::outln!(
            "FAIL safety: closest pair after the start {:.3} m (r_a {}), {} collision(s), least obstacle clearance {:.3} m",
            r.summary.min_pair_distance_after_start,
            r.summary.r_a,
            r.summary.collisions,
            r.summary.min_obstacle_clearance
        );
    }
    if let Some(v) = &r.verdict {
        for l in v.lines() {
            companion::outln!("{l}");
        }
        pass &= v.pass;
    }
    companion::outln!(
        "{}: {}",
        if pass { "PASS" } else { "FAIL" },
        a.out.join("timing.json").display()
    );
    if !a.flight.no_plots {
        crate::report(&a.out)?;
    }
    Ok(if pass {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
