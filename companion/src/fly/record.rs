//! What a flight leaves behind, whichever driver flew it (UDP or in memory): the run
//! directory of `simulate` from the core's samples, the .tlog, and timing.json.

use super::event::{Event, Outcome};
use super::flight::FlightCore;
use super::timing::VehicleTiming;
use super::tlog::Tlog;
use crate::metrics::{RunEnd, Summary};
use crate::output::RunWriter;
use anyhow::{Context, Result};
use proto::Scenario;
use std::path::{Path, PathBuf};
use std::time::Duration;

pub struct FlightRecord {
    out: PathBuf,
    writer: RunWriter,
    world: proto::World,
    tlog: Tlog,
    closest: f64,
    steps: u64,
    /// Flight time of the last sample (s).
    last_t: f64,
    outcome: Option<Outcome>,
    latency_us: Vec<Vec<f64>>,
    /// Every event but the samples, in order (tests read them).
    pub events: Vec<Event>,
}

impl FlightRecord {
    pub fn create(sc: &Scenario, out: &Path, vehicles: usize) -> Result<Self> {
        std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
        let writer = RunWriter::create(out, &sc.params, sc.goal, sc.run.start_window_s)?;
        crate::simulate::write_scenario_copy(sc, out)?;
        Ok(Self {
            out: out.to_owned(),
            writer,
            world: sc.world.clone(),
            tlog: Tlog::create(&out.join("flight.tlog"))?,
            closest: f64::INFINITY,
            steps: 0,
            last_t: 0.0,
            outcome: None,
            latency_us: vec![Vec::new(); vehicles],
            events: Vec::new(),
        })
    }

    /// Records one event: samples go to the run directory, the rest to the log.
    pub fn on_event(&mut self, e: Event) -> Result<()> {
        match e {
            Event::Sample {
                step,
                t,
                vehicles,
                states,
                commands,
            } => {
                let m = self.writer.record_ids(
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
            e => {
                match &e {
                    Event::Failed(_) | Event::Left { .. } | Event::Unconfirmed { .. } => {
                        tracing::warn!("{e}")
                    }
                    Event::Finished(o) => self.outcome = Some(o.clone()),
                    _ => tracing::info!("{e}"),
                }
                self.events.push(e);
            }
        }
        Ok(())
    }

    pub fn outcome(&self) -> Option<&Outcome> {
        self.outcome.as_ref()
    }

    pub fn closest_pair(&self) -> f64 {
        self.closest
    }

    /// Telemetry-to-set-point latency of one formation set-point (wall time, us).
    pub fn latency(&mut self, vehicle: usize, us: f64) {
        self.latency_us[vehicle].push(us);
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
    ) -> Result<(Outcome, Summary, Vec<Event>)> {
        self.flush_tlog(core)?;
        self.tlog.flush()?;
        let outcome = self
            .outcome
            .clone()
            .unwrap_or(Outcome::Failed("the flight did not finish".into()));
        let summary = self.writer.finish(&RunEnd {
            scenario: &scenario.name,
            seed,
            n: scenario.n,
            reached_goal: outcome == Outcome::Reached,
            steps: self.steps,
            sim_time_s: self.last_t,
            wall_time_s,
        })?;
        let dt = Duration::from_secs_f64(scenario.run.dt);
        let timing: Vec<VehicleTiming> = (0..core.len())
            .map(|i| {
                let l = core.link(i);
                VehicleTiming::new(
                    l.system_id,
                    &l.stats,
                    core.setpoint_times(i),
                    dt,
                    std::mem::take(&mut self.latency_us[i]),
                )
            })
            .collect();
        let routing = core.route_stats();
        let timing_json = serde_json::json!({
            "clock": clock,
            "dt_ms": dt.as_secs_f64() * 1e3,
            "wire": core.wire_stats(),
            "routing": routing,
            "signing": core.signing_stats(),
            "unroutable_transmits": routing.unroutable_transmits,
            "tlog_frames": core.tlog_frames(),
            "vehicles": timing,
        });
        let path = self.out.join("timing.json");
        std::fs::write(&path, serde_json::to_string_pretty(&timing_json)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok((outcome, summary, self.events))
    }
}
