//! `companion report <run-dir>`: the paper's figures as SVG and an index.html, from the files
//! of a run directory only (trajectory.csv, metrics.csv, summary.json, scenario.toml), so an
//! offline run and a flight are drawn by the same code. A flight's or soak's timing.jsonl and
//! timing.json add the message-timing figures and the soak's verdict.

pub mod data;
mod figures;
mod html;
pub mod moments;
mod plot;
pub mod timing_data;

pub use data::{RunData, SCENARIO_TOML};
pub use figures::timing::{
    GAPS_SVG, HISTOGRAM_SVG, INTERARRIVAL_SVG, LATENCY_CDF_SVG, RATE_SVG, RSS_SVG,
};
pub use moments::{Moment, MomentKind};
pub use timing_data::{TIMING_JSON, TIMING_JSONL, TimingData};

use std::path::{Path, PathBuf};

/// The figures, in the order the index page shows them: (file, caption).
pub const FIGURES: [(&str, &str); 6] = [
    (
        "trajectories.svg",
        "Trajectories over the map, with the formation at its key moments (labelled with their step) and close-ups of those formations at one scale.",
    ),
    (
        "reconfiguration.svg",
        "Number of UAVs whose reconfiguration term is active, over time, and which ones.",
    ),
    (
        "pair_distances.svg",
        "Distance of every pair of UAVs over time, with the alert radius r_a.",
    ),
    (
        "formation_error.svg",
        "Formation error over time: the followers' mean distance to their V slots, and the paper's plotted error 0.5 (mean consecutive distance - d).",
    ),
    (
        "consecutive_distance.svg",
        "Mean distance of consecutive UAVs over time, with the desired d.",
    ),
    ("order.svg", "Order Phi of the headings over time."),
];

pub const INDEX_HTML: &str = "index.html";

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("run directory {0} does not exist (or is not a directory)")]
    NoRunDir(PathBuf),
    #[error("cannot read {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("the run's scenario copy is not valid")]
    Scenario(#[from] proto::ScenarioError),
    #[error("{0} has no samples")]
    Empty(PathBuf),
    #[error("cannot draw {figure}: {message}")]
    Draw {
        figure: &'static str,
        message: String,
    },
    #[error("cannot write {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// What a report wrote.
#[derive(Clone, Debug)]
pub struct Report {
    pub figures: Vec<PathBuf>,
    pub index: PathBuf,
    pub moments: Vec<Moment>,
}

fn write(path: PathBuf, text: &str) -> Result<PathBuf, ReportError> {
    std::fs::write(&path, text).map_err(|source| ReportError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// Draws every figure of the run in `dir` and writes them with index.html into `dir`.
pub fn write_report(dir: &Path) -> Result<Report, ReportError> {
    let run = RunData::load(dir)?;
    // Read before anything is written, so bad timing files leave no half-made report.
    let timing = TimingData::load(dir)?;
    let moments = moments::key_moments(&run);
    let mut paths = Vec::with_capacity(FIGURES.len());
    for (file, _) in FIGURES {
        let svg = match file {
            "trajectories.svg" => figures::trajectories(&run, &moments),
            "reconfiguration.svg" => figures::reconfiguration(&run),
            "pair_distances.svg" => figures::pair_distances(&run),
            "formation_error.svg" => figures::formation_error(&run),
            "consecutive_distance.svg" => figures::consecutive_distance(&run),
            "order.svg" => figures::order(&run),
            other => unreachable!("figure {other} has no drawing"),
        }
        .map_err(|e| ReportError::Draw {
            figure: file,
            message: e.to_string(),
        })?;
        paths.push(write(dir.join(file), &svg)?);
    }
    let mut captions = Vec::new();
    if let Some(t) = &timing {
        for (file, draw) in figures::timing::planned(t) {
            let drawn = draw(t).map_err(|e| ReportError::Draw {
                figure: file,
                message: e.to_string(),
            })?;
            paths.push(write(dir.join(file), &drawn.svg)?);
            captions.push((file, drawn.caption));
        }
    }
    for stale in figures::timing::ALL_SVGS {
        if !captions.iter().any(|(f, _)| *f == stale) {
            let path = dir.join(stale);
            match std::fs::remove_file(&path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(ReportError::Write { path, source: e });
                }
                _ => {}
            }
        }
    }
    let page = html::index(&run, &moments, timing.as_ref().map(|t| (t, &captions[..])));
    let index = write(dir.join(INDEX_HTML), &page)?;
    tracing::debug!(dir = %dir.display(), figures = paths.len(), "report written");
    Ok(Report {
        figures: paths,
        index,
        moments,
    })
}
