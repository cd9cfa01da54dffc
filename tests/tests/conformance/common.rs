//! Rules both autopilots follow alike.
// SET_MODE is deprecated in the MAVLink spec but both autopilots still take it.
#![allow(deprecated)]

use integration_tests::sitl_client::{Client, ids};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use std::time::{Duration, Instant};

pub fn hb_ok(c: &Client) {
    let m = c.mark();
    let first = c
        .wait_for(m, 3.0, |m| matches!(m, MavMessage::HEARTBEAT(_)))
        .expect("heartbeat");
    let MavMessage::HEARTBEAT(h) = first.msg else {
        unreachable!()
    };
    assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(Flavour::from_mav_autopilot(h.autopilot), Some(c.flavour()));
    assert!(
        h.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    );
    assert!(
        Mode::decode(c.flavour(), h.custom_mode).is_some(),
        "custom_mode {}",
        h.custom_mode
    );
    assert_eq!(first.header.component_id, 1);
    // 1 Hz over 10 s of vehicle time.
    let m = c.mark();
    c.sleep(10.0);
    let n = c
        .since(m)
        .iter()
        .filter(|r| matches!(r.msg, MavMessage::HEARTBEAT(_)))
        .count();
    assert!((9..=11).contains(&n), "{n} heartbeats in 10 s");
}

pub fn request_message(c: &Client) {
    assert!(c.wait_ready(60.0));
    for id in [ids::AUTOPILOT_VERSION, ids::HOME_POSITION] {
        let m = c.mark();
        assert_eq!(
            c.command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [id as f32, 0., 0., 0., 0., 0., 0.]
            ),
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
        assert!(
            c.wait_for(m, 1.0, |msg| mavlink::Message::message_id(msg) == id)
                .is_some(),
            "message {id} not sent"
        );
    }
    let m = c.mark();
    let _ = c.command(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [ids::EXTENDED_SYS_STATE as f32, 0., 0., 0., 0., 0., 0.],
    );
    let r = c
        .wait_for(m, 1.0, |msg| {
            matches!(msg, MavMessage::EXTENDED_SYS_STATE(_))
        })
        .expect("EXTENDED_SYS_STATE");
    let MavMessage::EXTENDED_SYS_STATE(e) = r.msg else {
        unreachable!()
    };
    assert_eq!(e.landed_state, MavLandedState::MAV_LANDED_STATE_ON_GROUND);
}

/// Random datagrams, bad CRCs, truncated and MAVLink 1 frames, unknown ids and NaN commands:
/// the vehicle keeps streaming at its rate and nothing changes.
pub fn bad_input_is_ignored(c: &Client) {
    use rand::{Rng, SeedableRng};
    assert!(c.wait_ready(60.0));
    assert_eq!(
        c.set_interval(ids::LOCAL_POSITION_NED, 30.0),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    c.sleep(0.5);
    let m = c.mark();
    c.sleep(3.0);
    let base = c.rate(m, ids::LOCAL_POSITION_NED);
    let mode = c.mode();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let good = sitl_sim::wire::frame(
        mavlink::MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        },
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: c.target.system_id,
            target_component: 1,
            ..Default::default()
        }),
    );
    let m = c.mark();
    let end = Instant::now() + c.wall(3.0);
    let mut sent = 0;
    while Instant::now() < end {
        let kind = rng.random_range(0..5);
        let bytes: Vec<u8> = match kind {
            0 => (0..rng.random_range(1..300))
                .map(|_| rng.random())
                .collect(),
            1 => {
                // A real arming command with one payload byte flipped: the CRC must catch it.
                let mut b = good.clone();
                let i = rng.random_range(10..b.len() - 2);
                b[i] ^= 0x55;
                b
            }
            2 => good[..rng.random_range(1..good.len() - 1)].to_vec(),
            3 => {
                let mut b = vec![0xFE, 9, 0, 255, 190, 0];
                b.extend((0..11).map(|_| rng.random::<u8>()));
                b
            }
            _ => {
                // A wrong length byte (never the right one).
                let mut b = good.clone();
                b[1] = b[1].wrapping_add(rng.random_range(1..=255));
                b
            }
        };
        c.send_raw(&bytes);
        sent += 1;
        if sent % 20 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    // An arming command with NaN parameters never arms the vehicle (the real PX4 sometimes
    // answers it ACCEPTED, as a disarm of a vehicle already disarmed). Not sent to the real
    // ArduCopter: its SITL traps floating-point exceptions and was seen to abort on it.
    if c.flavour() == Flavour::Px4 || !c.target.external {
        let _ = c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [f32::NAN; 7]);
    }
    let during = c.rate(m, ids::LOCAL_POSITION_NED);
    assert!(sent > 500, "sprayed only {sent}");
    assert!(
        (during / base - 1.0).abs() < 0.1,
        "rate {during} Hz under spray vs {base} Hz"
    );
    assert!(!c.armed(), "armed by garbage");
    assert_eq!(c.mode(), mode);
}

/// Arming before the position estimate is ready is refused with the autopilot's code and
/// text, then accepted: the first check after boot.
pub fn arming_waits_for_the_estimate(c: &Client) {
    let flavour = c.flavour();
    let (refused, text) = match flavour {
        Flavour::Px4 => (
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            "Resolve system health failures",
        ),
        // ArduPilot explains with "Arm: ..." or "PreArm: ...".
        Flavour::ArduPilot => (MavResult::MAV_RESULT_FAILED, "Arm"),
    };
    assert!(c.wait_peer(5.0));
    c.sleep(1.0);
    let m = c.mark();
    assert_eq!(c.arm(true), Some(refused));
    let said = c
        .wait_for(m, 1.0, |msg| {
            matches!(msg, MavMessage::STATUSTEXT(t)
            if t.text.to_str().unwrap_or("").contains(text))
        })
        .is_some();
    let texts: Vec<String> = c
        .since(m)
        .into_iter()
        .filter_map(|r| match r.msg {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_owned()),
            _ => None,
        })
        .collect();
    eprintln!("{flavour} arming before its estimate is ready: {texts:?}");
    assert!(said, "no STATUSTEXT containing {text:?}: {texts:?}");
    assert!(c.wait_ready(60.0));
    if flavour == Flavour::ArduPilot {
        assert_eq!(
            c.set_mode(Mode::Offboard),
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
    }
    // Refused for now, with the same code, until the checks pass (PX4 keeps refusing for a
    // few seconds after its home position is set); then accepted.
    let end = Instant::now() + c.wall(20.0);
    let mut last = c.arm(true);
    while last == Some(refused) && Instant::now() < end {
        c.sleep(1.0);
        last = c.arm(true);
    }
    assert_eq!(last, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(c.arm(false), Some(MavResult::MAV_RESULT_ACCEPTED));
}
