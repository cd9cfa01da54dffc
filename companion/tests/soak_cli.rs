//! `companion soak` and `companion monitor` on the command line: exit codes 0 pass, 1 fail,
//! 2 bad input, and the run directory they leave.
#![cfg(feature = "sitl")]

use std::path::PathBuf;

mod common;

use common::{companion, repo, stderr};

fn tmp(name: &str) -> PathBuf {
    let d = common::fresh_dir("soak-cli", name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn soak(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let course = repo("configs/soak.toml");
    let mut args = vec![
        "soak",
        course.as_str(),
        "--sitl",
        "--in-memory",
        "--duration",
        "70s",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    companion(&args)
}

#[test]
fn a_clean_soak_exits_0_and_a_killed_vehicle_exits_1_naming_it() {
    let dir = tmp("exit");
    let o = soak(&dir.join("clean"), &[]);
    assert_eq!(o.status.code(), Some(0), "{}{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("PASS"), "{}", stdout(&o));
    for f in [
        "timing.json",
        "timing.jsonl",
        "flight.tlog",
        "trajectory.csv",
    ] {
        assert!(dir.join("clean").join(f).exists(), "{f}");
    }
    let o = soak(&dir.join("kill"), &["--kill", "1@45"]);
    let text = stdout(&o);
    assert_eq!(o.status.code(), Some(1), "{text}{}", stderr(&o));
    assert!(
        text.contains("FAIL min_rate LOCAL_POSITION_NED") && text.contains("first by system 2"),
        "{text}"
    );
}

#[test]
fn bad_soak_input_is_named_and_exits_2() {
    let dir = tmp("bad");
    let text = std::fs::read_to_string(repo("configs/soak.toml")).unwrap();
    let file = dir.join("bad-soak.toml");
    std::fs::write(
        &file,
        format!("{text}\n[soak]\nmax_loss = 2.0\n[soak.streams.NOT_A_MESSAGE]\nmin_rate_hz = 1\n"),
    )
    .unwrap();
    let o = companion(&["soak", file.to_str().unwrap(), "--sitl", "--in-memory"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("bad-soak.toml") && err.contains("soak.max_loss"),
        "{err}"
    );
    let o = companion(&["soak", &repo("configs/soak.toml"), "--duration", "soon"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--duration") && err.contains("soon"), "{err}");
}

/// The monitor against the bundled SITL (started in this process, real UDP on loopback): it
/// hears every vehicle once its heartbeat tells them where it is, and sends nothing else.
#[test]
fn the_monitor_hears_every_vehicle_and_sends_only_heartbeats() {
    let dir = tmp("monitor");
    let course = std::fs::read_to_string(repo("configs/soak.toml")).unwrap();
    let scenario = dir.join("windows.toml");
    std::fs::write(&scenario, format!("{course}\n[soak]\nwindow_s = 1.0\n")).unwrap();
    let sc = proto::Scenario::load(&scenario).unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let opts = sitl_sim::rig::RigOptions::new(proto::autopilot::Flavour::Px4);
    let rig = rt
        .block_on(sitl_sim::rig::Rig::start(&sc, 1, &opts))
        .unwrap();
    let urls: Vec<String> = rig.vehicles()[..3]
        .iter()
        .map(|v| format!("udpout:{}", v.address))
        .collect();
    let out = dir.join("run");
    let mut args = vec!["monitor"];
    args.extend(urls.iter().map(String::as_str));
    args.extend([
        "--heartbeat",
        "--duration",
        "4s",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let o = companion(&args);
    let sim = rt.block_on(rig.stop());
    // Pass or fail depends on how loaded the machine is; bad input it is not.
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    let mut systems: Vec<u64> = t["run"]["sources"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["system_id"].as_u64().unwrap())
        .collect();
    systems.sort();
    assert_eq!(systems, [1, 2, 3], "{t}");
    for s in t["run"]["sources"].as_array().unwrap() {
        let names: Vec<&str> = s["streams"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x["name"].as_str().unwrap())
            .collect();
        assert!(
            names.contains(&"HEARTBEAT") && names.contains(&"LOCAL_POSITION_NED"),
            "{names:?}"
        );
    }
    assert!(t["tlog_frames"].as_u64().unwrap() > 0);
    assert!(t["cpu_s"].as_f64().is_some());
    let lines = std::fs::read_to_string(out.join("timing.jsonl")).unwrap();
    assert!(lines.lines().count() >= 2, "{lines}");
    // Nothing but heartbeats reached the vehicles: no command, no set-point.
    for v in &sim.vehicles[..3] {
        let s = &v.vehicle;
        assert_eq!(
            (s.commands, s.setpoints_accepted + s.setpoints_ignored),
            (0, 0),
            "{v:?}"
        );
    }
}
