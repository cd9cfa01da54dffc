//! Reading a run directory back: the report depends on its files only, so the same code draws
//! an offline run and a flight.

use super::ReportError;
use crate::output::{METRICS_CSV, SUMMARY_JSON, TRAJECTORY_CSV};
use proto::vshape::leader_index;
use proto::{Scenario, Vec2, v2};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The scenario copy that `simulate` (and `fly`) leave in the run directory.
pub const SCENARIO_TOML: &str = "scenario.toml";

/// One row of metrics.csv.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    pub step: u64,
    pub t: f64,
    pub formation_error: f64,
    pub min_pair_distance: f64,
    pub mean_consecutive_distance: f64,
    pub order: f64,
    pub reconfiguration_active: usize,
}

/// Everything a report draws, sample-major: `positions[k][i]` is UAV `i` at sample `k`,
/// meaningful where `present[k][i]` (a flight that lost a vehicle stops recording it).
#[derive(Clone, Debug)]
pub struct RunData {
    pub dir: PathBuf,
    pub scenario: Scenario,
    /// summary.json's keys and values in file order; untyped so that keys a flight adds
    /// still show in index.html.
    pub summary: Vec<(String, serde_json::Value)>,
    pub n: usize,
    pub metrics: Vec<MetricsRow>,
    pub positions: Vec<Vec<Vec2>>,
    pub present: Vec<Vec<bool>>,
    /// Whether UAV `i`'s reconfiguration term was active at sample `k` (`r` in trajectory.csv).
    pub reconfiguring: Vec<Vec<bool>>,
}

impl RunData {
    /// Reads trajectory.csv, metrics.csv, summary.json and scenario.toml of `dir`.
    pub fn load(dir: &Path) -> Result<Self, ReportError> {
        if !dir.is_dir() {
            return Err(ReportError::NoRunDir(dir.to_owned()));
        }
        let scenario_path = dir.join(SCENARIO_TOML);
        let scenario_text = read(&scenario_path)?;
        let scenario = Scenario::parse(&scenario_text, &scenario_path)?;
        let summary_path = dir.join(SUMMARY_JSON);
        let summary = serde_json::from_str::<Ordered>(&read(&summary_path)?)
            .map(|o| o.0)
            .map_err(|e| ReportError::Parse {
                path: summary_path.clone(),
                line: e.line(),
                message: e.to_string(),
            })?;
        let n = scenario.n;
        let metrics = parse_metrics(&dir.join(METRICS_CSV))?;
        let (positions, present, reconfiguring) =
            parse_trajectory(&dir.join(TRAJECTORY_CSV), n, &metrics)?;
        if metrics.is_empty() {
            return Err(ReportError::Empty(dir.join(METRICS_CSV)));
        }
        Ok(Self {
            dir: dir.to_owned(),
            scenario,
            summary,
            n,
            metrics,
            positions,
            present,
            reconfiguring,
        })
    }

    /// Position of UAV `i` at sample `k`, if it was recorded.
    pub fn at(&self, k: usize, i: usize) -> Option<Vec2> {
        self.present[k][i].then(|| self.positions[k][i])
    }

    /// The UAVs recorded at sample `k`, in slot order.
    pub fn formation(&self, k: usize) -> Vec<(usize, Vec2)> {
        (0..self.n)
            .filter_map(|i| self.at(k, i).map(|p| (i, p)))
            .collect()
    }

    /// The leader at sample `k`: the middle slot of the UAVs recorded then, as the controller
    /// closes up a formation that lost a vehicle.
    pub fn leader(&self, k: usize) -> Option<Vec2> {
        let f = self.formation(k);
        f.get(leader_index(f.len())).map(|&(_, p)| p)
    }

    /// The summary's `reached_goal` (false when absent).
    pub fn reached_goal(&self) -> bool {
        self.summary
            .iter()
            .find(|(k, _)| k == "reached_goal")
            .and_then(|(_, v)| v.as_bool())
            .unwrap_or(false)
    }

    pub fn times(&self) -> impl Iterator<Item = f64> + '_ {
        self.metrics.iter().map(|m| m.t)
    }

    /// Time of the last sample (s).
    pub fn t_end(&self) -> f64 {
        self.metrics.last().map(|m| m.t).unwrap_or(0.0)
    }
}

/// A JSON object with its keys in file order (serde_json's map sorts them).
struct Ordered(Vec<(String, serde_json::Value)>);

impl<'de> serde::Deserialize<'de> for Ordered {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = Ordered;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut m: A,
            ) -> Result<Ordered, A::Error> {
                let mut out = Vec::new();
                while let Some(kv) = m.next_entry()? {
                    out.push(kv);
                }
                Ok(Ordered(out))
            }
        }
        d.deserialize_map(Visit)
    }
}

fn read(path: &Path) -> Result<String, ReportError> {
    std::fs::read_to_string(path).map_err(|source| ReportError::Read {
        path: path.to_owned(),
        source,
    })
}

/// A CSV with a header line, split by column name so added columns do not break the report.
struct Csv<'a> {
    path: &'a Path,
    columns: HashMap<&'a str, usize>,
}

