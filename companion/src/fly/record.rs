//! What a flight leaves behind, whichever driver flew it (UDP or in memory): the run
//! directory of `simulate` from the core's samples, the .tlog, timing.jsonl (a line per
//! window) and timing.json (the whole run; with a soak's verdict).

use super::event::{Event, Outcome};
use super::flight::FlightCore;
use super::timing::VehicleTiming;
use super::tlog::Tlog;
use crate::metrics::{RunEnd, Summary};
use crate::output::RunWriter;
use crate::timing::WindowReport;
use crate::timing::verdict::{Judge, Verdict};
use anyhow::{Context, Result};
use proto::Scenario;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Events kept in memory for the caller (tests read them); later ones are only logged.
const EVENTS_KEPT: usize = 10_000;

/// Resident memory of this process (KiB), where the OS tells it.
pub fn rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4)
}

/// The latest figures for a progress line.
#[derive(Clone, Debug, Default)]
pub struct Progress {
    pub t_s: f64,
    pub legs: u64,
    /// Lowest rate of a judged stream in the last window: (Hz, who).
    pub worst_rate: Option<(f64, String)>,
    /// Longest gap of any stream so far (ms).
    pub longest_gap_ms: f64,
    /// Highest telemetry-to-set-point p99 in the last window (ms).
    pub latency_p99_ms: f64,
    pub rss_kib: Option<u64>,
}

impl Progress {
    pub fn line(&self) -> String {
        let laps = self.legs as f64 / 2.0;
        let rate = match &self.worst_rate {
            Some((hz, who)) => format!("{hz:.1} Hz ({who})"),
            None => "-".into(),
        };
        format!(
            "t {:.0} s  laps {laps:.1}  worst rate {rate}  longest gap {:.0} ms  latency p99 {:.2} ms  rss {} KiB",
            self.t_s,
            self.longest_gap_ms,
            self.latency_p99_ms,
            self.rss_kib.map_or("-".into(), |k| k.to_string())
        )
    }

    fn window(&mut self, w: &WindowReport, soak: &proto::scenario::Soak) {
        self.t_s = w.end_s;
        self.rss_kib = w.rss_kib;
        self.worst_rate = None;
        for s in &w.sources {
            for st in &s.streams {
                let judged = soak.rule(st.id).is_some_and(|r| r.min_rate_hz.is_some());
                if judged
                    && st.due
                    && self
                        .worst_rate
                        .as_ref()
                        .is_none_or(|(r, _)| st.rate_hz < *r)
                {
                    let who = format!("{} {}", s.name, st.name);
                    self.worst_rate = Some((st.rate_hz, who));
                }
                self.longest_gap_ms = self.longest_gap_ms.max(st.max_gap_ms);
            }
        }
        self.latency_p99_ms = w
            .setpoints
            .iter()
            .map(|s| s.latency_ms.p99)
            .fold(0.0, f64::max);
    }
}

pub struct FlightRecord {
    out: PathBuf,
    writer: RunWriter,
    world: proto::World,
    soak: proto::scenario::Soak,
    tlog: Tlog,
    jsonl: BufWriter<File>,
    judge: Option<Judge>,
    /// Write a trajectory row every this many steps (the metrics see every step).
    every: u64,
    closest: f64,
    steps: u64,
    /// Flight time of the last sample (s).
    last_t: f64,
    outcome: Option<Outcome>,
    pub progress: Progress,
    /// Every event but the samples and windows, in order, up to [`EVENTS_KEPT`].
    pub events: Vec<Event>,
}

impl FlightRecord {
    /// `soak`: the soak's record (rotated .tlog, decimated trajectory, a verdict);
    /// `latency_judged`: whether the flight clock is wall time, so the
    /// telemetry-to-set-point latency is judged.
    pub fn create(sc: &Scenario, out: &Path, soak: bool, latency_judged: bool) -> Result<Self> {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let writer = RunWriter::create(out, &sc.params, sc.goal, sc.run.start_window_s)?;
        crate::simulate::write_scenario_copy(sc, out)?;
        let (max, keep) = if soak {
            (sc.soak.tlog_max_bytes, sc.soak.tlog_keep)
        } else {
            (u64::MAX, 1)
        };
        let jsonl_path = out.join("timing.jsonl");
        let jsonl = File::create(&jsonl_path)
            .with_context(|| format!("cannot create {}", jsonl_path.display()))?;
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
            world: sc.world.clone(),
            soak: sc.soak.clone(),
            tlog: Tlog::create(out, "flight", max, keep)?,
            jsonl: BufWriter::new(jsonl),
            judge: soak.then(|| Judge::new(&sc.soak, latency_judged)),
            every,
            closest: f64::INFINITY,
            steps: 0,
            last_t: 0.0,
            outcome: None,
            progress: Progress::default(),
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
                    &self.world,
                )?;
                self.closest = self.closest.min(m.min_pair_distance);
                self.steps = step;
                self.last_t = t;
            }
            Event::Window(w) => self.window(*w)?,
            e => {
                match &e {
                    Event::Failed(_) | Event::Left { .. } | Event::Unconfirmed { .. } => {
                        tracing::warn!("{e}")
                    }
                    Event::Finished(o) => self.outcome = Some(o.clone()),
                    Event::LegStarted { goal, .. } => {
                        self.writer.set_goal(*goal);
                        tracing::info!("{e}")
                    }
                    Event::LegDone { .. } => {
                        self.progress.legs += 1;
                        tracing::info!("{e}")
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

    fn window(&mut self, mut w: WindowReport) -> Result<()> {
        w.rss_kib = rss_kib();
        serde_json::to_writer(&mut self.jsonl, &w)?;
        self.jsonl
            .write_all(b"\n")
            .context("cannot write timing.jsonl")?;
        if let Some(j) = &mut self.judge {
            j.window(&w);
        }
        self.progress.window(&w, &self.soak);
        Ok(())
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
        let last = core.close_window(Duration::ZERO);
        self.window(last)?;
        self.jsonl.flush().context("cannot write timing.jsonl")?;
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
        let verdict = self.judge.take().map(|j| j.finish(&run));
        let routing = core.route_stats();
        let timing_json = serde_json::json!({
            "clock": clock,
            "dt_ms": dt * 1e3,
            "wire": core.wire_stats(),
            "routing": routing,
            "signing": core.signing_stats(),
            "unroutable_transmits": routing.unroutable_transmits,
            "tlog_frames": core.tlog_frames(),
            "tlog_files": self.tlog.files(),
            "rss_kib": rss_kib(),
            "vehicles": vehicles,
            "verdict": verdict,
            "run": run,
        });
        let path = self.out.join("timing.json");
        std::fs::write(&path, serde_json::to_string_pretty(&timing_json)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Finished {
            outcome,
            summary,
            events: self.events,
            verdict,
        })
    }
}

/// What [`FlightRecord::finish`] leaves.
pub struct Finished {
    pub outcome: Outcome,
    pub summary: Summary,
    pub events: Vec<Event>,
    pub verdict: Option<Verdict>,
}
