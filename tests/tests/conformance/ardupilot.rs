//! ArduPilot's own rules: streams on request, GUIDED, its takeoff and GUID_TIMEOUT.
// SET_MODE is deprecated in the MAVLink spec but both autopilots still take it.
#![allow(deprecated)]

use crate::common::hb_ok;
use integration_tests::sitl_client::{Client, ids};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use std::time::{Duration, Instant};

pub fn ardupilot_heartbeat_and_requested_streams(c: &Client) {
    hb_ok(c);
    assert!(c.wait_ready(60.0), "position estimate never ready");
    if !c.target.external {
        // Nothing is streamed before it is asked for (on a real vehicle a GCS may have asked).
        let m = c.mark();
        c.sleep(2.0);
        assert!(
            c.since(m)
                .iter()
                .all(|r| !matches!(r.msg, MavMessage::LOCAL_POSITION_NED(_)))
        );
    }
    for hz in [10.0, 50.0] {
        assert_eq!(
            c.set_interval(ids::LOCAL_POSITION_NED, hz),
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
        c.sleep(0.5);
        let m = c.mark();
        c.sleep(5.0);
        let got = c.rate(m, ids::LOCAL_POSITION_NED);
        assert!((got - hz).abs() <= 0.1 * hz, "asked {hz} Hz, got {got}");
    }
    // A message it cannot stream is denied.
    assert_eq!(
        c.set_interval(12_345, 1.0),
        Some(MavResult::MAV_RESULT_DENIED)
    );
}

pub fn alt_and_ms(c: &Client) -> (f64, u32) {
    let l = c.last_position().expect("positions stream");
    (-f64::from(l.z), l.time_boot_ms)
}

pub fn ardupilot_guided_takeoff_velocity_timeout_and_land(c: &Client) {
    assert!(
        c.wait_ready(60.0),
        "not ready; frames it could not use: {:?}",
        c.wire_stats()
    );
    assert_eq!(
        c.set_interval(ids::LOCAL_POSITION_NED, 20.0),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    c.sleep(0.5);
    let takeoff = |alt: f32| c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., alt]);
    assert_eq!(
        takeoff(5.0),
        Some(MavResult::MAV_RESULT_FAILED),
        "takeoff while disarmed"
    );
    let m = c.mark();
    assert_eq!(
        c.set_mode(Mode::Offboard),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    // A mode change shows in a heartbeat at once, not at the next 1 Hz slot (judged on the
    // vehicle's clock: a loaded host must not fail this).
    let delay = c
        .mode_delay(m, 5.0, Mode::Offboard)
        .expect("GUIDED in a heartbeat");
    assert!(
        delay < 0.9,
        "GUIDED showed {delay:.2} s (vehicle clock) after the ACK"
    );
    // Set-points while disarmed: nothing moves (beyond the estimator's noise on the ground).
    let before = c.last_position().unwrap();
    c.stream_velocity([1.0, 0.0, -1.0], 10.0, 1.0);
    let after = c.last_position().unwrap();
    let moved = ((after.x - before.x).powi(2)
        + (after.y - before.y).powi(2)
        + (after.z - before.z).powi(2))
    .sqrt();
    assert!(moved < 0.1, "moved {moved} m while disarmed");
    assert_eq!(c.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    let (_, t0) = alt_and_ms(c);
    assert_eq!(takeoff(5.0), Some(MavResult::MAV_RESULT_ACCEPTED));
    let mut lift = None;
    let mut above = None;
    let end = Instant::now() + c.wall(12.0);
    while Instant::now() < end && above.is_none() {
        let (alt, ms) = alt_and_ms(c);
        let t = f64::from(ms.saturating_sub(t0)) / 1000.0;
        if lift.is_none() && alt > 0.05 {
            lift = Some(t);
        }
        if alt > 4.5 {
            above = Some(t);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let lift = lift.expect("lifted off");
    let above = above.expect("climbed above 4.5 m");
    assert!(
        (2.5..=4.5).contains(&lift),
        "lift-off {lift} s after the command"
    );
    assert!(
        (6.0..=8.0).contains(&above),
        "above 4.5 m {above} s after the command"
    );
    c.sleep(4.0);
    // Velocity set-points: tracked within 2 %, altitude held.
    c.stream_velocity([1.0, 0.5, 0.0], 10.0, 3.0);
    let l = c.last_position().unwrap();
    let speed = f64::from(l.vx).hypot(f64::from(l.vy));
    let want = 1.0f64.hypot(0.5);
    assert!((speed / want - 1.0).abs() < 0.02, "speed {speed}");
    assert!((-f64::from(l.z) - 5.0).abs() < 0.1, "altitude {}", -l.z);
    // Stop sending: full speed until GUID_TIMEOUT (3 s), stopped by 4 s, still GUIDED.
    let last = Instant::now();
    std::thread::sleep(c.wall(2.5));
    let l = c.last_position().unwrap();
    assert!(
        f64::from(l.vx).hypot(f64::from(l.vy)) > 0.9 * want,
        "slowed before GUID_TIMEOUT"
    );
    let until = last + c.wall(4.3);
    std::thread::sleep(until.saturating_duration_since(Instant::now()));
    let l = c.last_position().unwrap();
    assert!(
        f64::from(l.vx).hypot(f64::from(l.vy)) < 0.2,
        "still moving 4.3 s after the last set-point"
    );
    assert_eq!(c.mode(), Some(Mode::Offboard));
    // A target for another system is ignored.
    let mut sp = c.velocity_setpoint([2.0, 0.0, 0.0]);
    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &mut sp {
        d.target_system = 99;
    }
    for _ in 0..5 {
        c.send(&sp);
        c.sleep(0.1);
    }
    c.sleep(1.0);
    let l = c.last_position().unwrap();
    assert!(
        f64::from(l.vx).hypot(f64::from(l.vy)) < 0.05,
        "moved for another system's target"
    );
    // SET_MODE LAND: no ACK, the heartbeat shows it; descends at 0.5 m/s; disarms after touchdown.
    let m = c.mark();
    c.send(&MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: Mode::Land.encode(Flavour::ArduPilot).unwrap(),
        target_system: c.target.system_id,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    }));
    let delay = c
        .mode_delay(m, 5.0, Mode::Land)
        .expect("LAND in a heartbeat");
    assert!(
        delay < 0.9,
        "LAND showed {delay:.2} s (vehicle clock) after SET_MODE"
    );
    c.sleep(1.0);
    assert!(
        c.since(m)
            .iter()
            .all(|r| !matches!(r.msg, MavMessage::COMMAND_ACK(_))),
        "SET_MODE was ACKed"
    );
    let (a0, t0) = alt_and_ms(c);
    c.sleep(2.0);
    let (a1, t1) = alt_and_ms(c);
    let rate = (a0 - a1) / (f64::from(t1 - t0) / 1000.0);
    assert!((rate - 0.5).abs() < 0.05, "descending at {rate} m/s");
    let end = Instant::now() + c.wall(20.0);
    let mut touchdown = None;
    while Instant::now() < end && c.armed() {
        let (alt, _) = alt_and_ms(c);
        if touchdown.is_none() && alt < 0.1 {
            touchdown = Some(Instant::now());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(!c.armed(), "not disarmed after landing");
    let d = c.sim_secs(touchdown.expect("touched down"), Instant::now());
    assert!((1.5..=5.0).contains(&d), "disarmed {d} s after touchdown");
}
