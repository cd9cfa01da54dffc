//! The written tables apart from running, so their layout can be checked without a single run.

use super::SweepConfig;
use super::cases::Case;
use super::paper::{PaperRow, alpha_label};
use super::run::RunRecord;
use super::stats::{Row, Stat};
use super::vary::{Vary, format_value};
use std::fmt::Write as _;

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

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
}
