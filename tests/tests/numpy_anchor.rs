//! The numpy port that `benches/control.rs` times against ours computes the same run: the
//! same number of steps, the same final positions and the same closest pair as
//! `companion::sim::Simulation` on the reference narrow passage. A speed ratio against a port
//! that computed something else would mean nothing.
//!
//! Skips with one line where python3 or the package registry is absent (a failure under
//! `VSHAPE_REQUIRE=1`).

use companion::sim::Simulation;
use integration_tests::{python_venv, repo_path};
use proto::Scenario;
use proto::grid::min_pair_distance;
use std::process::Command;

const SCENARIO: &str = "configs/reference/narrow-passage.toml";

/// Within this (m) the two runs count as the same: the ports differ only in the last bit of
/// a few `exp` results, which the run carries forward far below a micrometre.
const TOLERANCE: f64 = 1e-6;

#[test]
fn numpy_port_runs_the_same_reference_narrow_passage() {
    let Some(python) = python_venv(env!("CARGO_TARGET_TMPDIR"), "numpy", &["numpy"]) else {
        return;
    };
    let scenario = repo_path(SCENARIO);
    let out = Command::new(&python)
        .arg(repo_path("companion/benches/numpy_reference.py"))
        .arg("--check")
        .arg("--scenario")
        .arg(&scenario)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "numpy_reference.py --check failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let sc = Scenario::load(&scenario).unwrap();
    let mut sim = Simulation::new(&sc, sc.run.seed).unwrap();
    let mut min_pair = f64::INFINITY;
    let mut positions = Vec::new();
    let outcome = sim.run(|s| {
        positions.clear();
        positions.extend(s.states().iter().map(|u| u.p));
        min_pair = min_pair.min(min_pair_distance(&positions, sc.params.r_s));
    });
    assert!(outcome.reached_goal);

    assert_eq!(py["steps"].as_u64().unwrap(), outcome.steps, "steps");
    assert_eq!(py["reached_goal"], true);
    let finals = py["final_positions"].as_array().unwrap();
    assert_eq!(finals.len(), sim.states().len());
    let max_diff = finals
        .iter()
        .zip(sim.states())
        .map(|(p, s)| {
            let x = p[0].as_f64().unwrap();
            let y = p[1].as_f64().unwrap();
            (x - s.p.x).hypot(y - s.p.y)
        })
        .fold(0.0, f64::max);
    let pair_diff = (py["min_pair_distance"].as_f64().unwrap() - min_pair).abs();
    eprintln!(
        "numpy {}: {} steps, final positions within {max_diff:.1e} m, closest pair {min_pair:.6} m (within {pair_diff:.1e} m)",
        py["numpy"].as_str().unwrap_or("?"),
        outcome.steps
    );
    assert!(
        max_diff <= TOLERANCE,
        "final positions differ by {max_diff} m"
    );
    assert!(
        pair_diff <= TOLERANCE,
        "closest pair differs by {pair_diff} m"
    );
}
