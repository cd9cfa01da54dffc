//! Conformance suite: the autopilot rules a formation flight relies on, as the real PX4 and
//! ArduPilot SITL autopilots were seen to follow them, checked only through MAVLink over real
//! UDP sockets.
//!
//! Every check runs twice: against the bundled SITL (in-process on loopback, ephemeral ports,
//! sped up; one test per check) and against the real autopilot of its flavour
//! (`../shared/autopilots`, or `VSHAPE_PX4_DIR` / `VSHAPE_ARDUPILOT_DIR`: one test per flavour
//! that boots one instance and runs its checks in turn, landing and disarming in between). A
//! rule the real autopilot breaks is a wrong rule; a rule the bundled SITL breaks is a bug of
//! the SITL. Times are measured on the vehicle's clock (time_boot_ms, or wall time times the
//! speed-up).

// SET_MODE is deprecated in the MAVLink spec but both autopilots still take it.
#![allow(deprecated)]

use integration_tests::autopilots::{ARDUPILOT_BASE_PORT, Autopilots};
use integration_tests::sitl_client::{Client, Target, ids};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use sitl_sim::{Sim, SimConfig, SimHandle, TimeMode};
use std::time::{Duration, Instant};

/// Speed-up of the bundled SITL in these tests.
const SPEED: f64 = 4.0;

type Check = fn(&Client);

/// Runs `check` against a freshly started bundled SITL vehicle of `flavour`.
fn bundled(flavour: Flavour, check: Check) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let mut cfg = SimConfig::loopback(flavour, 1);
    cfg.time = TimeMode::RealTime { speedup: SPEED };
    let sim: SimHandle = rt.block_on(Sim::spawn(cfg)).expect("sim starts");
    let v = &sim.ports().vehicles[0];
    let client = Client::connect(Target {
        flavour,
        listen: "127.0.0.1:0".parse().unwrap(),
        send: Some(v.local),
        system_id: v.system_id,
        speed: SPEED,
        external: false,
    });
    client.heartbeat();
    client.start_heartbeats();
    check(&client);
    drop(client);
    rt.block_on(sim.stop());
}

/// Boots one real autopilot of `flavour` and runs `checks` on it in order, each from a vehicle
/// on the ground and disarmed; fails listing every check that failed.
fn real(flavour: Flavour, checks: &[(&str, Check)]) {
    let Some(ap) = Autopilots::start(flavour, 1, 1.0) else {
        return;
    };
    let (listen, send) = match flavour {
        Flavour::Px4 => (14_540, Some("127.0.0.1:14580".parse().unwrap())),
        Flavour::ArduPilot => (ARDUPILOT_BASE_PORT, None),
    };
    let client = Client::connect(Target {
        flavour,
        listen: std::net::SocketAddr::from(([127, 0, 0, 1], listen)),
        send,
        system_id: 1,
        speed: 1.0,
        external: true,
    });
    assert!(
        client.wait_peer(30.0),
        "nothing heard from the real {flavour}: {}",
        ap.consoles()
    );
    client.heartbeat();
    client.start_heartbeats();
    let mut failed = Vec::new();
    for (name, check) in checks {
        let t0 = Instant::now();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| check(&client)));
        eprintln!(
            "real {flavour}: {name} {} in {:.0} s",
            if r.is_ok() { "passed" } else { "FAILED" },
            t0.elapsed().as_secs_f64()
        );
        if let Err(e) = r {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            failed.push(format!("{name}: {msg}"));
        }
        client.land_and_disarm(90.0);
    }
    assert!(
        failed.is_empty(),
        "the real {flavour} broke {} rule(s):\n{}",
        failed.len(),
        failed.join("\n")
    );
}

