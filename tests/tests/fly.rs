//! End-to-end flights: the companion against the bundled SITL over real UDP on loopback.

use companion::fly::SitlOptions;
use companion::simulate::simulate_to_dir;
use integration_tests::flights::{assert_safe, narrow_passage, out_dir, sitl_flight};
use proto::autopilot::Flavour;
use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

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

#[test]
fn vehicles_behind_one_port_are_told_apart_by_system_id() {
    let sc = narrow_passage();
    let mut o = SitlOptions::new(Flavour::ArduPilot);
    o.lockstep = true;
    o.shared_port = true;
    let (r, _) = sitl_flight("shared-port", sc.clone(), o);
    assert_safe(&r, sc.params.r_a);
    assert_eq!(r.port_map.matches("udpout:").count(), 5);
    let first = r
        .port_map
        .lines()
        .nth(1)
        .unwrap()
        .split(" via ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap();
    assert!(
        r.port_map.lines().skip(1).all(|l| l.contains(first)),
        "one endpoint for all: {}",
        r.port_map
    );
}
