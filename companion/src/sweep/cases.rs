//! Every case is built and validated before the first run starts, so a bad value costs no runs.

use super::SweepError;
use super::vary::{Param, Vary, format_value};
use proto::Scenario;
use proto::scenario::NarrowPassageSection;
use std::fmt::Write as _;
use std::path::PathBuf;

/// One scenario of the sweep, after `--vary` set its value.
#[derive(Clone, Debug)]
pub struct Case {
    /// Unique among the sweep's cases; also the folder of its runs.
    pub label: String,
    pub scenario: Scenario,
    pub value: Option<f64>,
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
