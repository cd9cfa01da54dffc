//! `companion sweep`: every scenario over K seeds on all cores, summarised in the layout of
//! the paper's Table I (table.md, table.csv, runs.csv), optionally over one varied parameter
//! (`--vary passage_width=0.6:1.4:0.1`) to find where the formation stops getting through.
//!
//! Each run is an ordinary run directory under `<out>/runs/`, so any run of a sweep can be
//! reported on or compared with its row.

use crate::metrics::Summary;
use crate::simulate::simulate_to_dir;
use proto::scenario::NarrowPassageSection;
use proto::{Scenario, ScenarioError};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Instant;

/// A parameter `--vary` can sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Param {
    /// `world.narrow_passage.width` (m).
    PassageWidth,
    /// `formation.d` (m).
    D,
    /// `formation.n`.
    N,
    /// `formation.alpha_deg` (degrees).
    AlphaDeg,
}

impl Param {
    pub const ALL: [Param; 4] = [Param::PassageWidth, Param::D, Param::N, Param::AlphaDeg];

    pub fn name(self) -> &'static str {
        match self {
            Param::PassageWidth => "passage_width",
            Param::D => "d",
            Param::N => "n",
            Param::AlphaDeg => "alpha_deg",
        }
    }

    /// The scenario-file field it sets, for messages.
    pub fn field(self) -> &'static str {
        match self {
            Param::PassageWidth => "world.narrow_passage.width",
            Param::D => "formation.d",
            Param::N => "formation.n",
            Param::AlphaDeg => "formation.alpha_deg",
        }
    }

    fn unit(self) -> &'static str {
        match self {
            Param::PassageWidth | Param::D => " (m)",
            Param::N => "",
            Param::AlphaDeg => " (°)",
        }
    }
}

/// Why a `--vary` argument was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VaryError {
    #[error("expected NAME=START:STOP:STEP or NAME=V1,V2,... (got `{0}`)")]
    Syntax(String),
    #[error("unknown parameter `{0}`; it can be one of: passage_width, d, n, alpha_deg")]
    UnknownParameter(String),
    #[error("`{0}` is not a finite number")]
    NotANumber(String),
    #[error("in `{spec}`: the step must be > 0 (got {step})")]
    Step { spec: String, step: f64 },
    #[error("in `{spec}`: start {start} is greater than stop {stop}")]
    Reversed { spec: String, start: f64, stop: f64 },
    #[error("in `{spec}`: {count} values is too many (at most {max})")]
    TooMany {
        spec: String,
        count: usize,
        max: usize,
    },
    #[error("n takes whole numbers (got {0})")]
    NotWhole(f64),
}

/// One parameter and the values it takes.
#[derive(Clone, Debug, PartialEq)]
pub struct Vary {
    pub param: Param,
    pub values: Vec<f64>,
}

/// A sweep that needs more runs than this is almost certainly a typo in the step.
const MAX_VALUES: usize = 1000;

fn number(s: &str) -> Result<f64, VaryError> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| VaryError::NotANumber(s.trim().to_owned()))
}

/// Rounds away the binary noise of `start + k * step` so that 0.6 + 3 * 0.1 prints as 0.9.
fn tidy(v: f64) -> f64 {
    (v * 1e9).round() / 1e9
}

impl FromStr for Vary {
    type Err = VaryError;

