//! `companion report`, `companion sweep` and `simulate --no-plots` from the command line: what
//! they write, and exit code 2 with a message naming what is wrong for bad input.

use std::path::{Path, PathBuf};

mod common;

use common::{companion, repo, stderr};

fn tmp(name: &str) -> PathBuf {
    common::fresh_dir("report-cli", name)
}

fn svgs(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "svg")
        })
        .count()
}

#[test]
fn simulate_reports_unless_told_not_to_and_report_redraws() {
    let plain = tmp("no-plots");
    let o = companion(&[
        "simulate",
        &repo("configs/table/scenario-1.toml"),
        "--out",
        plain.to_str().unwrap(),
        "--no-plots",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(svgs(&plain), 0);
    assert!(!plain.join("index.html").exists());
    assert!(
        plain.join("scenario.toml").exists(),
        "the run keeps its scenario"
    );

    let o = companion(&["report", plain.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(svgs(&plain), 6);
    assert!(plain.join("index.html").exists());

    let drawn = tmp("plots");
    let o = companion(&[
        "simulate",
        &repo("configs/table/scenario-1.toml"),
        "--out",
        drawn.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(svgs(&drawn), 6);
}

#[test]
fn report_of_a_missing_run_directory_exits_2_naming_it() {
    let missing = tmp("missing");
    let o = companion(&["report", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains(missing.to_str().unwrap()) && e.contains("does not exist"),
        "{e}"
    );
}

#[test]
fn bad_vary_arguments_exit_2_saying_what_is_wrong() {
    let out = tmp("bad-vary");
    let table = repo("configs/table");
    for (vary, says) in [
        ("d=1:0:0.1", "start 1 is greater than stop 0"),
        ("width=0.6:1.4:0.1", "unknown parameter `width`"),
        ("d=0.5:1:0", "the step must be > 0"),
        ("d=1..2", "is not a finite number"),
        ("n=3.5", "whole numbers"),
    ] {
        let o = companion(&[
            "sweep",
            &table,
            "--seeds",
            "1",
            "--out",
            out.to_str().unwrap(),
            "--vary",
            vary,
        ]);
        assert_eq!(o.status.code(), Some(2), "--vary {vary}");
        assert!(stderr(&o).contains(says), "--vary {vary}: {}", stderr(&o));
    }
    assert!(!out.exists(), "nothing was written");
    let o = companion(&[
        "sweep",
        &table,
        "--seeds",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let o = companion(&[
        "sweep",
        &repo("configs/nope.toml"),
        "--seeds",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope.toml"), "{}", stderr(&o));
}

#[test]
fn sweep_prints_and_writes_its_table() {
    let out = tmp("sweep");
    let o = companion(&[
        "sweep",
        &repo("configs/table/scenario-3.toml"),
        "--seeds",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert_eq!(String::from_utf8_lossy(&o.stdout), md);
    assert!(md.contains("| table-scenario-3 | 3 | 0.8 | 5π/6 |"), "{md}");
    assert!(out.join("table.csv").exists() && out.join("runs.csv").exists());
    assert!(
        out.join("runs/table-scenario-3/seed-1/summary.json")
            .exists()
    );
    assert!(
        out.join("runs/table-scenario-3/seed-2/summary.json")
            .exists()
    );
}

#[test]
fn a_trajectory_with_nan_is_refused_naming_the_line() {
    let run = tmp("nan");
    let o = companion(&[
        "simulate",
        &repo("configs/table/scenario-1.toml"),
        "--out",
        run.to_str().unwrap(),
        "--no-plots",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let path = run.join("trajectory.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut f: Vec<String> = lines[5].split(',').map(str::to_owned).collect();
    f[3] = "NaN".into();
    lines[5] = f.join(",");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let o = companion(&["report", run.to_str().unwrap()]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("trajectory.csv:6") && err.contains("finite"),
        "{err}"
    );
}
