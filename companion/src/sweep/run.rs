//! The one part that spends time: runs on the thread pool, then writes what the others compute.

use super::cases::{Case, cases, scenario_files};
use super::stats::{Row, rows};
use super::table::{runs_csv, table_csv, table_markdown};
use super::{SweepConfig, SweepError};
use crate::metrics::Summary;
use crate::simulate::simulate_to_dir;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct RunRecord {
    pub case: usize,
    pub seed: u64,
    pub dir: PathBuf,
    pub summary: Summary,
}
/// What a sweep wrote.
#[derive(Clone, Debug)]
pub struct SweepOutcome {
    pub cases: Vec<Case>,
    pub runs: Vec<RunRecord>,
    pub rows: Vec<Row>,
    pub table_md: PathBuf,
    pub table_csv: PathBuf,
    pub runs_csv: PathBuf,
    pub wall_time_s: f64,
}
fn write(path: PathBuf, text: &str) -> Result<PathBuf, SweepError> {
    std::fs::write(&path, text).map_err(|source| SweepError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// Runs the sweep on rayon's pool (all cores unless the caller built a smaller one) and
/// writes `<out>/runs/<case>/seed-<k>/`, table.md, table.csv and runs.csv.
pub fn run_sweep(cfg: &SweepConfig) -> Result<SweepOutcome, SweepError> {
    if cfg.seeds == 0 {
        return Err(SweepError::NoSeeds);
    }
    let started = Instant::now();
    let files = scenario_files(&cfg.inputs)?;
    let cases = cases(&files, cfg.vary.as_ref())?;
    std::fs::create_dir_all(&cfg.out).map_err(|source| SweepError::Write {
        path: cfg.out.clone(),
        source,
    })?;
    let jobs: Vec<(usize, u64)> = (0..cases.len())
        .flat_map(|c| (0..cfg.seeds).map(move |k| (c, cfg.first_seed + k)))
        .collect();
    tracing::info!(
        cases = cases.len(),
        runs = jobs.len(),
        threads = rayon::current_num_threads(),
        "sweep started"
    );
    let runs: Vec<RunRecord> = jobs
        .par_iter()
        .map(|&(c, seed)| {
            let case = &cases[c];
            let dir = cfg
                .out
                .join("runs")
                .join(&case.label)
                .join(format!("seed-{seed}"));
            let t0 = Instant::now();
            let summary =
                simulate_to_dir(&case.scenario, seed, &dir, || t0.elapsed().as_secs_f64())
                    .map_err(|e| SweepError::Run {
                        case: case.label.clone(),
                        seed,
                        source: e.into(),
                    })?;
            if cfg.plots {
                crate::report::write_report(&dir).map_err(|source| SweepError::Report {
                    dir: dir.clone(),
                    source,
                })?;
            }
            Ok(RunRecord {
                case: c,
                seed,
                dir,
                summary,
            })
        })
        .collect::<Result<_, SweepError>>()?;
    let rows = rows(&cases, &runs);
    let table_md = write(
        cfg.out.join("table.md"),
        &table_markdown(cfg, &rows, runs.len()),
    )?;
    let table_csv = write(
        cfg.out.join("table.csv"),
        &table_csv(&rows, cfg.vary.as_ref()),
    )?;
    let runs_csv = write(cfg.out.join("runs.csv"), &runs_csv(&cases, &runs))?;
    Ok(SweepOutcome {
        cases,
        runs,
        rows,
        table_md,
        table_csv,
        runs_csv,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}
