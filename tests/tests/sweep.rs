//! Sweeps: the table is made of the runs' own summaries, `--vary` changes the scenario the
//! runs fly, and bad requests are refused before anything runs.

use companion::output::read_summary;
use companion::sweep::{SweepConfig, SweepError, TABLE_I, Vary, run_sweep};
use integration_tests::repo_path;
use proto::Scenario;
use std::collections::HashMap;
use std::path::PathBuf;

fn fresh_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("sweep-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn config(inputs: &[&str], seeds: u64, out: PathBuf, vary: Option<&str>) -> SweepConfig {
    SweepConfig {
        inputs: inputs.iter().map(|p| repo_path(p)).collect(),
        seeds,
        first_seed: 4,
        out,
        vary: vary.map(|v| v.parse::<Vary>().unwrap()),
        plots: false,
    }
}

/// A summary field the table aggregates.
type Field = fn(&companion::metrics::Summary) -> f64;

fn mean_sd(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
    (m, var.sqrt())
}

/// table.csv as maps from column name to text, one per line.
fn read_csv(path: &std::path::Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_owned)
        .collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(str::to_owned))
                .collect()
        })
        .collect()
}

/// An error and its sources, as the binary prints them.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut next = e.source();
    while let Some(c) = next {
        s.push_str(": ");
        s.push_str(&c.to_string());
        next = c.source();
    }
    s
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(1.0)
}

#[test]
fn a_sweep_of_two_scenarios_over_two_seeds_tables_its_runs() {
    let out = fresh_dir("two-by-two");
    let cfg = config(
        &[
            "configs/table/scenario-1.toml",
            "configs/table/scenario-3.toml",
        ],
        2,
        out.clone(),
        None,
    );
    let o = run_sweep(&cfg).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(o.runs.len(), 4);
    let rows = read_csv(&o.table_csv);
    assert_eq!(rows.len(), 2);
    let md = std::fs::read_to_string(&o.table_md).unwrap();
    for (k, (file, paper)) in [
        ("configs/table/scenario-1.toml", TABLE_I[0]),
        ("configs/table/scenario-3.toml", TABLE_I[2]),
    ]
    .into_iter()
    .enumerate()
    {
        let sc = Scenario::load(&repo_path(file)).unwrap();
        let row = &rows[k];
        assert_eq!(row["scenario"], sc.name);
        assert_eq!(row["runs"], "2");
        // The runs are ordinary run directories: read their summaries back from disk.
        let summaries: Vec<_> = [4, 5]
            .iter()
            .map(|seed| {
                read_summary(&out.join("runs").join(&sc.name).join(format!("seed-{seed}"))).unwrap()
            })
            .collect();
        assert_eq!(
            summaries.iter().map(|s| s.seed).collect::<Vec<_>>(),
            vec![4, 5]
        );
        assert_ne!(
            summaries[0].steps, summaries[1].steps,
            "two seeds, two different runs"
        );
        let reached = summaries.iter().filter(|s| s.reached_goal).count();
        assert_eq!(row["reached_goal"], reached.to_string());
        let columns: [(&str, Field, f64); 3] = [
            ("table_error", |s| s.table_error, paper.average_error),
            (
                "min_pair_distance",
                |s| s.min_pair_distance,
                paper.min_distance,
            ),
            (
                "mean_consecutive_distance",
                |s| s.mean_consecutive_distance,
                paper.average_consecutive,
            ),
        ];
        let mut md_row = format!(
            "| {} | {} | {} | 3π/4 |",
            sc.name, sc.n, sc.file.formation.d
        );
        if paper.scenario == 3 {
            md_row = format!(
                "| {} | {} | {} | 5π/6 |",
                sc.name, sc.n, sc.file.formation.d
            );
        }
        assert!(md.contains(&md_row), "table.md lacks `{md_row}`:\n{md}");
        for (col, field, published) in columns {
            let (m, sd) = mean_sd(&summaries.iter().map(field).collect::<Vec<_>>());
            let got_m: f64 = row[&format!("{col}_mean")].parse().unwrap();
            let got_sd: f64 = row[&format!("{col}_sd")].parse().unwrap();
            assert!(close(got_m, m), "{col} mean: table {got_m}, runs {m}");
            assert!(close(got_sd, sd), "{col} sd: table {got_sd}, runs {sd}");
            let cell = format!("{m:.4} ± {sd:.4} | {published} |");
            assert!(
                md.contains(&cell),
                "table.md lacks `{cell}` for {col}:\n{md}"
            );
            assert_eq!(
                row[&format!("paper_{}", paper_column(col))],
                published.to_string()
            );
        }
    }
    // runs.csv has one line per run, naming its directory.
    let runs = read_csv(&o.runs_csv);
    assert_eq!(runs.len(), 4);
    for r in &runs {
        let s = read_summary(std::path::Path::new(&r["dir"])).unwrap();
        assert_eq!(r["steps"], s.steps.to_string());
        assert_eq!(r["seed"], s.seed.to_string());
    }
}

