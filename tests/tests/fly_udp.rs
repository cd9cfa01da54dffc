//! Smoke tests of the UDP driver: the flight core over real sockets on loopback against the
//! bundled SITL started in-process, lock-stepped so no wall-clock margin matters.

use companion::fly::SitlOptions;
use integration_tests::flights::{assert_safe, narrow_passage, udp_flight};
use proto::autopilot::Flavour;

#[test]
fn px4_lockstep_flight_over_udp_is_safe_and_writes_everything() {
    let sc = narrow_passage();
    let mut o = SitlOptions::new(Flavour::Px4);
    o.lockstep = true;
    let (r, out) = udp_flight("udp-px4", sc.clone(), o);
    assert_safe(&r, sc.params.r_a);
    for f in [
        "trajectory.csv",
        "metrics.csv",
        "summary.json",
        "flight.tlog",
        "timing.json",
    ] {
        assert!(out.join(f).exists(), "{f} written");
    }
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    assert_eq!(timing["clock"], "sim");
    assert_eq!(timing["routing"]["foreign_source"], 0);
}

#[test]
fn vehicles_behind_one_port_are_told_apart_by_system_id() {
    let sc = narrow_passage();
    let mut o = SitlOptions::new(Flavour::ArduPilot);
    o.lockstep = true;
    o.shared_port = true;
    let (r, _) = udp_flight("udp-shared-port", sc.clone(), o);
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

/// Two lock-stepped flights over UDP with the same seed write the same trajectory, byte for
/// byte: the client takes turns with the simulation, so no input depends on the scheduler.
fn twice(name: &str, o: SitlOptions) -> (companion::fly::FlyReport, String) {
    let sc = narrow_passage();
    let (a, out_a) = udp_flight(&format!("{name}-a"), sc.clone(), o.clone());
    let (b, out_b) = udp_flight(&format!("{name}-b"), sc, o);
    let read = |d: &std::path::Path| std::fs::read_to_string(d.join("trajectory.csv")).unwrap();
    let (ta, tb) = (read(&out_a), read(&out_b));
    assert!(ta == tb, "{name}: the two runs differ");
    assert_eq!(a.summary.steps, b.summary.steps);
    (a, ta)
}

#[test]
fn lockstep_over_udp_is_deterministic_without_and_with_faults() {
    let r_a = narrow_passage().params.r_a;
    let clean = SitlOptions {
        lockstep: true,
        ..SitlOptions::new(Flavour::Px4)
    };
    let (r, clean_track) = twice("udp-det-clean", clean.clone());
    assert_safe(&r, r_a);
    assert!(clean_track.lines().count() > 1000, "a whole flight");
    let mut faulty = clean;
    faulty.faults.loss = 0.05;
    faulty.faults.jitter = std::time::Duration::from_millis(20);
    faulty.faults.duplicate = 0.02;
    faulty.faults.reorder = 0.02;
    let (r, faulty_track) = twice("udp-det-faults", faulty);
    assert_safe(&r, r_a);
    assert!(faulty_track != clean_track, "the faults changed the flight");
    let sitl = r.sitl.as_ref().unwrap();
    assert_eq!(sitl.lockstep_timeouts, 0, "no wait timed on the wall");
}

#[test]
fn a_death_in_a_lockstepped_flight_costs_no_wall_clock_wait() {
    let mut o = SitlOptions::new(Flavour::ArduPilot);
    o.lockstep = true;
    o.kill = vec![(1, std::time::Duration::from_secs(20))];
    let (r, _) = twice("udp-det-kill", o);
    assert_eq!(r.outcome, companion::fly::Outcome::Reached, "{r:?}");
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, companion::fly::Event::Left { .. })),
        "the killed vehicle left the formation"
    );
    assert_eq!(r.sitl.as_ref().unwrap().lockstep_timeouts, 0);
}

