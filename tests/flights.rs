//! Flights against the bundled SITL, shared by the end-to-end tests: in memory on a virtual
//! clock (most tests), or over UDP on loopback (the smoke tests).

use crate::repo_path;
use crate::scratch::Scratch;
use companion::fly::harness::{Direction, Hooks, fly_in_memory_with};
use companion::fly::{FlyOptions, FlyReport, Outcome, SitlOptions, fly};
use proto::Scenario;
use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

pub fn narrow_passage() -> Scenario {
    Scenario::load(&repo_path("configs/narrow-passage.toml")).unwrap()
}

/// A flight's output directory, removed when dropped unless the test fails.
pub fn out_dir(name: &str) -> Scratch {
    Scratch::new("fly-test", name)
}

pub fn options(name: &str, sc: Scenario, sitl: SitlOptions, land: bool) -> (FlyOptions, Scratch) {
    let out = out_dir(name);
    let mut o = FlyOptions::new(sc, 1, out.to_path_buf());
    o.land = land;
    // The companion holds the key the SITL holds, as `fly --sitl --signing-key` does.
    o.signing_key = sitl.signing_key.clone();
    o.sitl = Some(sitl);
    (o, out)
}

/// A flight in memory (seed 1, landing at the end) with a test's hooks.
pub fn memory_flight_with(
    name: &str,
    sc: Scenario,
    sitl: SitlOptions,
    hooks: Hooks<'_>,
) -> (FlyReport, Scratch) {
    let (o, out) = options(name, sc, sitl, true);
    (fly_in_memory_with(&o, hooks).unwrap(), out)
}

pub fn memory_flight(name: &str, sc: Scenario, sitl: SitlOptions) -> (FlyReport, Scratch) {
    memory_flight_with(name, sc, sitl, Hooks::default())
}

/// Hooks that only tap.
pub fn tapped<'a>(tap: impl FnMut(Duration, Direction, usize, &[u8]) -> bool + 'a) -> Hooks<'a> {
    Hooks {
        tap: Box::new(tap),
        ..Hooks::default()
    }
}

/// A flight over UDP on loopback against the SITL started in-process.
pub fn udp_flight(name: &str, sc: Scenario, sitl: SitlOptions) -> (FlyReport, Scratch) {
    let land = sitl.lockstep;
    let (o, out) = options(name, sc, sitl, land);
    let rt = companion::fly::runtime(&o).unwrap();
    (rt.block_on(fly(o)).unwrap(), out)
}

/// The flight reached the goal with no pair inside r_a and no obstacle entered, by our
/// telemetry and by the SITL's own account.
pub fn assert_safe(r: &FlyReport, r_a: f64) {
    assert_eq!(r.outcome, Outcome::Reached, "{r:?}");
    assert!(r.summary.reached_goal && r.summary.safe, "{:?}", r.summary);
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

/// trajectory.csv as (step, vehicle) -> (x, y).
pub type Track = HashMap<(u64, usize), (f64, f64)>;

pub fn trajectory(dir: &Path) -> Track {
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

/// trajectory.csv's `active` letters as (step, vehicle) -> letters.
pub fn active_letters(dir: &Path) -> HashMap<(u64, usize), String> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let key = (f[0].parse().unwrap(), f[2].parse().unwrap());
            (key, f[8].to_owned())
        })
        .collect()
}

/// Largest distance between the same sample of two tracks (which must hold the same keys).
pub fn worst_deviation(a: &Track, b: &Track) -> f64 {
    assert_eq!(a.len(), b.len(), "same samples");
    b.iter()
        .map(|(k, p)| {
            let q = a[k];
            (q.0 - p.0).hypot(q.1 - p.1)
        })
        .fold(0.0, f64::max)
}

/// The vehicle indices flying at the last step of a run.
pub fn flying_at_end(dir: &Path) -> Vec<usize> {
    let traj = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let last: String = traj
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_owned();
    traj.lines()
        .skip(1)
        .filter(|l| l.split(',').next() == Some(last.as_str()))
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect()
}

/// Whether a datagram holds a message with this id.
pub fn carries(bytes: &[u8], msg_id: u32) -> bool {
    use mavlink::Message;
    let mut found = false;
    let mut st = proto::wire::WireStats::default();
    proto::wire::parse_datagram(bytes, &mut st, |_, m| found |= m.message_id() == msg_id);
    found
}
