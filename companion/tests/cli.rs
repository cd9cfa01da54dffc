//! The `companion` binary's contract: exit codes, outputs, and one clear message for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn companion(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_companion"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run companion")
}

fn repo(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
        .to_string_lossy()
        .into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("companion-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn simulate_writes_a_run_directory_and_exits_0() {
    let out = tmp("ok");
    let o = companion(&[
        "simulate",
        &repo("configs/narrow-passage.toml"),
        "--out",
        out.to_str().unwrap(),
        "--seed",
        "3",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "reached_goal",
        "steps",
        "sim_time_s",
        "formation_error_mean",
        "table_error",
        "min_pair_distance",
        "min_pair_distance_after_start",
        "min_obstacle_clearance",
        "mean_consecutive_distance",
        "order_final",
        "order_mean",
        "collisions",
        "reconfiguration_active_max",
        "wall_time_s",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["reached_goal"], true);
    let steps = summary["steps"].as_u64().unwrap();
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert_eq!(traj.lines().count() as u64, 1 + 5 * (steps + 1));
    assert!(traj.starts_with("step,t,uav,x,y,vx,vy,heading,active\n"));
    let metrics = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count() as u64, 1 + steps + 1);
}

#[test]
fn not_reaching_the_goal_still_writes_everything_and_exits_1() {
    let dir = tmp("short");
    let text = std::fs::read_to_string(repo("configs/narrow-passage.toml")).unwrap();
    let file = dir.join("short.toml");
    std::fs::write(&file, text.replace("max_steps = 10000", "max_steps = 50")).unwrap();
    let out = dir.join("run");
    let o = companion(&[
        "simulate",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["reached_goal"], false);
    assert_eq!(summary["steps"], 50);
    assert!(out.join("trajectory.csv").exists() && out.join("metrics.csv").exists());
}

fn bad(name: &str, edit: impl Fn(&str) -> String, expect_field: &str, expect_rule: &str) {
    let dir = tmp(name);
    let text = std::fs::read_to_string(repo("configs/narrow-passage.toml")).unwrap();
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, edit(&text)).unwrap();
    let o = companion(&[
        "simulate",
        file.to_str().unwrap(),
        "--out",
        dir.join("run").to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("{name}.toml")),
        "names the file: {err}"
    );
    assert!(
        err.contains(expect_field),
        "names the field {expect_field}: {err}"
    );
    assert!(
        err.contains(expect_rule),
        "states the rule {expect_rule}: {err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one message: {err}");
}

#[test]
fn bad_input_gets_one_clear_message_and_exit_2() {
    bad(
        "unknown",
        |t| t.replace("[uav]", "[uav]\nwingspan = 2.0"),
        "uav.wingspan",
        "unknown field",
    );
    bad("malformed", |t| t.replace("[uav]", "[uav"), "uav", "");
    bad(
        "ra",
        |t| t.replace("r_a = 0.3", "r_a = 2.5"),
        "uav.r_a",
        "r_a < r_s",
    );
    bad(
        "n",
        |t| t.replace("n = 5", "n = 1"),
        "formation.n",
        "n >= 2",
    );
    bad(
        "dt",
        |t| t.replace("dt = 0.02", "dt = 0.0"),
        "run.dt",
        "> 0",
    );
    bad(
        "vmax",
        |t| t.replace("v_max = 2.0", "v_max = -1.0"),
        "uav.v_max",
        "> 0",
    );
    bad(
        "goal",
        |t| t.replace("position = [22.0, 3.5]", "position = [12.0, 2.0]"),
        "goal.position",
        "inside an obstacle",
    );
    bad(
        "type",
        |t| t.replace("\nd = 0.8", "\nd = \"wide\""),
        "formation.d",
        "invalid type",
    );
}

#[test]
fn missing_file_is_exit_2() {
    let o = companion(&["simulate", "/nonexistent/x.toml", "--out", "/tmp/x"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/x.toml"));
}
