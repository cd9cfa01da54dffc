//! Pins PX4's timings and refusals, which clients are written against.

use super::*;

#[test]
fn px4_streams_at_default_rates_without_request() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(20.0));
    let lpn = r.count(32, s(10.0), s(20.0)) as f64 / 10.0;
    assert!((lpn - 30.0).abs() < 3.0, "LOCAL_POSITION_NED {lpn} Hz");
    let hb = r.count(0, s(10.0), s(20.0));
    assert_eq!(hb, 10);
    let first_lpn = r.first_time(is_lpn).unwrap();
    assert!(first_lpn >= s(0.4) && first_lpn <= s(0.6), "{first_lpn:?}");
    let first_hb = r
        .first_time(|m| matches!(m, MavMessage::HEARTBEAT(_)))
        .unwrap();
    assert!(first_hb >= s(1.3) && first_hb <= s(1.5), "{first_hb:?}");
    let Some((_, MavMessage::HEARTBEAT(h))) = r
        .out
        .iter()
        .find(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
    else {
        unreachable!()
    };
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
}

#[test]
fn px4_statustext_only_after_a_gcs_heartbeat() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(1.0));
    assert_eq!(r.arm(), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(r.texts().is_empty());
    r.gcs_heartbeat();
    assert_eq!(r.arm(), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(r.texts().len(), 1);
}

#[test]
fn px4_offboard_needs_a_setpoint_stream() {
    let mut r = Rig::new(Flavour::Px4);
    r.gcs_heartbeat();
    r.run_to(s(4.0));
    // Disarmed: the switch is accepted, arming is then refused.
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // Armed in Hold without set-points: the switch is refused with a STATUSTEXT.
    assert_eq!(r.mode(Mode::Loiter), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        r.mode(Mode::Offboard),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(
        r.texts()
            .iter()
            .any(|t| t == "Switching to Offboard is currently not available")
    );
    // After about a second of 10 Hz set-points: accepted.
    r.stream_vel([0.0, 0.0, -1.0], 10.0, 0.5);
    assert_eq!(
        r.mode(Mode::Offboard),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    r.stream_vel([0.0, 0.0, -1.0], 10.0, 0.6);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    r.stream_vel([0.0, 0.0, -1.0], 10.0, 3.0);
    assert!(r.alt() > 1.5, "offboard climb: alt {}", r.alt());
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
}

#[test]
fn px4_offboard_loss_fails_safe_to_rtl_after_com_of_loss_t() {
    let mut r = Rig::new(Flavour::Px4);
    r.gcs_heartbeat();
    r.run_to(s(4.0));
    r.stream_vel([0.0, 0.0, 0.0], 10.0, 1.2);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    r.stream_vel([0.0, 0.0, -1.0], 20.0, 3.0);
    r.stream_vel([1.0, 0.0, 0.0], 20.0, 2.0);
    let last = r.t - s(0.05);
    r.run_for(0.9);
    assert_eq!(r.v.snapshot().mode, Mode::Offboard, "too early");
    r.run_for(0.2);
    assert_eq!(r.v.snapshot().mode, Mode::Rtl);
    let fs = r
        .out
        .iter()
        .find(|(_, m)| matches!(m, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap_or("").contains("Failsafe")))
        .map(|(t, _)| *t)
        .expect("failsafe announced");
    let dt = (fs - last).as_secs_f64();
    assert!(
        (0.9..=1.1).contains(&dt),
        "failsafe {dt} s after the last set-point"
    );
    // It returns, lands and disarms.
    r.run_for(60.0);
    let snap = r.v.snapshot();
    assert!(snap.on_ground && !snap.armed, "{snap:?}");
    assert!(snap.pos_ned[0].hypot(snap.pos_ned[1]) < 0.5, "{snap:?}");
}

#[test]
fn px4_stopping_setpoints_while_disarmed_changes_nothing() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(4.0));
    r.stream_vel([0.0; 3], 10.0, 1.2);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    r.run_for(5.0);
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
}

#[test]
fn px4_takeoff_disarmed_waits_then_climbs_to_loiter() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(4.0));
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0., 0., 0., 0., 0., 0., f32::NAN]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(r.v.snapshot().mode, Mode::Takeoff);
    r.run_for(3.0);
    assert!(r.v.snapshot().on_ground);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    let armed = r.t;
    let mut loiter_at = None;
    for _ in 0..1200 {
        r.run_for(0.01);
        if r.v.snapshot().mode == Mode::Loiter {
            loiter_at = Some(r.t - armed);
            break;
        }
    }
    let dt = loiter_at.expect("reaches AUTO.LOITER").as_secs_f64();
    assert!((4.0..=9.0).contains(&dt), "loiter {dt} s after arming");
    // Done within NAV_MC_ALT_RAD (0.8 m) of the takeoff altitude, as the real PX4; the hold
    // finishes the climb.
    assert!((1.6..=2.6).contains(&r.alt()), "{}", r.alt());
    let mut peak: f64 = 0.0;
    for _ in 0..500 {
        r.run_for(0.01);
        peak = peak.max(r.alt());
    }
    assert!(peak < 2.6, "overshoot to {peak} m");
    assert!((r.alt() - 2.5).abs() < 0.15, "{}", r.alt());
    // NAV_LAND is accepted even disarmed, and here lands and disarms.
    assert_eq!(
        r.cmd(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.run_for(10.0);
    assert!(!r.v.snapshot().armed);
}

#[test]
fn requests_answer_with_the_message_after_the_ack() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(1.0));
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [242.0, 0., 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_FAILED,
        "no home before the estimate"
    );
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [148.0, 0., 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(matches!(
        r.out.last().unwrap().1,
        MavMessage::AUTOPILOT_VERSION(_)
    ));
    r.run_to(s(4.0));
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [242.0, 0., 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let MavMessage::HOME_POSITION(h) = &r.out.last().unwrap().1 else {
        panic!("HOME_POSITION follows its ACK")
    };
    assert_eq!(
        h.latitude,
        (GeoPoint::PX4_DEFAULT.lat_deg * 1e7).round() as i32
    );
    assert_eq!(
        r.cmd(MavCmd::MAV_CMD_DO_FENCE_ENABLE, [1.0; 7]),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    assert_eq!(
        r.cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [f32::NAN; 7]),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(r.v.stats().non_finite, 1);
}
