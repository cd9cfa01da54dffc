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