    fn from_str(arg: &str) -> Result<Self, VaryError> {
        let (name, spec) = arg
            .split_once('=')
            .ok_or_else(|| VaryError::Syntax(arg.to_owned()))?;
        let name = name.trim();
        let param = Param::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| VaryError::UnknownParameter(name.to_owned()))?;
        let spec = spec.trim();
        if spec.is_empty() {
            return Err(VaryError::Syntax(arg.to_owned()));
        }
        let values = if spec.contains(':') {
            let parts: Vec<&str> = spec.split(':').collect();
            let [a, b, s] = parts[..] else {
                return Err(VaryError::Syntax(arg.to_owned()));
            };
            let (start, stop, step) = (number(a)?, number(b)?, number(s)?);
            if step <= 0.0 {
                return Err(VaryError::Step {
                    spec: spec.to_owned(),
                    step,
                });
            }
            if start > stop {
                return Err(VaryError::Reversed {
                    spec: spec.to_owned(),
                    start,
                    stop,
                });
            }
            // Inclusive of `stop`, with room for rounding in (stop - start) / step.
            let count = ((stop - start) / step + 1e-9).floor() + 1.0;
            if count > MAX_VALUES as f64 {
                return Err(VaryError::TooMany {
                    spec: spec.to_owned(),
                    count: count as usize,
                    max: MAX_VALUES,
                });
            }
            (0..count as usize)
                .map(|k| tidy(start + k as f64 * step))
                .collect()
        } else {
            spec.split(',')
                .map(number)
                .collect::<Result<Vec<f64>, _>>()?
        };
        if values.len() > MAX_VALUES {
            return Err(VaryError::TooMany {
                spec: spec.to_owned(),
                count: values.len(),
                max: MAX_VALUES,
            });
        }
        if param == Param::N
            && let Some(&v) = values.iter().find(|v| v.fract() != 0.0 || **v < 0.0)
        {
            return Err(VaryError::NotWhole(v));
        }
        Ok(Vary { param, values })
    }
}

/// One row of the paper's Table I.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    pub scenario: u8,
    pub n: usize,
    pub d: f64,
    pub alpha_deg: f64,
    pub average_error: f64,
    pub min_distance: f64,
    pub average_consecutive: f64,
}

/// Table I as published.
pub const TABLE_I: [PaperRow; 5] = [
    PaperRow {
        scenario: 1,
        n: 3,
        d: 1.0,
        alpha_deg: 135.0,
        average_error: 0.12333,
        min_distance: 0.48557,
        average_consecutive: 0.98788,
    },
    PaperRow {
        scenario: 2,
        n: 5,
        d: 1.0,
        alpha_deg: 135.0,
        average_error: 0.12068,
        min_distance: 0.37383,
        average_consecutive: 0.96575,
    },
    PaperRow {
        scenario: 3,
        n: 3,
        d: 0.8,
        alpha_deg: 150.0,
        average_error: 0.10942,
        min_distance: 0.48988,
        average_consecutive: 0.87599,
    },
    PaperRow {
        scenario: 4,
        n: 3,
        d: 1.0,
        alpha_deg: 144.0,
        average_error: 0.13666,
        min_distance: 0.47581,
        average_consecutive: 1.0943,
    },
    PaperRow {
        scenario: 5,
        n: 5,
        d: 0.8,
        alpha_deg: 135.0,
        average_error: 0.111,
        min_distance: 0.41279,
        average_consecutive: 0.88913,
    },
];

/// The Table I row with the same n, d and alpha, if any.
pub fn paper_row(n: usize, d: f64, alpha_deg: f64) -> Option<PaperRow> {
    TABLE_I
        .iter()
        .copied()
        .find(|r| r.n == n && (r.d - d).abs() < 1e-9 && (r.alpha_deg - alpha_deg).abs() < 1e-6)
}

/// alpha as the paper writes it (3π/4) when it is a simple fraction of π, else degrees.
pub fn alpha_label(alpha_deg: f64) -> String {
    for q in 1..=12u32 {
        let p = alpha_deg * q as f64 / 180.0;
        if (p - p.round()).abs() < 1e-9 && p.round() >= 1.0 {
            let p = p.round() as u32;
            return match (p, q) {
                (1, 1) => "π".to_owned(),
                (1, q) => format!("π/{q}"),
                (p, 1) => format!("{p}π"),
                (p, q) => format!("{p}π/{q}"),
            };
        }
    }
    format!("{alpha_deg}°")
}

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

/// One scenario of the sweep, after `--vary` set its value.
#[derive(Clone, Debug)]
pub struct Case {
    /// Unique among the sweep's cases; also the folder of its runs.
    pub label: String,
    pub scenario: Scenario,
    pub value: Option<f64>,
}

/// One run of a sweep.
#[derive(Clone, Debug)]
pub struct RunRecord {
    pub case: usize,
    pub seed: u64,
    pub dir: PathBuf,
    pub summary: Summary,
}

/// Mean and sample standard deviation (0 for a single run).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stat {
    pub mean: f64,
    pub sd: f64,
}