impl<'a> Csv<'a> {
    fn new(path: &'a Path, header: &'a str, required: &[&str]) -> Result<Self, ReportError> {
        let columns: HashMap<&str, usize> = header
            .trim_end()
            .split(',')
            .enumerate()
            .map(|(i, c)| (c, i))
            .collect();
        for c in required {
            if !columns.contains_key(c) {
                return Err(ReportError::Parse {
                    path: path.to_owned(),
                    line: 1,
                    message: format!(
                        "the header has no `{c}` column (header: {})",
                        header.trim_end()
                    ),
                });
            }
        }
        Ok(Self { path, columns })
    }

    fn field<'r>(
        &self,
        fields: &[&'r str],
        line: usize,
        name: &str,
    ) -> Result<&'r str, ReportError> {
        fields
            .get(self.columns[name])
            .copied()
            .ok_or_else(|| ReportError::Parse {
                path: self.path.to_owned(),
                line,
                message: format!("missing `{name}` field"),
            })
    }

    /// A number that must be finite: a position that is NaN or infinite cannot be drawn.
    fn finite(&self, fields: &[&str], line: usize, name: &str) -> Result<f64, ReportError> {
        let v: f64 = self.number(fields, line, name)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(ReportError::Parse {
                path: self.path.to_owned(),
                line,
                message: format!("`{name}` is {v}: a position must be a finite number"),
            })
        }
    }

    fn number<T: std::str::FromStr>(
        &self,
        fields: &[&str],
        line: usize,
        name: &str,
    ) -> Result<T, ReportError> {
        let s = self.field(fields, line, name)?;
        s.trim().parse().map_err(|_| ReportError::Parse {
            path: self.path.to_owned(),
            line,
            message: format!("`{name}` is not a number: {s:?}"),
        })
    }
}

fn parse_metrics(path: &Path) -> Result<Vec<MetricsRow>, ReportError> {
    let text = read(path)?;
    let mut lines = text.lines();
    let header = lines
        .next()
        .ok_or_else(|| ReportError::Empty(path.to_owned()))?;
    let csv = Csv::new(
        path,
        header,
        &[
            "step",
            "t",
            "formation_error",
            "min_pair_distance",
            "mean_consecutive_distance",
            "order",
            "reconfiguration_active",
        ],
    )?;
    let mut rows = Vec::new();
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let ln = k + 2;
        let f: Vec<&str> = line.split(',').collect();
        rows.push(MetricsRow {
            step: csv.number(&f, ln, "step")?,
            t: csv.number(&f, ln, "t")?,
            formation_error: csv.number(&f, ln, "formation_error")?,
            min_pair_distance: csv.number(&f, ln, "min_pair_distance")?,
            mean_consecutive_distance: csv.number(&f, ln, "mean_consecutive_distance")?,
            order: csv.number(&f, ln, "order")?,
            reconfiguration_active: csv.number(&f, ln, "reconfiguration_active")?,
        });
    }
    Ok(rows)
}

type Samples = (Vec<Vec<Vec2>>, Vec<Vec<bool>>, Vec<Vec<bool>>);

/// Groups trajectory rows by step, in the order of metrics.csv, so both files describe the
/// same samples; a step present in one file only is an error, not a silent misalignment. A
/// UAV may be missing from some samples (a flight that lost it); one recorded nowhere is an
/// error.
fn parse_trajectory(path: &Path, n: usize, metrics: &[MetricsRow]) -> Result<Samples, ReportError> {
    let text = read(path)?;
    let mut lines = text.lines();
    let header = lines
        .next()
        .ok_or_else(|| ReportError::Empty(path.to_owned()))?;
    let csv = Csv::new(path, header, &["step", "uav", "x", "y", "active"])?;
    let index: HashMap<u64, usize> = metrics
        .iter()
        .enumerate()
        .map(|(k, m)| (m.step, k))
        .collect();
    let mut positions = vec![vec![v2(0.0, 0.0); n]; metrics.len()];
    let mut seen = vec![vec![false; n]; metrics.len()];
    let mut reconfiguring = vec![vec![false; n]; metrics.len()];
    for (k, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let ln = k + 2;
        let f: Vec<&str> = line.split(',').collect();
        let step: u64 = csv.number(&f, ln, "step")?;
        let uav: usize = csv.number(&f, ln, "uav")?;
        let bad = |message: String| ReportError::Parse {
            path: path.to_owned(),
            line: ln,
            message,
        };
        let &sample = index
            .get(&step)
            .ok_or_else(|| bad(format!("step {step} has no row in {METRICS_CSV}")))?;
        if uav >= n {
            return Err(bad(format!("uav {uav} but the scenario has n = {n}")));
        }
        seen[sample][uav] = true;
        positions[sample][uav] = v2(csv.finite(&f, ln, "x")?, csv.finite(&f, ln, "y")?);
        reconfiguring[sample][uav] = csv.field(&f, ln, "active")?.contains('r');
    }
    if let Some(i) = (0..n).find(|&i| seen.iter().all(|s| !s[i])) {
        return Err(ReportError::Parse {
            path: path.to_owned(),
            line: 0,
            message: format!("uav {i} has no row at all (the scenario has n = {n})"),
        });
    }
    Ok((positions, seen, reconfiguring))
}