#[test]
fn lockstep_is_deterministic_at_larger_n_and_behind_one_port() {
    for (n, shared) in [(25, false), (100, true)] {
        let mut file = narrow_passage().file;
        file.formation.n = n;
        file.start.spread = 3.0;
        file.world.bounds = None;
        // 10 s of formation flight: enough to interleave every vehicle's traffic.
        file.run.max_steps = 500;
        let sc = proto::Scenario::from_file(file, std::path::Path::new("n.toml")).unwrap();
        let o = SitlOptions {
            lockstep: true,
            shared_port: shared,
            ..SitlOptions::new(Flavour::Px4)
        };
        let name = format!("udp-det-{n}");
        let (a, out_a) = udp_flight(&format!("{name}-a"), sc.clone(), o.clone());
        let (b, out_b) = udp_flight(&format!("{name}-b"), sc, o);
        let read = |d: &std::path::Path| std::fs::read(d.join("trajectory.csv")).unwrap();
        assert!(read(&out_a) == read(&out_b), "n = {n}: the two runs differ");
        assert_eq!(a.summary.steps, b.summary.steps, "n = {n}");
        assert_eq!(a.sitl.as_ref().unwrap().lockstep_timeouts, 0, "n = {n}");
    }
}

#[test]
fn more_than_one_network_of_vehicles_behind_shared_ports() {
    // 260 vehicles: networks of 250 and 10, system ids 1..=250 and 1..=10 again.
    let mut file = narrow_passage().file;
    file.formation.n = 260;
    file.start.spread = 5.0;
    file.world.narrow_passage = None;
    file.world.bounds = None;
    file.goal.position = [1000.0, 3.5];
    file.run.max_steps = 100;
    let sc = proto::Scenario::from_file(file, std::path::Path::new("n.toml")).unwrap();
    let o = SitlOptions {
        lockstep: true,
        shared_port: true,
        ..SitlOptions::new(Flavour::Px4)
    };
    let (m, _) =
        integration_tests::flights::memory_flight("memory-networks", sc.clone(), o.clone());
    assert!(
        m.events
            .iter()
            .any(|e| matches!(e, companion::fly::Event::FormationStarted { vehicles: 260 })),
        "in memory too"
    );
    let (r, _) = udp_flight("udp-networks", sc, o);
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, companion::fly::Event::FormationStarted { vehicles: 260 })),
        "every vehicle of both networks joined: {:?}",
        &r.events[..r.events.len().min(20)]
    );
    assert_eq!(r.summary.steps, 100);
    let endpoints: std::collections::BTreeSet<&str> = r
        .port_map
        .lines()
        .skip(1)
        .filter_map(|l| l.split(" via ").nth(1)?.split(' ').next())
        .collect();
    assert_eq!(
        endpoints.len(),
        2,
        "one endpoint per network: {endpoints:?}"
    );
    assert!(
        r.port_map.contains("slot 250: system 1 via"),
        "{}",
        &r.port_map[..200]
    );
}

/// A closed stdout and stderr (`companion fly ... 2>&1 | head`, a `tee` that was killed) lose
/// lines and nothing else: the flight goes on to the goal and leaves its run directory. A
/// line that failed to write used to panic in whichever task logged it: the flight's (the
/// vehicles left on their last set-point), or the bundled SITL's (the lock-stepped flight
/// then waited for a turn that never came).
#[test]
fn a_closed_terminal_does_not_stop_a_flight() {
    use integration_tests::{companion_binary, flights::out_dir, repo_path};
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};

    let out = out_dir("closed-terminal");
    let mut child = Command::new(companion_binary())
        .arg("fly")
        .arg(repo_path("configs/narrow-passage.toml"))
        .args(["--sitl", "--lockstep", "--no-plots", "--out"])
        .arg(&*out)
        // Every datagram logged, on both sides: each write after the close fails.
        .env("RUST_LOG", "trace")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run companion");
    let mut first = String::new();
    BufReader::new(child.stderr.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    drop(child.stdout.take());
    // Only a guard against a hang: the flight takes a second or two.
    let give_up = Instant::now() + Duration::from_secs(600);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > give_up {
            child.kill().unwrap();
            panic!("the flight hung once its terminal was closed");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status} (first line: {first})");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["reached_goal"], true, "{summary}");
}
