//! A soak of three real PX4 SITL autopilots (`../shared/autopilots`, or `VSHAPE_PX4_DIR`) as a
//! user runs it: `companion soak configs/real/px4-soak-3.toml` for two minutes of formation
//! flight on the wall clock, there and back with a turn at the far end. What the real autopilot
//! must show: the turn is safe (no pair inside r_a, no wall), the positions come at the asked
//! 50 Hz, the timing is judged window by window, and the bundled SITL predicts the same soak.

use integration_tests::autopilots::{ATTEMPTS, Autopilots};
use integration_tests::scratch::Scratch;
use integration_tests::{companion_binary, repo_path};
use proto::autopilot::Flavour;
use std::path::Path;
use std::process::Command;

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `companion soak` of the real-PX4 soak course for 120 s into `out`, with `extra` flags.
fn soak(out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(companion_binary())
        .arg("soak")
        .arg(repo_path("configs/real/px4-soak-3.toml"))
        .args(["--duration", "120s", "--no-plots", "--out"])
        .arg(out)
        .args(extra)
        .env("RUST_LOG", "warn")
        .env("NO_COLOR", "1")
        .output()
        .expect("run companion")
}

#[test]
fn px4_soak_turns_safely_and_keeps_its_streams() {
    let dir = Scratch::new("vshape-real-soak", "px4");
    let mut attempt = 0;
    let (o, text) = loop {
        attempt += 1;
        let Some(ap) = Autopilots::start(Flavour::Px4, 3, 1.0) else {
            return;
        };
        let _ = std::fs::remove_dir_all(&dir);
        let o = soak(&dir.join("real"), &[]);
        let text = format!(
            "{}{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr),
            ap.consoles()
        );
        eprintln!("{}", String::from_utf8_lossy(&o.stdout));
        let fault = ap.own_fault();
        drop(ap);
        let safe = std::fs::read_to_string(dir.join("real/summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .is_some_and(|v| v["safe"] == true);
        // An unsafe flight under a starved autopilot simulation says nothing of the
        // companion: fly again, once.
        match fault {
            Some(f) if !safe && attempt < ATTEMPTS => {
                eprintln!("attempt {attempt}: the autopilot failed on its own ({f}); flying again");
            }
            _ => break (o, text),
        }
    };
    let summary = json(&dir.join("real/summary.json"));
    let timing = json(&dir.join("real/timing.json"));
    let v = &timing["verdict"];
    // 0 when every threshold passed; 1 only for thresholds on a machine too loaded to keep
    // real-time autopilots at their rates, never for the flight itself.
    assert!(matches!(o.status.code(), Some(0 | 1)), "{text}");
    assert!(text.contains("completed"), "the soak flew its time: {text}");
    assert_eq!(summary["safe"], true, "{summary}\n{text}");
    let r_a = summary["r_a"].as_f64().unwrap();
    let closest = summary["min_pair_distance_after_start"].as_f64().unwrap();
    assert!(closest > r_a, "closest pair {closest}");
    assert!(summary["min_obstacle_clearance"].as_f64().unwrap() > 0.0);
    let laps: f64 = text
        .split("s of formation flight, ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|l| l.parse().ok())
        .unwrap();
    assert!(laps >= 1.0, "there and back in 120 s: {laps} laps");
    assert!(v["windows_judged"].as_u64().unwrap() >= 10, "{v}");
    for s in timing["vehicles"].as_array().unwrap() {
        let hz = s["telemetry_rate_hz"].as_f64().unwrap();
        assert!(hz > 40.0, "system {}: {hz} Hz", s["system_id"]);
    }
    if o.status.code() == Some(1) {
        eprintln!("timing thresholds failed on this machine: {v}");
    }
    // The bundled PX4, in memory: the same soak, the same laps, the closest pair within 0.1 m.
    let b = soak(&dir.join("bundled"), &["--sitl", "--in-memory"]);
    assert_eq!(
        b.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&b.stdout)
    );
    let bs = json(&dir.join("bundled/summary.json"));
    let bc = bs["min_pair_distance_after_start"].as_f64().unwrap();
    eprintln!("real soak: {laps} laps, closest pair {closest:.3} m; bundled: closest {bc:.3} m");
    assert!((bc - closest).abs() < 0.1, "real {closest}, bundled {bc}");
    assert!(String::from_utf8_lossy(&b.stdout).contains(&format!("{laps:.1} laps")));
}
