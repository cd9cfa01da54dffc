//! The flight's .tlog is standard: pymavlink (installed into a venv by this test) reads every
//! frame of it back.

use companion::fly::{FlyOptions, SitlOptions, fly};
use integration_tests::scratch::Scratch;
use integration_tests::{python_venv, repo_path};
use proto::Scenario;
use proto::autopilot::Flavour;
use std::process::Command;

const READER: &str = r#"
import json, os, sys
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
m = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega")
counts, systems, last_t, monotonic = {}, set(), 0.0, True
while True:
    msg = m.recv_match(blocking=False)
    if msg is None:
        break
    t = msg.get_type()
    if t == "BAD_DATA":
        counts["BAD_DATA"] = counts.get("BAD_DATA", 0) + 1
        continue
    counts[t] = counts.get(t, 0) + 1
    systems.add(msg.get_srcSystem())
    ts = getattr(msg, "_timestamp", 0.0)
    monotonic = monotonic and ts >= last_t - 1e-6
    last_t = ts
print(json.dumps({"counts": counts, "systems": sorted(systems), "monotonic": monotonic}))
"#;

#[test]
fn pymavlink_reads_the_flight_tlog() {
    let Some(python) = python_venv(
        env!("CARGO_TARGET_TMPDIR"),
        "pymavlink",
        &["pymavlink>=2.4,<2.5"],
    ) else {
        return;
    };
    let sc = Scenario::load(&repo_path("configs/narrow-passage.toml")).unwrap();
    let out = Scratch::new("tlog-test", "flight");
    let mut sitl = SitlOptions::new(Flavour::Px4);
    sitl.lockstep = true;
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut o = FlyOptions::new(sc, 1, out.to_path_buf());
    o.sitl = Some(sitl);
    let r = rt.block_on(fly(o)).unwrap();
    assert!(r.summary.reached_goal);
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    let frames = timing["tlog_frames"].as_u64().unwrap();

    let o = Command::new(&python)
        .arg("-c")
        .arg(READER)
        .arg(out.join("flight.tlog"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let counts = v["counts"].as_object().unwrap();
    let total: u64 = counts.values().map(|c| c.as_u64().unwrap()).sum();
    assert!(counts.get("BAD_DATA").is_none(), "{counts:?}");
    assert_eq!(
        total, frames,
        "pymavlink reads every frame we logged: {counts:?}"
    );
    assert!(counts["LOCAL_POSITION_NED"].as_u64().unwrap() > 5 * r.summary.steps);
    assert!(counts["SET_POSITION_TARGET_LOCAL_NED"].as_u64().unwrap() >= 5 * r.summary.steps);
    assert!(
        counts["COMMAND_ACK"].as_u64().unwrap() >= 15,
        "mode, arm and interval ACKs"
    );
    let systems: Vec<u64> = v["systems"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_u64().unwrap())
        .collect();
    assert_eq!(
        systems,
        vec![1, 2, 3, 4, 5, 255],
        "the vehicles and the companion"
    );
    assert_eq!(v["monotonic"], true, "timestamps never go back");
}
