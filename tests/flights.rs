//! Flights against the bundled SITL, shared by the end-to-end tests.

use crate::repo_path;
use companion::fly::mission::Outcome;
use companion::fly::{FlyOptions, FlyReport, SitlOptions, fly};
use proto::Scenario;
use std::path::PathBuf;

pub fn narrow_passage() -> Scenario {
    Scenario::load(&repo_path("configs/narrow-passage.toml")).unwrap()
}

pub fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fly-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

pub fn run(opts: FlyOptions) -> FlyReport {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(fly(opts)).unwrap()
}

pub fn sitl_flight(name: &str, sc: Scenario, sitl: SitlOptions) -> (FlyReport, PathBuf) {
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

/// The flight reached the goal with no pair inside r_a and no obstacle entered, by our
/// telemetry and by the SITL's own account.
pub fn assert_safe(r: &FlyReport, r_a: f64) {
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
