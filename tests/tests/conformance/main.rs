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

mod ardupilot;
mod common;
mod px4;

use ardupilot::*;
use common::*;
use integration_tests::autopilots::{ARDUPILOT_BASE_PORT, Autopilots};
use integration_tests::sitl_client::{Client, Target};
use proto::autopilot::Flavour;
use px4::*;
use sitl_sim::{Sim, SimConfig, SimHandle, TimeMode};
use std::time::Instant;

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
