//! Run directories: trajectory.csv, metrics.csv and summary.json, written as the run goes so
//! a run that stops early still leaves everything it saw.

mod rows;

use crate::metrics::{MetricsAccumulator, RunEnd, StepMetrics, Summary};
use anyhow::{Context, Result};
use proto::controller::{Command, UavState};
use proto::{Params, Vec2, World};
use rows::RowWriter;
use serde::Serialize;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub const TRAJECTORY_CSV: &str = "trajectory.csv";
pub const METRICS_CSV: &str = "metrics.csv";
pub const SUMMARY_JSON: &str = "summary.json";

/// Writes one run directory.
pub struct RunWriter {
    dir: PathBuf,
    rows: RowWriter,
    params: Params,
    goal: Vec2,
}

fn create(dir: &Path, name: &str) -> Result<BufWriter<File>> {
    let path = dir.join(name);
    let f = File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
    Ok(BufWriter::with_capacity(1 << 16, f))
}

impl RunWriter {
    /// `world` is where the summary's obstacle clearances are measured.
    pub fn create(
        dir: &Path,
        params: &Params,
        world: &World,
        goal: Vec2,
        start_window_s: f64,
    ) -> Result<Self> {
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
            rows: RowWriter::start(
                trajectory,
                metrics,
                MetricsAccumulator::new(params, start_window_s),
                world.clone(),
            )?,
            params: *params,
            goal,
        })
    }

    /// Records the sample at `step`; `commands` are those that produced it (empty at the start).
    pub fn record(
        &mut self,
        step: u64,
        t: f64,
        states: &[UavState],
        commands: &[Command],
    ) -> Result<StepMetrics> {
        self.record_every(true, step, t, 0..states.len(), states, commands)
    }

    /// A soak's course changes ends: the formation error is measured toward the new goal.
    pub fn set_goal(&mut self, goal: Vec2) {
        self.goal = goal;
    }

    /// Like [`RunWriter::record`], naming each row's UAV by `ids` (the vehicle, which stays the
    /// same when a formation re-forms and slots change); the rows of both CSVs are written
    /// only when `write` (a long run's decimated files), while the summary sees every sample.
    pub fn record_every(
        &mut self,
        write: bool,
        step: u64,
        t: f64,
        ids: impl IntoIterator<Item = usize>,
        states: &[UavState],
        commands: &[Command],
    ) -> Result<StepMetrics> {
        let reconf = commands
            .iter()
            .filter(|c| c.terms.reconfiguration_active())
            .count();
        let m = StepMetrics::compute(states, self.goal, &self.params, reconf);
        let uavs = states
            .iter()
            .zip(ids)
            .enumerate()
            .map(|(i, (s, id))| (id, *s, commands.get(i).map(|c| c.terms.active())));
        self.rows.sample(write, step, t, uavs, &m)?;
        Ok(m)
    }

    /// Flushes the CSVs and writes summary.json.
    pub fn finish(self, end: &RunEnd) -> Result<Summary> {
        let summary = self.rows.finish()?.finish(end);
        write_json(&self.dir.join(SUMMARY_JSON), &summary)?;
        Ok(summary)
    }
}

/// Writes `value` as pretty JSON and a newline, straight into the file (no string or JSON tree
/// of it first).
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    write_json_as(path, value, true)
}

/// [`write_json`] on one line: for files written for programs, such as a large flight's
/// timing.json, where indentation quadrupled the size (9 MB at 250 vehicles) and was a
/// fortieth of the whole flight's time.
pub fn write_json_compact(path: &Path, value: &impl Serialize) -> Result<()> {
    write_json_as(path, value, false)
}

fn write_json_as(path: &Path, value: &impl Serialize, pretty: bool) -> Result<()> {
    let cannot = || format!("cannot write {}", path.display());
    let f = File::create(path).with_context(cannot)?;
    let mut w = BufWriter::new(f);
    if pretty {
        serde_json::to_writer_pretty(&mut w, value).with_context(cannot)?;
    } else {
        serde_json::to_writer(&mut w, value).with_context(cannot)?;
    }
    w.write_all(b"\n").with_context(cannot)?;
    w.flush().with_context(cannot)
}

/// Reads a run's summary.json.
pub fn read_summary(dir: &Path) -> Result<Summary> {
    let path = dir.join(SUMMARY_JSON);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not a valid summary", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::geom::v2;

    fn lines(dir: &Path, name: &str) -> Vec<String> {
        std::fs::read_to_string(dir.join(name))
            .unwrap()
            .lines()
            .map(str::to_owned)
            .collect()
    }

    fn writer(dir: &Path) -> RunWriter {
        RunWriter::create(
            dir,
            &Params::default(),
            &World::default(),
            v2(10.0, 0.0),
            0.0,
        )
        .unwrap()
    }

    fn states(k: u64) -> Vec<UavState> {
        (0..3)
            .map(|i| UavState::at(v2(k as f64 * 0.5, i as f64)))
            .collect()
    }

    #[test]
    fn decimated_runs_write_both_files_alike_and_sum_every_sample() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = writer(dir.path());
        let steps = 3000u64;
        for k in 0..steps {
            let mut s = states(k);
            if k == 1000 {
                s[1].p.y = 0.5;
            }
            w.record_every(k % 7 == 0, k, k as f64 * 0.02, [4, 9, 2], &s, &[])
                .unwrap();
        }
        let end = RunEnd {
            scenario: "t",
            seed: 0,
            n: 3,
            reached_goal: false,
            steps,
            sim_time_s: 60.0,
            wall_time_s: 0.0,
        };
        let summary = w.finish(&end).unwrap();
        let traj = lines(dir.path(), TRAJECTORY_CSV);
        let metrics = lines(dir.path(), METRICS_CSV);
        let written = steps.div_ceil(7) as usize;
        assert_eq!(traj.len(), 1 + 3 * written);
        assert_eq!(metrics.len(), 1 + written);
        // Rows in step order, each step's UAVs in the order given, named by their ids.
        assert_eq!(traj[1], "0,0,4,0,0,0,0,0,");
        assert!(traj[4].starts_with("7,0.14,4,3.5,0,"), "{}", traj[4]);
        assert!(traj[6].starts_with("7,0.14,2,3.5,2,"), "{}", traj[6]);
        assert!(metrics[2].starts_with("7,0.14,"), "{}", metrics[2]);
        let last = &metrics[written];
        assert!(last.starts_with("2996,59.92,"), "{last}");
        // Every sample reached the summary, written or not: the one pair that came within
        // 0.5 m was at a step no row was written for.
        assert_eq!(summary.min_pair_distance, 0.5);
    }

    #[test]
    fn a_run_that_stops_without_finishing_keeps_every_row() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = writer(dir.path());
        for k in 0..1234 {
            w.record(k, k as f64 * 0.02, &states(k), &[]).unwrap();
        }
        drop(w);
        assert_eq!(lines(dir.path(), TRAJECTORY_CSV).len(), 1 + 3 * 1234);
        let metrics = lines(dir.path(), METRICS_CSV);
        assert_eq!(metrics.len(), 1 + 1234);
        assert!(
            metrics[1234].starts_with("1233,24.66,"),
            "{}",
            metrics[1234]
        );
        assert!(!dir.path().join(SUMMARY_JSON).exists());
    }
}