fn paper_column(col: &str) -> &'static str {
    match col {
        "table_error" => "average_error",
        "min_pair_distance" => "min_distance",
        _ => "average_consecutive",
    }
}

#[test]
fn vary_passage_width_flies_each_width_and_tables_it() {
    let out = fresh_dir("vary-width");
    let cfg = config(
        &["configs/narrow-passage.toml"],
        1,
        out.clone(),
        Some("passage_width=0.7,1.3"),
    );
    let o = run_sweep(&cfg).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(o.rows.len(), 2);
    for (row, width) in o.rows.iter().zip([0.7, 1.3]) {
        assert_eq!(row.value, Some(width));
        let run = o
            .runs
            .iter()
            .find(|r| o.cases[r.case].label == row.label)
            .unwrap();
        // The run flew the varied map: its scenario copy says so.
        let copy = Scenario::load(&run.dir.join("scenario.toml")).unwrap();
        assert_eq!(
            copy.file.world.narrow_passage.as_ref().unwrap().width,
            width
        );
        let on_disk = read_summary(&run.dir).unwrap();
        assert_eq!(
            (on_disk.steps, on_disk.reached_goal),
            (run.summary.steps, run.summary.reached_goal)
        );
        assert!(close(on_disk.table_error, run.summary.table_error));
    }
    let md = std::fs::read_to_string(&o.table_md).unwrap();
    assert!(md.contains("| Scenario | passage_width (m) |"), "{md}");
    assert!(
        md.contains("| narrow-passage | 0.7 |") && md.contains("| narrow-passage | 1.3 |"),
        "{md}"
    );
    assert!(
        md.contains("every run reached the goal at passage_width = "),
        "{md}"
    );
}

#[test]
fn vary_refuses_what_it_cannot_apply_before_running() {
    // A scenario without the narrow passage has no corridor width to vary.
    let dir = fresh_dir("no-passage");
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(repo_path("configs/narrow-passage.toml")).unwrap();
    let text = text.replace(
        "[world.narrow_passage]\nwidth = 0.7",
        "[[world.obstacles]]\ntype = \"circle\"\ncenter = [0.0, 3.5]\nradius = 1.0",
    );
    assert!(text.contains("circle"), "the fixture edit applied");
    let file = dir.join("circle.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let cfg = SweepConfig {
        inputs: vec![file.clone()],
        seeds: 1,
        first_seed: 1,
        out: out.clone(),
        vary: Some("passage_width=0.6:0.8:0.1".parse().unwrap()),
        plots: false,
    };
    let e = run_sweep(&cfg).unwrap_err();
    assert!(matches!(e, SweepError::NotApplicable { .. }), "{e}");
    assert!(e.to_string().contains("circle.toml"), "{e}");
    assert!(!out.join("runs").exists(), "nothing ran");

    // A value the scenario rules refuse names the field.
    let cfg = config(
        &["configs/narrow-passage.toml"],
        1,
        fresh_dir("bad-d"),
        Some("d=-1,0.8"),
    );
    let e = run_sweep(&cfg).unwrap_err();
    assert!(
        matches!(e, SweepError::BadValue { value, .. } if value == -1.0),
        "{e}"
    );
    assert!(chain(&e).contains("formation.d"), "{}", chain(&e));

    // A directory without scenarios, and a missing input.
    let empty = fresh_dir("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let cfg = SweepConfig {
        inputs: vec![empty.clone()],
        ..config(&[], 1, fresh_dir("empty-out"), None)
    };
    assert!(matches!(
        run_sweep(&cfg).unwrap_err(),
        SweepError::NoScenarios(_)
    ));
    let cfg = config(
        &["configs/no-such-file.toml"],
        1,
        fresh_dir("missing-out"),
        None,
    );
    assert!(
        run_sweep(&cfg)
            .unwrap_err()
            .to_string()
            .contains("no-such-file.toml")
    );
}
