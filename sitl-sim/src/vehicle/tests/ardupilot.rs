//! Pins ArduPilot's timings and refusals, which clients are written against.

use super::*;

#[test]
fn ardupilot_sends_positions_only_when_asked_and_once_estimated() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(1.0));
    assert_eq!(r.interval(32, 50.0), MavResult::MAV_RESULT_ACCEPTED);
    r.run_to(s(20.0));
    assert_eq!(r.count(32, Duration::ZERO, r.v.cfg.boot_delay), 0);
    let hz = r.count(32, s(10.0), s(20.0)) as f64 / 10.0;
    assert!((hz - 50.0).abs() < 1.0, "{hz}");
    assert_eq!(r.count(0, s(10.0), s(20.0)), 10);
    // An unknown stream is denied; -1 turns a stream off.
    assert_eq!(r.interval(9999, 1.0), MavResult::MAV_RESULT_DENIED);
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [32.0, -1.0, 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.run_for(2.0);
    assert_eq!(r.count(32, r.t - s(1.5), r.t), 0);
}

#[test]
fn ardupilot_takeoff_rules_and_timing() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(6.0));
    let takeoff = |r: &mut Rig| r.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 5.0]);
    assert_eq!(takeoff(&mut r), MavResult::MAV_RESULT_FAILED, "disarmed");
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    let t0 = r.t;
    assert_eq!(takeoff(&mut r), MavResult::MAV_RESULT_ACCEPTED);
    let mut lift = None;
    let mut above = None;
    for _ in 0..1500 {
        r.run_for(0.01);
        if lift.is_none() && r.alt() > 0.05 {
            lift = Some((r.t - t0).as_secs_f64());
        }
        if above.is_none() && r.alt() > 4.5 {
            above = Some((r.t - t0).as_secs_f64());
        }
    }
    let (lift, above) = (lift.unwrap(), above.unwrap());
    assert!((3.0..=4.0).contains(&lift), "lift-off after {lift} s");
    assert!((6.0..=7.5).contains(&above), "above 4.5 m after {above} s");
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
    // Taking off again while flying fails.
    assert_eq!(takeoff(&mut r), MavResult::MAV_RESULT_FAILED);
}

#[test]
fn ardupilot_takeoff_refused_outside_takeoff_modes() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(6.0));
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED); // STABILIZE
    assert_eq!(
        r.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 5.0]),
        MavResult::MAV_RESULT_FAILED
    );
}

#[test]
fn ardupilot_velocity_response_and_guid_timeout() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.airborne(5.0);
    r.vel([1.0, 0.5, 0.0]);
    let cmd = 1.0f64.hypot(0.5);
    r.run_for(1.2);
    let frac = r.speed_h() / cmd;
    assert!(
        (0.85..=0.95).contains(&frac),
        "{frac} of the command after 1.2 s"
    );
    r.run_for(1.6); // 2.8 s after the set-point
    assert!((r.speed_h() / cmd - 1.0).abs() < 0.02);
    assert!((r.alt() - 5.0).abs() < 0.05);
    r.run_for(0.4); // 3.2 s: GUID_TIMEOUT has passed, the shaper brakes at 2.5 m/s^2
    assert!(r.speed_h() > 0.9 * cmd, "{} m/s at 3.2 s", r.speed_h());
    r.run_for(1.1); // 4.3 s
    assert!(r.speed_h() < 0.2, "still {} m/s at 4.3 s", r.speed_h());
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
    r.run_for(5.0);
    assert!(r.speed_h() < 0.01);
}

#[test]
fn ardupilot_ignores_setpoints_unless_guided_armed_airborne() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(6.0));
    r.vel([1.0, 0.0, -1.0]);
    assert_eq!(r.v.stats().setpoints_ignored, 1);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    r.vel([1.0, 0.0, -1.0]);
    r.run_for(2.0);
    assert!(r.v.snapshot().on_ground, "velocity targets do not lift off");
    assert_eq!(r.v.stats().setpoints_accepted, 0);
}

#[test]
fn ardupilot_land_descends_and_disarms() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.airborne(3.0);
    assert_eq!(r.mode(Mode::Land), MavResult::MAV_RESULT_ACCEPTED);
    r.run_for(2.0);
    let a0 = r.alt();
    r.run_for(1.0);
    let rate = a0 - r.alt();
    assert!((rate - 0.5).abs() < 0.03, "descent {rate} m/s");
    let mut touchdown = None;
    let mut disarm = None;
    for _ in 0..2000 {
        r.run_for(0.01);
        let sn = r.v.snapshot();
        if touchdown.is_none() && sn.on_ground {
            touchdown = Some(r.t);
        }
        if disarm.is_none() && !sn.armed {
            disarm = Some(r.t);
            break;
        }
    }
    let d = (disarm.unwrap() - touchdown.unwrap()).as_secs_f64();
    assert!((2.5..=3.5).contains(&d), "disarm {d} s after touchdown");
}

#[test]
fn ardupilot_mode_change_sends_a_heartbeat_at_once_and_set_mode_has_no_ack() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(0.3));
    let before = r.out.len();
    r.send(MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 4,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    }));
    let new: Vec<_> = r.out[before..].iter().map(|(_, m)| m.clone()).collect();
    assert!(new.iter().all(|m| !matches!(m, MavMessage::COMMAND_ACK(_))));
    assert!(
        new.iter()
            .any(|m| matches!(m, MavMessage::HEARTBEAT(h) if h.custom_mode == 4))
    );

    let mut p = Rig::new(Flavour::Px4);
    p.run_to(s(1.0));
    let before = p.out.len();
    p.send(MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: Mode::Offboard.encode(Flavour::Px4).unwrap(),
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    }));
    assert!(p.out[before..].iter().any(|(_, m)| matches!(m, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED)));
}
