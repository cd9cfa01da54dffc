//! What a flight leaves behind, whichever driver flew it (UDP or in memory): the run
//! directory of `simulate` from the core's samples, the .tlog, timing.jsonl (a line per
//! window) and timing.json (the whole run; with a soak's verdict).

use super::event::{Event, Outcome};
use super::flight::FlightCore;
use super::routing::RouteStats;
use super::timing::VehicleTiming;
use super::tlog::Tlog;
use crate::metrics::{RunEnd, Summary};
use crate::output::{RunWriter, write_json_compact};
use crate::timing::RunTiming;
use crate::timing::log::{Progress, WindowLog, rss_kib};
use crate::timing::verdict::Verdict;
use anyhow::{Context, Result};
use proto::Scenario;
use proto::signing::SigningStats;
use proto::wire::WireStats;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Events kept in memory for the caller (tests read them); later ones are only logged.
const EVENTS_KEPT: usize = 10_000;

pub struct FlightRecord {
    out: PathBuf,
    writer: RunWriter,
    tlog: Tlog,
    log: WindowLog,
    /// Write a trajectory row every this many steps (the metrics see every step).
    every: u64,
    closest: f64,
    steps: u64,
    /// Flight time of the last sample (s).
    last_t: f64,
    outcome: Option<Outcome>,
    /// Every event but the samples and windows, in order, up to [`EVENTS_KEPT`].
    pub events: Vec<Event>,
}

impl FlightRecord {
    /// `soak`: the soak's record (rotated .tlog, decimated trajectory, a verdict);
    /// `latency_judged`: whether the flight clock is wall time, so the
    /// telemetry-to-set-point latency is judged.
    pub fn create(sc: &Scenario, out: &Path, soak: bool, latency_judged: bool) -> Result<Self> {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let writer = RunWriter::create(out, &sc.params, &sc.world, sc.goal, sc.run.start_window_s)?;
        crate::simulate::write_scenario_copy(sc, out)?;
        let (max, keep) = if soak {
            (sc.soak.tlog_max_bytes, sc.soak.tlog_keep)
        } else {
            (u64::MAX, 1)
        };
        let every = if soak {
            (sc.soak.trajectory_every.as_secs_f64() / sc.run.dt)
                .round()
                .max(1.0) as u64
        } else {
            1
        };
        Ok(Self {
            out: out.to_owned(),
            writer,
            tlog: Tlog::create(out, "flight", max, keep)?,
            log: WindowLog::create(out, &sc.soak, soak.then_some(latency_judged))?,
            every,
            closest: f64::INFINITY,
            steps: 0,
            last_t: 0.0,
            outcome: None,
            events: Vec::new(),
        })
    }

    /// Records one event: samples go to the run directory, windows to timing.jsonl, the rest
    /// to the log.
    pub fn on_event(&mut self, e: Event) -> Result<()> {
        match e {
            Event::Sample {
                step,
                t,
                vehicles,
                states,
                commands,
            } => {
                let m = self.writer.record_every(
                    step % self.every == 0,
                    step,
                    t,
                    vehicles.iter().copied(),
                    &states,
                    &commands,
                )?;
                self.closest = self.closest.min(m.min_pair_distance);
                self.steps = step;
                self.last_t = t;
            }
            Event::Window(w) => self.log.window(*w)?,
            e => {
                match &e {
                    Event::Failed(_) | Event::Left { .. } | Event::Unconfirmed { .. } => {
                        tracing::warn!("{e}")
                    }
                    Event::Finished(o) => self.outcome = Some(o.clone()),
                    // A soak's legs are counted, not kept: a day flies thousands.
                    Event::LegStarted { goal, .. } => {
                        self.writer.set_goal(*goal);
                        tracing::info!("{e}");
                        return Ok(());
                    }
                    Event::LegDone { .. } => {
                        self.log.progress.legs += 1;
                        tracing::info!("{e}");
                        return Ok(());
                    }
                    _ => tracing::info!("{e}"),
                }
                if self.events.len() < EVENTS_KEPT {
                    self.events.push(e);
                }
            }
        }
        Ok(())
    }

    pub fn progress(&self) -> &Progress {
        &self.log.progress
    }

    pub fn outcome(&self) -> Option<&Outcome> {
        self.outcome.as_ref()
    }

    pub fn closest_pair(&self) -> f64 {
        self.closest
    }

    /// Appends what the core recorded to the .tlog file.
    pub fn flush_tlog(&mut self, core: &mut FlightCore) -> Result<()> {
        if let Some(b) = core.tlog_bytes() {
            self.tlog.write(b)?;
            b.clear();
        }
        Ok(())
    }

    /// Writes summary.json and timing.json; `clock` names the flight clock ("wall", "sim",
    /// "virtual").
    pub fn finish(
        mut self,
        core: &mut FlightCore,
        scenario: &Scenario,
        seed: u64,
        clock: &str,
        wall_time_s: f64,
    ) -> Result<Finished> {
        self.flush_tlog(core)?;
        self.tlog.flush()?;
        let last = core.close_window();
        self.log.window(last)?;
        let outcome = self
            .outcome
            .clone()
            .unwrap_or(Outcome::Failed("the flight did not finish".into()));
        let summary = self.writer.finish(&RunEnd {
            scenario: &scenario.name,
            seed,
            n: scenario.n,
            reached_goal: matches!(outcome, Outcome::Reached | Outcome::Completed),
            steps: self.steps,
            sim_time_s: self.last_t,
            wall_time_s,
        })?;
        let dt = scenario.run.dt;
        let vehicles: Vec<VehicleTiming> = (0..core.len())
            .map(|i| VehicleTiming::of(core, i))
            .collect();
        let run = core.timing().run(core.now());
        let verdict = self.log.finish(&run)?;
        let routing = core.route_stats();
        let timing_json = TimingJson {
            clock,
            dt_ms: dt * 1e3,
            wire: core.wire_stats(),
            routing,
            signing: core.signing_stats(),
            unroutable_transmits: routing.unroutable_transmits,
            tlog_frames: core.tlog_frames(),
            tlog_files: self.tlog.files(),
            rss_kib: rss_kib(),
            vehicles: &vehicles,
            verdict: verdict.as_ref(),
            run: &run,
        };
        let path = self.out.join("timing.json");
        write_json_compact(&path, &timing_json)?;
        Ok(Finished {
            outcome,
            summary,
            legs: self.log.progress.legs,
            events: self.events,
            verdict,
        })
    }
}

/// timing.json, serialised straight into the file: building a JSON tree of it first cost a
/// few percent of a 20 s lock-stepped flight of 250 vehicles.
#[derive(Serialize)]
struct TimingJson<'a> {
    clock: &'a str,
    dt_ms: f64,
    wire: WireStats,
    routing: RouteStats,
    signing: Option<SigningStats>,
    unroutable_transmits: u64,
    tlog_frames: u64,
    tlog_files: Vec<String>,
    rss_kib: Option<u64>,
    vehicles: &'a [VehicleTiming],
    verdict: Option<&'a Verdict>,
    run: &'a RunTiming,
}

/// What [`FlightRecord::finish`] leaves.
pub struct Finished {
    pub outcome: Outcome,
    pub summary: Summary,
    /// A soak's legs flown (start -> goal is one, a lap two).
    pub legs: u64,
    pub events: Vec<Event>,
    pub verdict: Option<Verdict>,
}
