//! The simulated autopilots under fuzz: 10^5 hostile datagrams (random, truncated,
//! bit-flipped, CRC-valid with wild contents: NaN set-points, random commands) never panic
//! the fleet, never put a NaN in its physics, never grow its memory, and it still answers.

use integration_tests::flights::narrow_passage;
use integration_tests::fuzz::{ALL, Fuzzer, rss_bytes};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::Flavour;
use proto::wire::{self, Frame, WireStats};
use sitl_sim::fleet::{Fleet, Route};
use sitl_sim::rig::{RigOptions, fleet_config};
use std::time::Duration;

const DATAGRAMS: usize = 100_000;

fn drain(fleet: &mut Fleet) -> Vec<(usize, Vec<u8>)> {
    std::iter::from_fn(|| fleet.poll_transmit()).collect()
}

#[test]
fn the_fleet_takes_hostile_datagrams_and_still_answers() {
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let sc = narrow_passage();
        let cfg = fleet_config(&sc, 1, &RigOptions::new(flavour), 0).unwrap();
        let mut fleet = Fleet::new(cfg);
        let mut fz = Fuzzer::new(3, vec![255, 0, 1, 2, 3, 4, 5]);
        let mut now = Duration::ZERO;
        let mut rss = Vec::new();
        for k in 0..DATAGRAMS {
            if k % 50 == 0 {
                now += Duration::from_millis(10);
                fleet.advance(now);
                drain(&mut fleet);
            }
            let route = if k % 5 == 4 {
                Route::Shared(0)
            } else {
                Route::Vehicle(k % 5)
            };
            fleet.on_datagram(route, &fz.datagram(&ALL), |_| {});
            if k == DATAGRAMS / 10 || k == DATAGRAMS - 1 {
                rss.push(rss_bytes());
            }
        }
        if let [Some(a), Some(b)] = rss[..] {
            assert!(
                b.saturating_sub(a) < 8 << 20,
                "{flavour}: RSS {a} -> {b} bytes"
            );
        }
        for i in 0..fleet.len() {
            let p = fleet.formation_position(i);
            assert!(
                p.iter().all(|c| c.is_finite()),
                "{flavour}: vehicle {i} at {p:?}"
            );
        }
        // A correct command still gets its answer.
        let ask = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            param1: 32.0,
            param2: 100_000.0,
            ..Default::default()
        });
        let gcs = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        fleet.on_datagram(Route::Vehicle(0), &wire::frame(gcs, &ask), |_| {});
        let mut answered = false;
        for _ in 0..10 {
            now += Duration::from_millis(10);
            fleet.advance(now);
            for (i, bytes) in drain(&mut fleet) {
                wire::parse_frames(&bytes, &mut WireStats::default(), |f| {
                    if let Frame::Message(_, MavMessage::COMMAND_ACK(a), _) = f
                        && i == 0
                        && a.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                    {
                        answered = true;
                    }
                });
            }
        }
        assert!(answered, "{flavour}: no answer after the fuzz");
    }
}
