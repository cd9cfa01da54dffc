//! `companion sweep`: every scenario over K seeds on all cores, summarised in the layout of
//! the paper's Table I (table.md, table.csv, runs.csv), optionally over one varied parameter
//! (`--vary passage_width=0.6:1.4:0.1`) to find where the formation stops getting through.
//!
//! Each run is an ordinary run directory under `<out>/runs/`, so any run of a sweep can be
//! reported on or compared with its row.

mod cases;
mod paper;
mod run;
mod stats;
mod table;
mod vary;

pub use cases::{Case, cases, scenario_files};
pub use paper::{PaperRow, TABLE_I, alpha_label, paper_row};
pub use run::{RunRecord, SweepOutcome, run_sweep};
pub use stats::{Row, Stat};
pub use table::{command_line, runs_csv, table_csv, table_markdown};
pub use vary::{Param, Vary, VaryError};

use proto::ScenarioError;
use std::path::PathBuf;

/// Why a sweep stopped.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{0} does not exist")]
    MissingInput(PathBuf),
    #[error("cannot list {path}")]
    List {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("no scenario files (*.toml) in {0}")]
    NoScenarios(PathBuf),
    #[error("--seeds must be at least 1")]
    NoSeeds,
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error(
        "--vary {param}: scenario `{scenario}` ({file}) has no [world.narrow_passage] whose width to vary"
    )]
    NotApplicable {
        param: &'static str,
        scenario: String,
        file: PathBuf,
    },
    #[error("--vary {param}={value}")]
    BadValue {
        param: &'static str,
        value: f64,
        #[source]
        source: ScenarioError,
    },
    #[error("run of `{case}` with seed {seed} failed")]
    Run {
        case: String,
        seed: u64,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("report of {dir} failed")]
    Report {
        dir: PathBuf,
        #[source]
        source: crate::report::ReportError,
    },
    #[error("cannot write {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// What to sweep.
#[derive(Clone, Debug)]
pub struct SweepConfig {
    /// Scenario files, or directories whose `*.toml` files are all taken (sorted by name).
    pub inputs: Vec<PathBuf>,
    pub seeds: u64,
    pub first_seed: u64,
    pub out: PathBuf,
    pub vary: Option<Vary>,
    /// Also draw every run's figures (off by default: it doubles a sweep's time).
    pub plots: bool,
}