fn hb_ok(c: &Client) {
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

fn px4_heartbeat_and_default_streams(c: &Client) {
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

fn ardupilot_heartbeat_and_requested_streams(c: &Client) {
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

fn px4_offboard_rules_and_loss_failsafe(c: &Client) {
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

fn px4_takeoff_and_land(c: &Client) {
    assert!(c.wait_ready(30.0));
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
    assert!(
        c.last_position().unwrap().z > -0.1,
        "climbed while disarmed"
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

fn alt_and_ms(c: &Client) -> (f64, u32) {
    let l = c.last_position().expect("positions stream");
    (-f64::from(l.z), l.time_boot_ms)
}

fn ardupilot_guided_takeoff_velocity_timeout_and_land(c: &Client) {
    assert!(c.wait_ready(60.0));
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
    // A mode change shows in a heartbeat at once, not at the next 1 Hz slot.
    let seen = c
        .wait_mode(m, 0.5, Mode::Offboard)
        .expect("GUIDED in a heartbeat");
    let _ = seen;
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
    assert!(c.wait_mode(m, 0.5, Mode::Land).is_some());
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

fn request_message(c: &Client) {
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
fn bad_input_is_ignored(c: &Client) {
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
    // A command with NaN parameters is refused, never acted on.
    let r = c.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [f32::NAN; 7]);
    assert_ne!(r, Some(MavResult::MAV_RESULT_ACCEPTED));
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
fn arming_waits_for_the_estimate(c: &Client) {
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

fn px4_land_is_accepted_disarmed(c: &Client) {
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

/// The PX4 checks, in the order a real instance runs them (the first needs a fresh boot).
const PX4: &[(&str, Check)] = &[
    (
        "arming_waits_for_the_estimate",
        arming_waits_for_the_estimate,
    ),
    (
        "heartbeat_and_default_streams",
        px4_heartbeat_and_default_streams,
    ),
    ("request_message", request_message),
    ("bad_input_is_ignored", bad_input_is_ignored),
    ("land_is_accepted_disarmed", px4_land_is_accepted_disarmed),
    ("takeoff_and_land", px4_takeoff_and_land),
    (
        "offboard_rules_and_loss_failsafe",
        px4_offboard_rules_and_loss_failsafe,
    ),
];

const ARDUPILOT: &[(&str, Check)] = &[
    (
        "arming_waits_for_the_estimate",
        arming_waits_for_the_estimate,
    ),
    (
        "heartbeat_and_requested_streams",
        ardupilot_heartbeat_and_requested_streams,
    ),
    ("request_message", request_message),
    ("bad_input_is_ignored", bad_input_is_ignored),
    (
        "guided_takeoff_velocity_timeout_and_land",
        ardupilot_guided_takeoff_velocity_timeout_and_land,
    ),
];

/// One test per check against the bundled SITL.
macro_rules! bundled_tests {
    ($($test:ident: $flavour:expr, $check:path;)*) => {
        $(
            #[test]
            fn $test() {
                bundled($flavour, $check);
            }
        )*
    };
}

bundled_tests! {
    bundled_px4_arming_waits_for_the_estimate: Flavour::Px4, arming_waits_for_the_estimate;
    bundled_px4_heartbeat_and_default_streams: Flavour::Px4, px4_heartbeat_and_default_streams;
    bundled_px4_request_message: Flavour::Px4, request_message;
    bundled_px4_bad_input_is_ignored: Flavour::Px4, bad_input_is_ignored;
    bundled_px4_land_is_accepted_disarmed: Flavour::Px4, px4_land_is_accepted_disarmed;
    bundled_px4_takeoff_and_land: Flavour::Px4, px4_takeoff_and_land;
    bundled_px4_offboard_rules_and_loss_failsafe: Flavour::Px4, px4_offboard_rules_and_loss_failsafe;
    bundled_ardupilot_arming_waits_for_the_estimate: Flavour::ArduPilot, arming_waits_for_the_estimate;
    bundled_ardupilot_heartbeat_and_requested_streams: Flavour::ArduPilot, ardupilot_heartbeat_and_requested_streams;
    bundled_ardupilot_request_message: Flavour::ArduPilot, request_message;
    bundled_ardupilot_bad_input_is_ignored: Flavour::ArduPilot, bad_input_is_ignored;
    bundled_ardupilot_guided_takeoff_velocity_timeout_and_land: Flavour::ArduPilot, ardupilot_guided_takeoff_velocity_timeout_and_land;
}

#[test]
fn real_px4_follows_the_rules() {
    real(Flavour::Px4, PX4);
}

#[test]
fn real_ardupilot_follows_the_rules() {
    real(Flavour::ArduPilot, ARDUPILOT);
}
