//! The flight core fed 10^5 hostile datagrams directly: memory stays flat and the link still
//! works afterwards. Alone in its test binary, so the process's RSS is this test's.

use integration_tests::fuzz::{Fuzzer, flight_core, hostile, rss_bytes};
use std::net::SocketAddr;
use std::time::Duration;

const DATAGRAMS: usize = 100_000;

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
