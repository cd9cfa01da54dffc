//! End-to-end flights: the companion against the bundled SITL over real UDP on loopback.

use companion::fly::mission::Outcome;
use companion::fly::{FlyOptions, FlyReport, SitlOptions, fly};
use companion::simulate::simulate_to_dir;
use integration_tests::repo_path;
use proto::Scenario;
use proto::autopilot::Flavour;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn narrow_passage() -> Scenario {
    Scenario::load(&repo_path("configs/narrow-passage.toml")).unwrap()
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fly-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run(opts: FlyOptions) -> FlyReport {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(fly(opts)).unwrap()
}

fn sitl_flight(name: &str, sc: Scenario, sitl: SitlOptions) -> (FlyReport, PathBuf) {
    let out = out_dir(name);
    // Lock-stepped flights also land at the end (sim time is cheap there).
    let land = sitl.lockstep;
    let r = run(FlyOptions {
        scenario: sc,
        seed: 1,
        out: out.clone(),
        land,
        flavour: None,
        sitl: Some(sitl),
    });
    (r, out)
}

type Track = HashMap<(u64, usize), (f64, f64)>;

fn trajectory(dir: &Path) -> Track {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                (f[0].parse().unwrap(), f[2].parse().unwrap()),
                (f[3].parse().unwrap(), f[4].parse().unwrap()),
            )
        })
        .collect()
}

fn assert_safe(r: &FlyReport, r_a: f64) {
    assert_eq!(r.outcome, Outcome::Reached, "{r:?}");
    assert!(r.summary.reached_goal);
    assert!(
        r.summary.min_pair_distance_after_start > r_a,
        "{:?}",
        r.summary
    );
    assert_eq!(r.summary.collisions, 0, "{:?}", r.summary);
    let sitl = r.sitl.as_ref().unwrap();
    assert!(
        sitl.collisions.is_empty(),
        "the SITL saw collisions: {:?}",
        sitl.collisions
    );
}

fn lockstep_matches_simulate(flavour: Flavour) {
    let sc = narrow_passage();
    let mut o = SitlOptions::new(flavour);
    o.lockstep = true;
    o.ideal = true;
    let (r, out) = sitl_flight(&format!("lockstep-{flavour}"), sc.clone(), o);
    assert_safe(&r, sc.params.r_a);
    let sim_dir = out_dir(&format!("sim-{flavour}"));
    let s = simulate_to_dir(&sc, 1, &sim_dir, || 0.0).unwrap();
    assert_eq!(r.summary.steps, s.steps, "same number of control steps");
    let (a, b) = (trajectory(&out), trajectory(&sim_dir));
    assert_eq!(a.len(), b.len());
    let worst = b
        .iter()
        .map(|(k, p)| {
            let q = a[k];
            ((q.0 - p.0).powi(2) + (q.1 - p.1).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-3,
        "flown trajectory deviates from simulate by {worst} m"
    );
    for f in ["metrics.csv", "summary.json", "flight.tlog", "timing.json"] {
        assert!(out.join(f).exists(), "{f} written");
    }
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    for v in timing["vehicles"].as_array().unwrap() {
        // 50 Hz telemetry in sim time.
        let hz = v["telemetry_rate_hz"].as_f64().unwrap();
        assert!((hz - 50.0).abs() < 5.0, "{v}");
        assert!(v["setpoints_sent"].as_u64().unwrap() >= r.summary.steps);
    }
}

#[test]
fn px4_lockstep_flight_matches_simulate() {
    lockstep_matches_simulate(Flavour::Px4);
}

#[test]
fn ardupilot_lockstep_flight_matches_simulate() {
    lockstep_matches_simulate(Flavour::ArduPilot);
}

#[test]
fn lossy_jittery_link_still_reaches_the_goal() {
    // Not lock-step: the SITL runs on its own clock (5x real time to keep the test short;
    // every rate, timeout and fault runs in sim time) with 5 % loss and 20 ms jitter each way.
    let sc = narrow_passage();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let mut o = SitlOptions::new(flavour);
        o.speedup = 5.0;
        o.faults.loss = 0.05;
        o.faults.jitter = Duration::from_millis(20);
        let (r, out) = sitl_flight(&format!("lossy-{flavour}"), sc.clone(), o);
        assert_safe(&r, sc.params.r_a);
        let timing: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap())
                .unwrap();
        let gaps: u64 = timing["vehicles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v["sequence_gaps"].as_u64().unwrap())
            .sum();
        assert!(gaps > 0, "5 % loss shows up as sequence gaps");
    }
}

#[test]
fn a_killed_vehicle_leaves_four_that_reform_and_reach_the_goal() {
    let sc = narrow_passage();
    let mut o = SitlOptions::new(Flavour::Px4);
    o.lockstep = true;
    // The right wingtip (slot 4) dies during the formation flight.
    o.kill = vec![(4, Duration::from_secs(20))];
    let (r, out) = sitl_flight("kill", sc.clone(), o);
    assert_safe(&r, sc.params.r_a);
    let traj = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let last_step: u64 = traj
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let at_end: Vec<usize> = traj
        .lines()
        .skip(1)
        .filter(|l| l.starts_with(&format!("{last_step},")))
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    assert_eq!(
        at_end,
        vec![0, 1, 2, 3],
        "four vehicles fly on, the dead one left"
    );
}
