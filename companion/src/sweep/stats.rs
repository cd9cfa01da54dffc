//! Runs become rows in one place, so the markdown and the CSV tables cannot disagree.

use super::cases::Case;
use super::paper::{PaperRow, paper_row};
use super::run::RunRecord;
use crate::metrics::Summary;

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
pub(super) fn rows(cases: &[Case], runs: &[RunRecord]) -> Vec<Row> {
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
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_are_mean_and_sample_sd() {
        let s = Stat::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        assert!((s.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(Stat::of(&[7.0]), Stat { mean: 7.0, sd: 0.0 });
        assert!(Stat::of(&[]).mean.is_nan());
    }
}
