//! The `companion` binary's contract: exit codes, outputs, and one clear message for bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

use common::{companion, repo, stderr};

fn tmp(name: &str) -> PathBuf {
    let d = common::fresh_dir("cli", name);
    std::fs::create_dir_all(&d).unwrap();
    d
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

fn write_scenario(dir: &Path, name: &str, extra: &str, n: Option<usize>) -> PathBuf {
    let mut text = std::fs::read_to_string(repo("configs/narrow-passage.toml")).unwrap();
    if let Some(n) = n {
        text = text.replace("n = 5", &format!("n = {n}"));
    }
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, format!("{text}\n{extra}")).unwrap();
    file
}

#[test]
fn fly_with_the_bundled_sitl_in_lockstep_exits_0() {
    let out = tmp("fly");
    let o = companion(&[
        "fly",
        &repo("configs/narrow-passage.toml"),
        "--sitl",
        "--lockstep",
        "--out",
        out.to_str().unwrap(),
        "--no-plots",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for f in [
        "trajectory.csv",
        "metrics.csv",
        "summary.json",
        "flight.tlog",
        "timing.json",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    assert!(stderr(&o).contains("port map"), "the port map is printed");
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_missing_vehicle_is_named_with_its_port() {
    let dir = tmp("missing");
    let (p1, p2) = (free_udp_port(), free_udp_port());
    let vehicles = format!(
        "[[vehicles]]\nsystem_id = 1\nurl = \"udpin:127.0.0.1:{p1}\"\norigin = [-20.0, 3.0]\n\
         [[vehicles]]\nsystem_id = 2\nurl = \"udpin:127.0.0.1:{p2}\"\norigin = [-20.0, 4.0]\n"
    );
    let file = write_scenario(
        &dir,
        "missing",
        &format!("[mission]\nconnect_timeout_s = 1.0\n\n{vehicles}"),
        Some(2),
    );
    let o = companion(&[
        "fly",
        file.to_str().unwrap(),
        "--out",
        dir.join("run").to_str().unwrap(),
        "--no-plots",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("system 1 at udpin:127.0.0.1:{p1} (no heartbeat)")),
        "{err}"
    );
    assert!(
        err.contains(&format!("system 2 at udpin:127.0.0.1:{p2} (no heartbeat)")),
        "{err}"
    );
}

#[test]
fn a_port_in_use_is_a_clear_error() {
    let dir = tmp("inuse");
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let vehicles = format!(
        "[[vehicles]]\nsystem_id = 1\nurl = \"udpin:127.0.0.1:{port}\"\norigin = [-20.0, 3.0]\n\
         [[vehicles]]\nsystem_id = 2\nurl = \"udpin:127.0.0.1:{port}\"\norigin = [-20.0, 4.0]\n"
    );
    let file = write_scenario(&dir, "inuse", &vehicles, Some(2));
    let o = companion(&[
        "fly",
        file.to_str().unwrap(),
        "--out",
        dir.join("run").to_str().unwrap(),
        "--no-plots",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("cannot bind udpin:127.0.0.1:{port}")),
        "{err}"
    );
    drop(taken);
}

#[test]
fn an_autopilot_that_never_gets_ready_is_a_clear_error() {
    let dir = tmp("arm");
    let file = write_scenario(
        &dir,
        "arm",
        "[mission]\narm_timeout_s = 2.0\nconnect_timeout_s = 20.0\n",
        None,
    );
    for flavour in ["px4", "ardupilot"] {
        let o = companion(&[
            "fly",
            file.to_str().unwrap(),
            "--sitl",
            "--sitl-flavour",
            flavour,
            "--sitl-boot-delay",
            "600",
            "--speedup",
            "10",
            "--out",
            dir.join(format!("run-{flavour}")).to_str().unwrap(),
            "--no-plots",
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{flavour}: {err}");
        if flavour == "px4" {
            // PX4 streams positions at once and refuses arming until its estimator is ready.
            assert!(
                err.contains("not armed after 2 s") && err.contains("Arming denied"),
                "{flavour}: {err}"
            );
        } else {
            // ArduPilot sends no position before its EKF uses GPS, so start-up stops there.
            assert!(err.contains("(no position)"), "{flavour}: {err}");
        }
    }
}

#[test]
fn ctrl_c_sends_every_vehicle_to_hold_and_exits_130() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let out = tmp("ctrlc");
    let mut child = Command::new(env!("CARGO_BIN_EXE_companion"))
        .args([
            "fly",
            &repo("configs/narrow-passage.toml"),
            "--sitl",
            "--speedup",
            "4",
            "--out",
            out.to_str().unwrap(),
            "--no-plots",
        ])
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut log = String::new();
    for line in lines.by_ref() {
        let line = line.unwrap();
        log.push_str(&line);
        log.push('\n');
        if line.contains("formation flight starts") {
            break;
        }
    }
    assert!(log.contains("formation flight starts"), "{log}");
    std::thread::sleep(std::time::Duration::from_millis(500));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    for line in lines {
        log.push_str(&line.unwrap());
        log.push('\n');
    }
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{log}");
    let after = log
        .split("Ctrl-C: stopping every vehicle")
        .nth(1)
        .unwrap_or_else(|| panic!("{log}"));
    // PX4 boots in AUTO.LOITER too: only what the vehicles report after the interrupt counts.
    for sys in 1..=5 {
        assert!(
            after.contains(&format!("system {sys}: mode AUTO.LOITER")),
            "system {sys} holds: {log}"
        );
    }
    assert!(
        out.join("summary.json").exists(),
        "outputs are still written"
    );
}

#[test]
fn bad_flags_are_named_and_exit_2_without_a_panic() {
    let out = tmp("bad-flags");
    for (flag, named) in [
        ("--jitter-ms=1e300", "--jitter-ms"),
        ("--jitter-ms=inf", "--jitter-ms"),
        ("--jitter-ms=nan", "--jitter-ms"),
        ("--jitter-ms=-5", "--jitter-ms"),
        ("--sitl-boot-delay=1e300", "--sitl-boot-delay"),
        ("--kill=0@1e300", "--kill"),
        ("--speedup=0", "--speedup"),
        ("--loss=1.5", "--loss"),
    ] {
        let o = companion(&[
            "fly",
            &repo("configs/narrow-passage.toml"),
            "--sitl",
            "--out",
            out.to_str().unwrap(),
            "--no-plots",
            flag,
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{flag}: {err}");
        assert!(err.contains(named), "{flag}: {err}");
        assert!(!err.contains("panicked"), "{flag}: {err}");
        // One line, numbers short: 1e300, not 301 digits.
        assert_eq!(err.trim().lines().count(), 1, "{flag}: {err}");
        assert!(err.len() < 200, "{flag}: {err}");
    }
    let o = companion(&[
        "sweep",
        &repo("configs/table"),
        "--jobs",
        "0",
        "--out",
        "/tmp/x",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// `companion fly SCENARIO --sitl --in-memory` into `out`, with `extra` flags.
fn fly_in_memory(scenario: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "fly",
        scenario,
        "--sitl",
        "--in-memory",
        "--out",
        out.to_str().unwrap(),
        "--no-plots",
    ];
    args.extend_from_slice(extra);
    companion(&args)
}

#[test]
fn a_bad_signing_key_is_named_with_its_file_and_rule() {
    let out = tmp("bad-key");
    let short = out.join("short.key");
    std::fs::write(&short, "abcd\n").unwrap();
    let zero = out.join("zero.key");
    std::fs::write(&zero, "00".repeat(32)).unwrap();
    for (file, rule) in [
        ("/nonexistent/fleet.key", "No such file"),
        (short.to_str().unwrap(), "64 hexadecimal digits"),
        (zero.to_str().unwrap(), "zero"),
    ] {
        let np = repo("configs/narrow-passage.toml");
        let o = fly_in_memory(&np, &out, &["--signing-key", file]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{file}: {err}");
        assert!(err.contains("--signing-key") && err.contains(file), "{err}");
        assert!(err.contains(rule), "{file}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // From the scenario: the field is named, and the file is found beside the scenario.
    let sc = write_scenario(
        &out,
        "keyed",
        "[mission]\nsigning_key = \"missing.key\"\n",
        None,
    );
    let o = fly_in_memory(sc.to_str().unwrap(), &out, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("mission.signing_key") && err.contains("missing.key"),
        "{err}"
    );
    std::fs::write(out.join("missing.key"), "5a".repeat(32)).unwrap();
    let o = fly_in_memory(sc.to_str().unwrap(), &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    assert!(
        timing["signing"]["accepted"].as_u64().unwrap() > 1000,
        "{}",
        timing["signing"]
    );
    assert_eq!(timing["signing"]["unsigned"], 0);
}