impl Stat {
    pub fn of(values: &[f64]) -> Self {
        let k = values.len();
        if k == 0 {
            return Self {
                mean: f64::NAN,
                sd: f64::NAN,
            };
        }
        let mean = values.iter().sum::<f64>() / k as f64;
        let sd = if k < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (k - 1) as f64).sqrt()
        };
        Self { mean, sd }
    }
}

/// One row of the table: a case over all its seeds.
#[derive(Clone, Debug)]
pub struct Row {
    pub label: String,
    pub scenario: String,
    pub value: Option<f64>,
    pub n: usize,
    pub d: f64,
    pub alpha_deg: f64,
    pub runs: usize,
    pub reached: usize,
    /// Table I's "average error" as the published code computed it (see metrics.md).
    pub table_error: Stat,
    pub min_pair_distance: Stat,
    pub mean_consecutive_distance: Stat,
    pub formation_error: Stat,
    pub min_pair_distance_after_start: Stat,
    pub collisions: Stat,
    pub steps: Stat,
    pub paper: Option<PaperRow>,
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

/// The scenario files named by `inputs`: files as given, directories expanded to their
/// `*.toml` files in name order.
pub fn scenario_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, SweepError> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let list = std::fs::read_dir(input).map_err(|source| SweepError::List {
                path: input.clone(),
                source,
            })?;
            let mut found: Vec<PathBuf> = list
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "toml"))
                .collect();
            if found.is_empty() {
                return Err(SweepError::NoScenarios(input.clone()));
            }
            found.sort();
            files.extend(found);
        } else if input.is_file() {
            files.push(input.clone());
        } else {
            return Err(SweepError::MissingInput(input.clone()));
        }
    }
    Ok(files)
}

fn safe_name(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.=".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn format_value(v: f64) -> String {
    format!("{}", tidy(v))
}

fn apply(sc: &Scenario, param: Param, value: f64) -> Result<Scenario, SweepError> {
    let mut file = sc.file.clone();
    match param {
        Param::PassageWidth => {
            if file.world.narrow_passage.is_none() {
                return Err(SweepError::NotApplicable {
                    param: param.name(),
                    scenario: sc.name.clone(),
                    file: sc.source.clone(),
                });
            }
            file.world.narrow_passage = Some(NarrowPassageSection { width: value });
        }
        Param::D => file.formation.d = value,
        Param::N => file.formation.n = value as usize,
        Param::AlphaDeg => file.formation.alpha_deg = value,
    }
    Scenario::from_file(file, &sc.source).map_err(|source| SweepError::BadValue {
        param: param.name(),
        value,
        source,
    })
}

/// Loads the scenarios and applies `--vary`, validating every case before anything runs.
pub fn cases(files: &[PathBuf], vary: Option<&Vary>) -> Result<Vec<Case>, SweepError> {
    let mut out: Vec<Case> = Vec::new();
    for f in files {
        let sc = Scenario::load(f)?;
        let variants: Vec<(Scenario, Option<f64>)> = match vary {
            None => vec![(sc, None)],
            Some(v) => v
                .values
                .iter()
                .map(|&x| apply(&sc, v.param, x).map(|s| (s, Some(x))))
                .collect::<Result<_, _>>()?,
        };
        for (scenario, value) in variants {
            let mut label = safe_name(&scenario.name);
            if let (Some(v), Some(x)) = (vary, value) {
                let _ = write!(label, "__{}={}", v.param.name(), format_value(x));
            }
            // Two files may share a name: keep their runs apart.
            let base = label.clone();
            let mut k = 2;
            while out.iter().any(|c| c.label == label) {
                label = format!("{base}-{k}");
                k += 1;
            }
            out.push(Case {
                label,
                scenario,
                value,
            });
        }
    }
    Ok(out)
}

