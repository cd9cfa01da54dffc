//! MAVLink 2 signing end to end: signed flights against the bundled SITL, in memory and over
//! UDP, and forgers (unsigned, with the wrong key, replaying genuine frames) that change
//! nothing and are counted.

use companion::fly::harness::{Direction, Hooks, fly_in_memory_with};
use companion::fly::{Outcome, SitlOptions};
use integration_tests::flights::*;
use integration_tests::forgery;
use proto::autopilot::Flavour;
use proto::signing::{Key, Signer, Stamp};
use std::cell::RefCell;
use std::net::SocketAddr;
use std::time::Duration;

fn key(b: u8) -> Key {
    Key::new([b; 32])
}

fn signed(flavour: Flavour) -> SitlOptions {
    let mut o = SitlOptions::new(flavour);
    o.signing_key = Some(key(0x5A));
    o
}

fn timing(out: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap()
}

/// Vehicle 2 (system 3) as the SITL addresses it in memory: the forger spoofs this source.
const OWN: &str = "127.0.0.1:40003";

#[test]
fn a_signed_flight_flies_as_an_unsigned_one_and_every_frame_checks() {
    let sc = narrow_passage();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let (_, plain) = memory_flight(
            &format!("plain-{flavour}"),
            sc.clone(),
            SitlOptions::new(flavour),
        );
        let (r, out) = memory_flight(&format!("signed-{flavour}"), sc.clone(), signed(flavour));
        assert_safe(&r, sc.params.r_a);
        assert_eq!(
            std::fs::read(plain.join("trajectory.csv")).unwrap(),
            std::fs::read(out.join("trajectory.csv")).unwrap(),
            "{flavour}: signing changes no decision"
        );
        let s = &timing(&out)["signing"];
        assert!(s["accepted"].as_u64().unwrap() > 10_000, "{s}");
        for k in ["unsigned", "bad_signature", "replayed", "stale"] {
            assert_eq!(s[k], 0, "{flavour} companion {k}: {s}");
        }
        assert!(timing(&plain)["signing"].is_null(), "no key, no signing");
        for v in &r.sitl.as_ref().unwrap().vehicles {
            let s = v.signing.unwrap();
            assert!(s.accepted > 1000, "{flavour} vehicle {}: {s:?}", v.index);
            assert_eq!(s.rejected(), 0, "{flavour} vehicle {}: {s:?}", v.index);
        }
    }
}

#[test]
fn forgers_without_the_key_and_replayers_change_nothing_and_are_counted() {
    let sc = narrow_passage();
    // The genuine signed frames of vehicle 2 between 15 and 16 s, kept by a tap.
    let captured = RefCell::new(Vec::new());
    let (_, clean) = memory_flight_with(
        "signed-clean",
        sc.clone(),
        signed(Flavour::Px4),
        tapped(|t, dir, i, bytes| {
            if dir == Direction::FromVehicle
                && i == 2
                && t >= Duration::from_secs(15)
                && t < Duration::from_secs(16)
            {
                captured.borrow_mut().push(bytes.to_vec());
            }
            true
        }),
    );
    let captured = captured.into_inner();
    assert!(captured.len() > 40, "{} frames captured", captured.len());

    // From the vehicle's own address, between 18 and 23 s: unsigned positions and LOITER
    // heartbeats, the same signed with a wrong key, and the captured frames replayed.
    let own: SocketAddr = OWN.parse().unwrap();
    let mut wrong = Signer::new(key(0x77), 0);
    let mut inject = Vec::new();
    for k in 0..100u32 {
        let t = Duration::from_millis(18_000 + 20 * u64::from(k));
        let msg = if k % 25 == 0 {
            forgery::loiter_heartbeat()
        } else {
            forgery::position(18_000 + 20 * k, -3.0)
        };
        inject.push((t, own, 2, forgery::frame(3, k as u8, &msg)));
        let stamp = Stamp::of_unix_us(proto::clock::unix_us()).after(t);
        let forged = wrong.frame(stamp, forgery::header(3, k as u8), &msg);
        inject.push((t + Duration::from_millis(5), own, 2, forged));
    }
    let replay_at = Duration::from_secs(22);
    for (k, f) in captured.iter().enumerate() {
        inject.push((
            replay_at + Duration::from_millis(k as u64),
            own,
            2,
            f.clone(),
        ));
    }
    let (r, out) = memory_flight_with(
        "signed-forged",
        sc.clone(),
        signed(Flavour::Px4),
        Hooks {
            inject,
            ..Hooks::default()
        },
    );
    assert_safe(&r, sc.params.r_a);
    assert_eq!(
        std::fs::read(clean.join("trajectory.csv")).unwrap(),
        std::fs::read(out.join("trajectory.csv")).unwrap(),
        "the forged and replayed frames moved nothing"
    );
    let s = &timing(&out)["signing"];
    eprintln!("after the forgers: companion signing counters {s}");
    assert_eq!(s["unsigned"], 100, "{s}");
    assert_eq!(s["bad_signature"], 100, "{s}");
    let frames: usize = captured
        .iter()
        .map(|d| {
            let mut n = 0;
            let mut st = proto::wire::WireStats::default();
            proto::wire::parse_frames(d, &mut st, |_| n += 1);
            n
        })
        .sum();
    assert_eq!(s["replayed"], frames as u64, "{s}");
    assert_eq!(
        s["accepted"],
        timing(&clean)["signing"]["accepted"],
        "every genuine frame, no more"
    );
}

#[test]
fn a_vehicle_with_another_key_is_named_at_the_start() {
    let sc = narrow_passage();
    let (mut o, _out) = options("other-key", sc, signed(Flavour::ArduPilot), false);
    o.signing_key = Some(key(0x11));
    let r = fly_in_memory_with(&o, Hooks::default()).unwrap();
    let Outcome::Failed(why) = &r.outcome else {
        panic!("{:?}", r.outcome)
    };
    assert!(why.contains("timed out waiting for system 1"), "{why}");
    assert!(why.contains("badly signed"), "{why}");
    assert!(why.contains("same key"), "{why}");
    // The SITL acted on nothing the companion sent either.
    for v in &r.sitl.as_ref().unwrap().vehicles {
        let s = v.signing.unwrap();
        assert_eq!(s.accepted, 0, "{s:?}");
        assert!(s.bad_signature > 0, "{s:?}");
    }
}

#[test]
fn a_signed_lockstep_flight_over_udp_is_safe() {
    let sc = narrow_passage();
    let mut o = signed(Flavour::Px4);
    o.lockstep = true;
    let (r, out) = udp_flight("signed-udp", sc.clone(), o);
    assert_safe(&r, sc.params.r_a);
    let s = &timing(&out)["signing"];
    assert!(s["accepted"].as_u64().unwrap() > 1000, "{s}");
    assert_eq!(s["unsigned"], 0, "{s}");
    assert_eq!(s["bad_signature"], 0, "{s}");
    for v in &r.sitl.as_ref().unwrap().vehicles {
        let s = v.signing.unwrap();
        assert!(s.accepted > 100, "{s:?}");
        assert_eq!(s.unsigned + s.bad_signature, 0, "{s:?}");
    }
}
