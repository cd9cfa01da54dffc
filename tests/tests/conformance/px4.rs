//! PX4's own rules: OFFBOARD, its failsafe, AUTO.TAKEOFF and LAND.
// SET_MODE is deprecated in the MAVLink spec but both autopilots still take it.
#![allow(deprecated)]

use crate::common::hb_ok;
use integration_tests::sitl_client::{Client, ids};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::Mode;
use std::time::Instant;

pub fn px4_heartbeat_and_default_streams(c: &Client) {
    hb_ok(c);
    // LOCAL_POSITION_NED streams at 30 Hz without any request.
    let m = c.mark();
    c.sleep(5.0);
    let hz = c.rate(m, ids::LOCAL_POSITION_NED);
    assert!((hz - 30.0).abs() <= 3.0, "LOCAL_POSITION_NED at {hz} Hz");
    // SET_MESSAGE_INTERVAL changes it.
    assert_eq!(
        c.set_interval(ids::LOCAL_POSITION_NED, 50.0),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    c.sleep(0.5);
    let m = c.mark();
    c.sleep(5.0);
    let hz = c.rate(m, ids::LOCAL_POSITION_NED);
    assert!(
        (hz - 50.0).abs() <= 5.0,
        "LOCAL_POSITION_NED at {hz} Hz after the request"
    );
    assert_eq!(
        c.set_interval(ids::LOCAL_POSITION_NED, 30.0),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
}

pub fn px4_offboard_rules_and_loss_failsafe(c: &Client) {
    assert!(c.wait_ready(30.0));
    c.sleep(1.0);
    // Disarmed, no set-points: the switch is accepted, arming is not.
    assert_eq!(
        c.set_mode(Mode::Offboard),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(
        c.arm(true),
        Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
    );
    // Armed in Hold without set-points: refused, and said so.
    assert_eq!(
        c.set_mode(Mode::Loiter),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(c.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    let m = c.mark();
    assert_eq!(
        c.set_mode(Mode::Offboard),
        Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
    );
    assert!(
        c.wait_for(m, 1.0, |m| matches!(m, MavMessage::STATUSTEXT(t)
            if t.text.to_str().unwrap_or("").contains("Offboard is currently not available")))
            .is_some(),
        "no STATUSTEXT for the refused switch"
    );
    // After about a second of set-points at 10 Hz the switch is accepted.
    c.stream_velocity([0.0, 0.0, 0.0], 10.0, 1.5);
    assert_eq!(
        c.set_mode(Mode::Offboard),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    // A climb from the ground at 1 m/s: PX4 ramps it up (MPC_TKO_RAMP_T) before it follows.
    let mut profile = Vec::new();
    for _ in 0..8 {
        c.stream_velocity([0.0, 0.0, -1.0], 20.0, 1.0);
        profile.push(format!("{:.2}", -c.last_position().unwrap().z));
    }
    eprintln!(
        "offboard climb, altitude each second: {}",
        profile.join(" ")
    );
    let last = c.stream_velocity([0.0, 0.0, 0.0], 20.0, 1.0);
    let alt = -c.last_position().unwrap().z;
    assert!(alt > 3.0, "offboard climb reached only {alt} m in 8 s");
    let m = c.mark();
    // Set-points stop: failsafe after COM_OF_LOSS_T = 1 s, then RTL in the heartbeat.
    let text = c
        .wait_for(m, 3.0, |m| {
            matches!(m, MavMessage::STATUSTEXT(t)
            if t.text.to_str().unwrap_or("").contains("Failsafe"))
        })
        .expect("failsafe announced");
    let dt = c.sim_secs(last, text.at);
    assert!(
        (0.8..=1.3).contains(&dt),
        "failsafe {dt} s after the last set-point"
    );
    let rtl = c
        .wait_mode(m, 3.0, Mode::Rtl)
        .expect("RTL after offboard loss");
    let dt = c.sim_secs(last, rtl);
    assert!(
        (0.9..=2.2).contains(&dt),
        "RTL in the heartbeat {dt} s after the last set-point"
    );
    // It returns, lands and disarms by itself.
    let end = Instant::now() + c.wall(40.0);
    while c.armed() && Instant::now() < end {
        c.sleep(0.5);
    }
    assert!(!c.armed(), "still armed 40 s after the failsafe");
}

pub fn px4_takeoff_and_land(c: &Client) {
    assert!(c.wait_ready(30.0));
    let ground = c.last_position().unwrap().z;
    let m = c.mark();
    // NaN altitude: the default takeoff altitude (MIS_TAKEOFF_ALT 2.5 m).
    assert_eq!(
        c.command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0., 0., 0., f32::NAN, f32::NAN, f32::NAN, f32::NAN]
        ),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(c.wait_mode(m, 2.5, Mode::Takeoff).is_some());
    c.sleep(1.0);
    // Against where it stood, not against 0: a real PX4's ground estimate wanders by a decimetre
    // on a loaded host (seen: below -0.1 m, never flown); a takeoff climbs a metre in that second.
    let z = c.last_position().unwrap().z;
    assert!(
        z > ground - 0.3,
        "climbed while disarmed: z {z:.2} m, {ground:.2} m before the command"
    );
    let m = c.mark();
    assert_eq!(c.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    let armed = Instant::now();
    let loiter = c
        .wait_mode(m, 12.0, Mode::Loiter)
        .expect("AUTO.LOITER after the takeoff");
    let dt = c.sim_secs(armed, loiter);
    assert!((4.0..=11.0).contains(&dt), "loiter {dt} s after arming");
    // The takeoff is done within NAV_MC_ALT_RAD (0.8 m) of MIS_TAKEOFF_ALT; AUTO.LOITER then
    // finishes the climb to it.
    let alt = -c.last_position().unwrap().z;
    assert!((1.6..=2.6).contains(&alt), "AUTO.LOITER at {alt} m");
    c.sleep(4.0);
    let alt = -c.last_position().unwrap().z;
    assert!((alt - 2.5).abs() < 0.3, "hovering at {alt} m");
    assert_eq!(
        c.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    let end = Instant::now() + c.wall(20.0);
    while c.armed() && Instant::now() < end {
        c.sleep(0.25);
    }
    assert!(!c.armed(), "not disarmed after landing");
}

pub fn px4_land_is_accepted_disarmed(c: &Client) {
    assert!(c.wait_ready(30.0));
    let m = c.mark();
    assert_eq!(
        c.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(c.wait_mode(m, 2.5, Mode::Land).is_some());
    assert!(!c.armed());
    // Back to Hold for whoever comes next.
    assert_eq!(
        c.set_mode(Mode::Loiter),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
}