fn rows(cases: &[Case], runs: &[RunRecord]) -> Vec<Row> {
    cases
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let mine: Vec<&Summary> = runs
                .iter()
                .filter(|r| r.case == k)
                .map(|r| &r.summary)
                .collect();
            let stat =
                |f: fn(&Summary) -> f64| Stat::of(&mine.iter().map(|s| f(s)).collect::<Vec<_>>());
            let file = &c.scenario.file.formation;
            Row {
                label: c.label.clone(),
                scenario: c.scenario.name.clone(),
                value: c.value,
                n: c.scenario.n,
                d: file.d,
                alpha_deg: file.alpha_deg,
                runs: mine.len(),
                reached: mine.iter().filter(|s| s.reached_goal).count(),
                table_error: stat(|s| s.table_error),
                min_pair_distance: stat(|s| s.min_pair_distance),
                mean_consecutive_distance: stat(|s| s.mean_consecutive_distance),
                formation_error: stat(|s| s.formation_error_mean),
                min_pair_distance_after_start: stat(|s| s.min_pair_distance_after_start),
                collisions: stat(|s| s.collisions as f64),
                steps: stat(|s| s.steps as f64),
                paper: paper_row(c.scenario.n, file.d, file.alpha_deg),
            }
        })
        .collect()
}

fn pm(s: Stat) -> String {
    if s.mean.is_nan() {
        "–".to_owned()
    } else {
        format!("{:.4} ± {:.4}", s.mean, s.sd)
    }
}

fn paper_cell(r: &Row, f: fn(&PaperRow) -> f64) -> String {
    r.paper
        .map(|p| format!("{}", f(&p)))
        .unwrap_or_else(|| "–".to_owned())
}

/// The command that makes this sweep again (the output directory aside).
pub fn command_line(cfg: &SweepConfig) -> String {
    let mut c = String::from("companion sweep");
    for i in &cfg.inputs {
        let _ = write!(c, " {}", i.display());
    }
    let _ = write!(c, " --seeds {}", cfg.seeds);
    if cfg.first_seed != 1 {
        let _ = write!(c, " --first-seed {}", cfg.first_seed);
    }
    if let Some(v) = &cfg.vary {
        let values: Vec<String> = v.values.iter().map(|&x| format_value(x)).collect();
        let _ = write!(c, " --vary {}={}", v.param.name(), values.join(","));
    }
    if cfg.plots {
        c.push_str(" --plots");
    }
    c
}

/// table.md: Table I's layout (ours beside the paper's), then the further metrics.
pub fn table_markdown(cfg: &SweepConfig, rows: &[Row], run_count: usize) -> String {
    let mut m = String::new();
    let last_seed = cfg.first_seed + cfg.seeds - 1;
    let _ = writeln!(m, "`{}`\n", command_line(cfg));
    let _ = writeln!(
        m,
        "Sweep of {} case(s) over seeds {}..={} ({run_count} runs). Each cell is the mean ± the sample \
         standard deviation over seeds; \"paper\" is Table I's value for the same n, d and α.\n",
        rows.len(),
        cfg.first_seed,
        last_seed
    );
    let vary = cfg.vary.as_ref();
    let vary_head = vary
        .map(|v| format!(" {}{} |", v.param.name(), v.param.unit()))
        .unwrap_or_default();
    let vary_rule = if vary.is_some() { "---:|" } else { "" };
    let vary_cell = |r: &Row| {
        r.value
            .map(|v| format!(" {} |", format_value(v)))
            .unwrap_or_default()
    };
    let _ = writeln!(
        m,
        "| Scenario |{vary_head} Number UAVs | d (m) | α | Reached goal | Average error (m) | paper | \
         Min distance (m) | paper | Average distance of consecutive UAVs (m) | paper |"
    );
    let _ = writeln!(
        m,
        "|---|{vary_rule}---:|---:|:---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for r in rows {
        let _ = writeln!(
            m,
            "| {} |{} {} | {} | {} | {}/{} | {} | {} | {} | {} | {} | {} |",
            r.scenario,
            vary_cell(r),
            r.n,
            r.d,
            alpha_label(r.alpha_deg),
            r.reached,
            r.runs,
            pm(r.table_error),
            paper_cell(r, |p| p.average_error),
            pm(r.min_pair_distance),
            paper_cell(r, |p| p.min_distance),
            pm(r.mean_consecutive_distance),
            paper_cell(r, |p| p.average_consecutive),
        );
    }
    let _ = writeln!(
        m,
        "\n\"Average error\" is the published statistic 0.5 (Σ consecutive distances / 4 − d) / samples, \
         reproduced as the authors' code printed it (about the average consecutive distance / 8); \
         \"Min distance\" includes the random start.\n"
    );
    let _ = writeln!(
        m,
        "| Scenario |{vary_head} Formation error (m) | Min distance after the start (m) | Collisions | Steps |"
    );
    let _ = writeln!(m, "|---|{vary_rule}---:|---:|---:|---:|");
    for r in rows {
        let _ = writeln!(
            m,
            "| {} |{} {} | {} | {:.2} ± {:.2} | {:.0} ± {:.0} |",
            r.scenario,
            vary_cell(r),
            pm(r.formation_error),
            pm(r.min_pair_distance_after_start),
            r.collisions.mean,
            r.collisions.sd,
            r.steps.mean,
            r.steps.sd,
        );
    }
    if let Some(v) = vary {
        let _ = writeln!(m);
        let mut names: Vec<&str> = rows.iter().map(|r| r.scenario.as_str()).collect();
        names.dedup();
        for name in names {
            let of: Vec<&Row> = rows.iter().filter(|r| r.scenario == name).collect();
            let list = |pred: fn(&Row) -> bool| {
                let vals: Vec<String> = of
                    .iter()
                    .filter(|r| pred(r))
                    .filter_map(|r| r.value.map(format_value))
                    .collect();
                if vals.is_empty() {
                    "none".to_owned()
                } else {
                    vals.join(", ")
                }
            };
            let _ = writeln!(
                m,
                "- `{name}`: every run reached the goal at {} = {}; not every run at {}.",
                v.param.name(),
                list(|r| r.reached == r.runs),
                list(|r| r.reached < r.runs),
            );
        }
    }
    m
}

