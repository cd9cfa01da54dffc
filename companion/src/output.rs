//! Run directories: trajectory.csv, metrics.csv and summary.json, written as the run goes so
//! a run that stops early still leaves everything it saw.

use crate::metrics::{MetricsAccumulator, RunEnd, StepMetrics, Summary};
use anyhow::{Context, Result};
use proto::controller::{Command, UavState};
use proto::{Params, Vec2, World};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub const TRAJECTORY_CSV: &str = "trajectory.csv";
pub const METRICS_CSV: &str = "metrics.csv";
pub const SUMMARY_JSON: &str = "summary.json";

/// `x` and a comma. Shortest round-trip digits (zmij, serde_json's formatter) like `{}` but
/// without its formatting machinery, which was 38 % of a `simulate` run; it may write
/// exponents (`1e-7`), which every CSV reader takes. Non-finite values as `{}` writes them.
fn push_f64(line: &mut String, x: f64) {
    if x.is_finite() {
        let mut b = zmij::Buffer::new();
        let s = b.format_finite(x);
        // `3.0` as `3`, as `{}` writes it.
        line.push_str(s.strip_suffix(".0").unwrap_or(s));
    } else {
        line.push_str(&x.to_string());
    }
    line.push(',');
}

fn push_int(line: &mut String, x: u64) {
    line.push_str(itoa::Buffer::new().format(x));
    line.push(',');
}

/// Writes one run directory.
pub struct RunWriter {
    dir: PathBuf,
    trajectory: BufWriter<File>,
    metrics: BufWriter<File>,
    acc: MetricsAccumulator,
    params: Params,
    goal: Vec2,
    /// One CSV line, reused.
    line: String,
}

fn create(dir: &Path, name: &str) -> Result<BufWriter<File>> {
    let path = dir.join(name);
    let f = File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
    Ok(BufWriter::with_capacity(1 << 16, f))
}

impl RunWriter {
    pub fn create(dir: &Path, params: &Params, goal: Vec2, start_window_s: f64) -> Result<Self> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the output directory {}", dir.display()))?;
        let mut trajectory = create(dir, TRAJECTORY_CSV)?;
        writeln!(trajectory, "step,t,uav,x,y,vx,vy,heading,active")?;
        let mut metrics = create(dir, METRICS_CSV)?;
        writeln!(
            metrics,
            "step,t,formation_error,min_pair_distance,mean_consecutive_distance,order,reconfiguration_active"
        )?;
        Ok(Self {
            dir: dir.to_owned(),
            trajectory,
            metrics,
            acc: MetricsAccumulator::new(params, start_window_s),
            params: *params,
            goal,
            line: String::with_capacity(256),
        })
    }

    /// Records the sample at `step`; `commands` are those that produced it (empty at the start).
    pub fn record(
        &mut self,
        step: u64,
        t: f64,
        states: &[UavState],
        commands: &[Command],
        world: &World,
    ) -> Result<StepMetrics> {
        self.record_every(true, step, t, 0..states.len(), states, commands, world)
    }

    /// A soak's course changes ends: the formation error is measured toward the new goal.
    pub fn set_goal(&mut self, goal: Vec2) {
        self.goal = goal;
    }

    /// Like [`RunWriter::record`], naming each row's UAV by `ids` (the vehicle, which stays the
    /// same when a formation re-forms and slots change); the rows are written only when
    /// `write` (a long run's decimated trajectory), while the metrics and the summary see every
    /// sample.
    #[allow(clippy::too_many_arguments)]
    pub fn record_every(
        &mut self,
        write: bool,
        step: u64,
        t: f64,
        ids: impl IntoIterator<Item = usize>,
        states: &[UavState],
        commands: &[Command],
        world: &World,
    ) -> Result<StepMetrics> {
        let reconf = commands
            .iter()
            .filter(|c| c.terms.reconfiguration_active())
            .count();
        let m = StepMetrics::compute(states, self.goal, &self.params, reconf);
        self.acc.add(t, states, &m, world);
        if !write {
            return Ok(m);
        }
        let line = &mut self.line;
        for ((i, s), id) in states.iter().enumerate().zip(ids) {
            line.clear();
            push_int(line, step);
            push_f64(line, t);
            push_int(line, id as u64);
            for x in [s.p.x, s.p.y, s.v.x, s.v.y, s.heading()] {
                push_f64(line, x);
            }
            if let Some(c) = commands.get(i) {
                c.terms.push_active_letters(line);
            }
            line.push('\n');
            self.trajectory.write_all(line.as_bytes())?;
        }
        line.clear();
        push_int(line, step);
        push_f64(line, t);
        for x in [
            m.formation_error,
            m.min_pair_distance,
            m.mean_consecutive_distance,
            m.order,
        ] {
            push_f64(line, x);
        }
        push_int(line, m.reconfiguration_active as u64);
        line.pop();
        line.push('\n');
        self.metrics.write_all(line.as_bytes())?;
        Ok(m)
    }

    /// Flushes the CSVs and writes summary.json.
    pub fn finish(mut self, end: &RunEnd) -> Result<Summary> {
        self.trajectory.flush()?;
        self.metrics.flush()?;
        let summary = self.acc.finish(end);
        let path = self.dir.join(SUMMARY_JSON);
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(&path, json + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(summary)
    }
}

/// Reads a run's summary.json.
pub fn read_summary(dir: &Path) -> Result<Summary> {
    let path = dir.join(SUMMARY_JSON);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not a valid summary", path.display()))
}
