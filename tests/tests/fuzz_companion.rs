//! The companion's link layer under fuzz: 10^5 hostile datagrams (random, truncated,
//! bit-flipped, CRC-valid with wild contents) never panic it, never grow its memory, and
//! change nothing in a flight.

use companion::fly::harness::Hooks;
use companion::fly::{Outcome, SitlOptions};
use integration_tests::flights::{assert_safe, memory_flight, memory_flight_with, narrow_passage};
use integration_tests::fuzz::{Fuzzer, flight_core, hostile, rss_bytes};
use proto::autopilot::Flavour;
use std::net::SocketAddr;
use std::time::Duration;

const DATAGRAMS: usize = 100_000;

#[test]
fn a_flight_under_a_hundred_thousand_hostile_datagrams_flies_as_a_clean_one() {
    let sc = narrow_passage();
    let o = || SitlOptions::new(Flavour::Px4);
    let (_, clean) = memory_flight("fuzz-clean", sc.clone(), o());
    let mut fz = Fuzzer::new(7, (1..=5).collect());
    // Spread over the whole flight, start-up included (the in-memory vehicles are at
    // 127.0.0.1:40001 and up).
    let inject = (0..DATAGRAMS)
        .map(|k| {
            let (from, v, d) = hostile(&mut fz, k, 40_000);
            (Duration::from_micros(k as u64 * 400), from, v, d)
        })
        .collect();
    let (r, out) = memory_flight_with(
        "fuzz-flight",
        sc.clone(),
        o(),
        Hooks {
            inject,
            ..Hooks::default()
        },
    );
    assert_eq!(r.outcome, Outcome::Reached, "{:?}", r.events);
    assert_safe(&r, sc.params.r_a);
    assert_eq!(
        std::fs::read(clean.join("trajectory.csv")).unwrap(),
        std::fs::read(out.join("trajectory.csv")).unwrap(),
        "the hostile datagrams changed the flight"
    );
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    let routing = &timing["routing"];
    assert!(
        routing["foreign_source"].as_u64().unwrap() > 10_000,
        "{routing}"
    );
}

#[test]
fn the_flight_core_takes_hostile_datagrams_in_constant_memory_and_still_connects() {
    let mut c = flight_core();
    let mut fz = Fuzzer::new(11, (1..=5).collect());
    let mut rss = Vec::new();
    for k in 0..DATAGRAMS {
        let now = Duration::from_micros(k as u64 * 100);
        let (from, v, d) = hostile(&mut fz, k, 41_000);
        c.handle_datagram(now, c.link_of(v), from, &d);
        while !matches!(c.poll_output(), companion::fly::outbox::Output::Timeout(_)) {}
        if k == DATAGRAMS / 10 || k == DATAGRAMS - 1 {
            rss.push(rss_bytes());
        }
    }
    if let [Some(a), Some(b)] = rss[..] {
        // Counters only: 9 x 10^4 more datagrams may not cost 8 MiB.
        assert!(
            b.saturating_sub(a) < 8 << 20,
            "RSS grew from {a} to {b} bytes"
        );
    }
    // Still a working link: a real heartbeat from vehicle 1 is heard and answered.
    let hb = mavlink::dialects::ardupilotmega::MavMessage::HEARTBEAT(
        mavlink::dialects::ardupilotmega::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: mavlink::dialects::ardupilotmega::MavType::MAV_TYPE_QUADROTOR,
            autopilot: mavlink::dialects::ardupilotmega::MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: mavlink::dialects::ardupilotmega::MavModeFlag::empty(),
            system_status: mavlink::dialects::ardupilotmega::MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        },
    );
    let header = mavlink::MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let now = Duration::from_secs(11);
    let from: SocketAddr = "127.0.0.1:41001".parse().unwrap();
    let frame = proto::wire::frame(header, &hb);
    c.handle_datagram(now, c.link_of(0), from, &frame);
    c.handle_datagram(now, c.link_of(0), from, &frame);
    let mut heard = false;
    loop {
        match c.poll_output() {
            companion::fly::outbox::Output::Event(companion::fly::Event::Heard {
                system_id: 1,
                ..
            }) => heard = true,
            companion::fly::outbox::Output::Timeout(_) => break,
            _ => {}
        }
    }
    assert!(heard, "vehicle 1 is heard after the fuzz");
}