fn csv_stat(s: Stat) -> String {
    format!("{},{}", s.mean, s.sd)
}

fn opt_csv(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// table.csv: one line per case, means and standard deviations, full precision.
pub fn table_csv(rows: &[Row], vary: Option<&Vary>) -> String {
    let mut c = String::new();
    let vary_name = vary.map(|v| v.param.name()).unwrap_or("");
    let _ = writeln!(
        c,
        "case,scenario,vary,value,n,d,alpha_deg,runs,reached_goal,\
         table_error_mean,table_error_sd,min_pair_distance_mean,min_pair_distance_sd,\
         mean_consecutive_distance_mean,mean_consecutive_distance_sd,\
         formation_error_mean,formation_error_sd,\
         min_pair_distance_after_start_mean,min_pair_distance_after_start_sd,\
         collisions_mean,collisions_sd,steps_mean,steps_sd,\
         paper_scenario,paper_average_error,paper_min_distance,paper_average_consecutive"
    );
    for r in rows {
        let _ = writeln!(
            c,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.label,
            r.scenario,
            if r.value.is_some() { vary_name } else { "" },
            opt_csv(r.value),
            r.n,
            r.d,
            r.alpha_deg,
            r.runs,
            r.reached,
            csv_stat(r.table_error),
            csv_stat(r.min_pair_distance),
            csv_stat(r.mean_consecutive_distance),
            csv_stat(r.formation_error),
            csv_stat(r.min_pair_distance_after_start),
            csv_stat(r.collisions),
            csv_stat(r.steps),
            r.paper.map(|p| p.scenario.to_string()).unwrap_or_default(),
            opt_csv(r.paper.map(|p| p.average_error)),
            opt_csv(r.paper.map(|p| p.min_distance)),
            opt_csv(r.paper.map(|p| p.average_consecutive)),
        );
    }
    c
}

/// runs.csv: one line per run, the summary fields the table is made of.
pub fn runs_csv(cases: &[Case], runs: &[RunRecord]) -> String {
    let mut c = String::new();
    let _ = writeln!(
        c,
        "case,scenario,value,seed,reached_goal,steps,table_error,min_pair_distance,\
         min_pair_distance_after_start,mean_consecutive_distance,formation_error_mean,\
         collisions,order_mean,wall_time_s,dir"
    );
    for r in runs {
        let case = &cases[r.case];
        let s = &r.summary;
        let _ = writeln!(
            c,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            case.label,
            case.scenario.name,
            opt_csv(case.value),
            r.seed,
            s.reached_goal,
            s.steps,
            s.table_error,
            s.min_pair_distance,
            s.min_pair_distance_after_start,
            s.mean_consecutive_distance,
            s.formation_error_mean,
            s.collisions,
            s.order_mean,
            s.wall_time_s,
            r.dir.display(),
        );
    }
    c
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_include_their_stop_without_rounding_noise() {
        let v: Vary = "passage_width=0.6:1.4:0.1".parse().unwrap();
        assert_eq!(v.param, Param::PassageWidth);
        assert_eq!(v.values, vec![0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4]);
        let v: Vary = "n=3:7:2".parse().unwrap();
        assert_eq!(v.values, vec![3.0, 5.0, 7.0]);
        let v: Vary = "d=0.8,1.0".parse().unwrap();
        assert_eq!((v.param, v.values), (Param::D, vec![0.8, 1.0]));
        let v: Vary = "alpha_deg=135".parse().unwrap();
        assert_eq!(v.values, vec![135.0]);
    }

    #[test]
    fn bad_vary_arguments_say_what_is_wrong() {
        let e = |s: &str| s.parse::<Vary>().unwrap_err();
        assert!(
            matches!(e("d=1:0:0.1"), VaryError::Reversed { start, stop, .. } if start == 1.0 && stop == 0.0)
        );
        assert!(
            e("d=1:0:0.1")
                .to_string()
                .contains("start 1 is greater than stop 0")
        );
        assert!(matches!(e("d=0:1:0"), VaryError::Step { .. }));
        assert!(matches!(e("d=0:1:-0.1"), VaryError::Step { .. }));
        assert_eq!(
            e("width=0.6:1.4:0.1"),
            VaryError::UnknownParameter("width".into())
        );
        assert!(
            e("width=1")
                .to_string()
                .contains("passage_width, d, n, alpha_deg")
        );
        assert!(matches!(e("d"), VaryError::Syntax(_)));
        assert!(matches!(e("d="), VaryError::Syntax(_)));
        assert!(matches!(e("d=1:2"), VaryError::Syntax(_)));
        assert_eq!(e("d=0.5:x:0.1"), VaryError::NotANumber("x".into()));
        assert_eq!(e("d=NaN"), VaryError::NotANumber("NaN".into()));
        assert_eq!(e("n=2.5"), VaryError::NotWhole(2.5));
        assert!(matches!(e("d=0:1:0.00001"), VaryError::TooMany { .. }));
    }

    #[test]
    fn the_table_names_the_command_that_makes_it() {
        let cfg = SweepConfig {
            inputs: vec![PathBuf::from("configs/table")],
            seeds: 20,
            first_seed: 1,
            out: PathBuf::from("out"),
            vary: Some("passage_width=0.6:0.8:0.1".parse().unwrap()),
            plots: false,
        };
        assert_eq!(
            command_line(&cfg),
            "companion sweep configs/table --seeds 20 --vary passage_width=0.6,0.7,0.8"
        );
        // The command parses back to the same values.
        let spec = command_line(&cfg).rsplit(' ').next().unwrap().to_owned();
        assert_eq!(spec.parse::<Vary>().unwrap(), cfg.vary.unwrap());
    }

    #[test]
    fn stats_are_mean_and_sample_sd() {
        let s = Stat::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        assert!((s.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(Stat::of(&[7.0]), Stat { mean: 7.0, sd: 0.0 });
        assert!(Stat::of(&[]).mean.is_nan());
    }

    #[test]
    fn alpha_reads_as_in_the_paper() {
        assert_eq!(alpha_label(135.0), "3π/4");
        assert_eq!(alpha_label(150.0), "5π/6");
        assert_eq!(alpha_label(144.0), "4π/5");
        assert_eq!(alpha_label(180.0), "π");
        assert_eq!(alpha_label(137.5), "137.5°");
    }

    #[test]
    fn every_table_row_is_found_by_its_parameters() {
        for r in TABLE_I {
            assert_eq!(paper_row(r.n, r.d, r.alpha_deg), Some(r));
        }
        assert_eq!(paper_row(7, 0.8, 135.0), None);
    }
}
