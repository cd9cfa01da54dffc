//! Flights of the flight core against the bundled SITL's pure fleet, in memory on a virtual
//! clock: deterministic, no ports, no wall-clock margins.

use companion::fly::harness::{Direction, Hooks};
use companion::fly::{Event, Outcome, SitlOptions};
use companion::simulate::simulate_to_dir;
use integration_tests::flights::{
    active_letters, assert_safe, carries, flying_at_end, memory_flight, memory_flight_with,
    narrow_passage, out_dir, tapped, trajectory, worst_deviation,
};
use integration_tests::forgery;
use integration_tests::repo_path;
use proto::Scenario;
use proto::autopilot::Flavour;
use proto::scenario::Setpoints;
use std::time::Duration;

/// Largest distance between a flight of ideal vehicles and `simulate` of the same scenario and
/// seed, over every sample, as docs/fly.md gives it (the telemetry's f32 rounding): with
/// reference set-points (the default), then with the paper's velocity set-points, for the
/// default and the reference profile.
const REFERENCE_SETPOINTS_MATCH_M: f64 = 3.8e-6;
const VELOCITY_SETPOINTS_MATCH_M: f64 = 3.1e-6;
const VELOCITY_SETPOINTS_SEQUENTIAL_MATCH_M: f64 = 5.2e-6;

fn matches_simulate(sc: &Scenario, flavour: Flavour, name: &str, tolerance: f64) {
    let mut o = SitlOptions::new(flavour);
    o.ideal = true;
    // Ideal vehicles need no more time to close a gap than the offline run's single
    // integrators: with the profile's time constant the flight is the offline run.
    let mut flown = sc.clone();
    flown.file.mission.safety_time_constant_s = sc.params.profile.safety_time_constant;
    let (r, out) = memory_flight(name, flown, o);
    assert_safe(&r, sc.params.r_a);
    let sim_dir = out_dir(&format!("sim-{name}"));
    let s = simulate_to_dir(sc, 1, &sim_dir, || 0.0).unwrap();
    assert_eq!(r.summary.steps, s.steps, "same number of control steps");
    let worst = worst_deviation(&trajectory(&out), &trajectory(&sim_dir));
    eprintln!(
        "{name}: worst deviation from simulate {worst:.2e} m over {} steps",
        s.steps
    );
    assert!(
        worst < tolerance,
        "flown trajectory deviates from simulate by {worst} m"
    );
    // The behaviours active in each sample are the offline run's: the flight records the
    // commands that made each sample, not only the states. A term within the telemetry's
    // f32 rounding of the activity threshold may tip either way, so a few rows may differ.
    let (flown, offline) = (active_letters(&out), active_letters(&sim_dir));
    let differ = offline.iter().filter(|(k, a)| flown[k] != **a).count();
    let reconfiguring = flown.values().filter(|a| a.contains('r')).count();
    eprintln!(
        "{name}: {differ} of {} rows with other active behaviours than simulate's, {reconfiguring} reconfiguring",
        offline.len()
    );
    assert!(reconfiguring > 0, "the narrow passage reconfigures the V");
    assert!(differ * 200 <= offline.len(), "{differ} rows differ");
    assert_eq!(
        r.summary.reconfiguration_active_max, s.reconfiguration_active_max,
        "most UAVs reconfiguring at once"
    );
    for f in ["metrics.csv", "summary.json", "flight.tlog", "timing.json"] {
        assert!(out.join(f).exists(), "{f} written");
    }
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    assert_eq!(timing["clock"], "virtual");
    for v in timing["vehicles"].as_array().unwrap() {
        let hz = v["telemetry_rate_hz"].as_f64().unwrap();
        assert!((hz - 50.0).abs() < 1.0, "50 Hz telemetry: {v}");
        assert_eq!(v["sequence_gaps"], 0, "{v}");
        assert!(v["setpoints_sent"].as_u64().unwrap() >= r.summary.steps);
    }
}

fn velocity_setpoints(mut sc: Scenario) -> Scenario {
    sc.file.mission.setpoints = Setpoints::Velocity;
    sc
}

#[test]
fn px4_flight_of_ideal_vehicles_matches_simulate() {
    let sc = narrow_passage();
    matches_simulate(&sc, Flavour::Px4, "ideal-px4", REFERENCE_SETPOINTS_MATCH_M);
    let sc = velocity_setpoints(sc);
    matches_simulate(&sc, Flavour::Px4, "ideal-px4-v", VELOCITY_SETPOINTS_MATCH_M);
}

#[test]
fn ardupilot_flight_of_ideal_vehicles_matches_simulate() {
    let sc = narrow_passage();
    let f = Flavour::ArduPilot;
    matches_simulate(&sc, f, "ideal-ap", REFERENCE_SETPOINTS_MATCH_M);
    let sc = velocity_setpoints(sc);
    matches_simulate(&sc, f, "ideal-ap-v", VELOCITY_SETPOINTS_MATCH_M);
}

#[test]
fn the_reference_profile_flies_its_sequential_update() {
    let sc = Scenario::load(&repo_path("configs/reference/narrow-passage.toml")).unwrap();
    // The published code from its published start: about 1.8 thousand steps, closest pair
    // after the start near 0.37 m.
    let s = simulate_to_dir(&sc, 1, &out_dir("reference-offline"), || 0.0).unwrap();
    assert_eq!(s.steps, 1798);
    assert!(
        (s.min_pair_distance_after_start - 0.373).abs() < 0.001,
        "{s:?}"
    );
    matches_simulate(&sc, Flavour::Px4, "reference", REFERENCE_SETPOINTS_MATCH_M);
    let sc = velocity_setpoints(sc);
    let tol = VELOCITY_SETPOINTS_SEQUENTIAL_MATCH_M;
    matches_simulate(&sc, Flavour::Px4, "reference-v", tol);
}

#[test]
fn a_lossy_jittery_link_reaches_the_goal_and_repeats_exactly() {
    // 5 % loss and 20 ms of jitter each way, the default vehicle model with its velocity lag.
    let sc = narrow_passage();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let mut o = SitlOptions::new(flavour);
        o.faults.loss = 0.05;
        o.faults.jitter = Duration::from_millis(20);
        let (r, out) = memory_flight(&format!("lossy-{flavour}"), sc.clone(), o.clone());
        assert_eq!(r.outcome, Outcome::Reached, "{r:?}");
        let min = r.summary.min_pair_distance_after_start;
        eprintln!("{flavour}: closest pair after the start {min:.3} m");
        assert!(r.summary.min_obstacle_clearance > 0.0, "{:?}", r.summary);
        let timing: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap())
                .unwrap();
        let gaps: u64 = timing["vehicles"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v["sequence_gaps"].as_u64().unwrap())
            .sum();
        assert!(gaps > 0, "5 % loss shows up as sequence gaps");
        let (_, again) = memory_flight(&format!("lossy-{flavour}-again"), sc.clone(), o);
        assert_eq!(
            std::fs::read(out.join("trajectory.csv")).unwrap(),
            std::fs::read(again.join("trajectory.csv")).unwrap(),
            "the same seed flies the same trajectory"
        );
    }
}

#[test]
fn a_killed_vehicle_leaves_four_that_reform_and_reach_the_goal() {
    let sc = narrow_passage();
    let mut o = SitlOptions::new(Flavour::Px4);
    // The right wingtip (slot 4) dies during the formation flight.
    o.kill = vec![(4, Duration::from_secs(20))];
    let (r, out) = memory_flight("kill", sc.clone(), o);
    assert_safe(&r, sc.params.r_a);
    assert_eq!(flying_at_end(&out), vec![0, 1, 2, 3], "the dead one left");
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, Event::Reformed { vehicles: 4, .. })),
        "{:?}",
        r.events
    );
}

fn ended_with(r: &companion::fly::FlyReport, f: impl Fn(&Event) -> bool, what: &str) {
    assert!(r.events.iter().any(f), "expected {what}: {:?}", r.events);
}

#[test]
fn a_silent_vehicle_fails_the_start_naming_it() {
    let mut sc = narrow_passage();
    sc.file.mission.connect_timeout_s = 20.0;
    // System 3 (vehicle 2) never gets a word through.
    let (r, _) = memory_flight_with(
        "silent",
        sc,
        SitlOptions::new(Flavour::Px4),
        tapped(|_, _, v, _| v != 2),
    );
    let Outcome::Failed(why) = &r.outcome else {
        panic!("{:?}", r.outcome)
    };
    assert!(
        why.contains("system 3") && why.contains("no heartbeat"),
        "{why}"
    );
    assert_eq!(r.summary.steps, 0);
}

/// Drops vehicle 0's positions from `after` on; everything else passes.
fn positions_stop(after: Duration) -> impl FnMut(Duration, Direction, usize, &[u8]) -> bool {
    move |t, d, v, bytes| {
        !(d == Direction::FromVehicle && v == 0 && t > after && carries(bytes, 32))
    }
}

#[test]
fn positions_that_stop_during_an_ardupilot_climb_time_out() {
    let mut sc = narrow_passage();
    sc.file.mission.climb_timeout_s = 15.0;
    // Vehicle 0 keeps its heartbeat but sends no position after 9 s (during its own takeoff,
    // which needs no set-points): only the climb deadline can end the wait.
    let (r, _) = memory_flight_with(
        "no-positions-ardupilot",
        sc,
        SitlOptions::new(Flavour::ArduPilot),
        tapped(positions_stop(Duration::from_secs(9))),
    );
    let Outcome::Failed(why) = &r.outcome else {
        panic!("{:?}", r.outcome)
    };
    assert!(
        why.contains("system 1") && why.contains("did not reach 5 m in 15 s"),
        "{why}"
    );
}

#[test]
fn a_px4_failsafe_during_the_climb_is_noticed() {
    // Without positions the companion sends no set-points; PX4's offboard-loss failsafe
    // switches to AUTO.RTL, and the start fails naming it.
    let (r, _) = memory_flight_with(
        "no-positions-px4",
        narrow_passage(),
        SitlOptions::new(Flavour::Px4),
        tapped(positions_stop(Duration::from_secs(6))),
    );
    let Outcome::Failed(why) = &r.outcome else {
        panic!("{:?}", r.outcome)
    };
    assert!(
        why.contains("system 1 left OFFBOARD (now AUTO.RTL)"),
        "{why}"
    );
}

#[test]
fn an_autopilot_that_never_gets_ready_is_a_clear_error() {
    let mut sc = narrow_passage();
    sc.file.mission.arm_timeout_s = 8.0;
    // PX4 reports positions long before its estimator lets it arm; this one never does.
    let mut o = SitlOptions::new(Flavour::Px4);
    o.boot_delay = Some(Duration::from_secs(3600));
    let (r, _) = memory_flight("never-ready", sc, o);
    let Outcome::Failed(why) = &r.outcome else {
        panic!("{:?}", r.outcome)
    };
    assert!(why.contains("not armed after 8 s"), "{why}");
    assert!(
        why.contains("Resolve system health"),
        "the autopilot's own words: {why}"
    );
}

#[test]
fn hold_all_stops_everyone_when_one_is_lost() {
    let mut sc = narrow_passage();
    sc.file.mission.on_vehicle_lost = proto::scenario::OnVehicleLost::HoldAll;
    let mut o = SitlOptions::new(Flavour::Px4);
    o.kill = vec![(1, Duration::from_secs(20))];
    let (r, _) = memory_flight("hold-all", sc, o);
    assert!(
        matches!(r.outcome, Outcome::VehicleLost(_)),
        "{:?}",
        r.outcome
    );
    for sys in [1u8, 3, 4, 5] {
        ended_with(
            &r,
            |e| matches!(e, Event::Holding { system_id, .. } if *system_id == sys),
            &format!("system {sys} holding"),
        );
    }
}

#[test]
fn land_all_lands_everyone_when_one_is_lost() {
    let mut sc = narrow_passage();
    sc.file.mission.on_vehicle_lost = proto::scenario::OnVehicleLost::LandAll;
    let mut o = SitlOptions::new(Flavour::ArduPilot);
    o.kill = vec![(3, Duration::from_secs(20))];
    let (r, _) = memory_flight("land-all", sc, o);
    assert!(
        matches!(r.outcome, Outcome::VehicleLost(_)),
        "{:?}",
        r.outcome
    );
    for sys in [1u8, 2, 3, 5] {
        ended_with(
            &r,
            |e| matches!(e, Event::Landed { system_id } if *system_id == sys),
            &format!("system {sys} landed"),
        );
    }
}

#[test]
fn an_interrupt_sends_every_vehicle_to_its_hold_mode() {
    let sc = narrow_passage();
    let (r, _) = memory_flight_with(
        "interrupt",
        sc,
        SitlOptions::new(Flavour::ArduPilot),
        Hooks {
            interrupt_at: Some(Duration::from_secs(25)),
            ..Hooks::default()
        },
    );
    assert_eq!(r.outcome, Outcome::Interrupted);
    for sys in 1u8..=5 {
        ended_with(
            &r,
            |e| matches!(e, Event::Holding { system_id, mode } if *system_id == sys && mode == "BRAKE"),
            &format!("system {sys} in BRAKE"),
        );
    }
}

#[test]
fn a_killed_leader_leaves_a_v_that_reforms_around_the_falling_vehicle() {
    // The leader (slot 2 of 5) dies in the funnel: the followers were steering on it; the
    // re-formed V keeps r_a from where it falls and finishes.
    let sc = narrow_passage();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let mut o = SitlOptions::new(flavour);
        o.kill = vec![(2, Duration::from_secs(18))];
        let (r, out) = memory_flight(&format!("kill-leader-{flavour}"), sc.clone(), o);
        assert_safe(&r, sc.params.r_a);
        assert_eq!(flying_at_end(&out), vec![0, 1, 3, 4], "{flavour}");
    }
}

#[test]
fn a_vehicle_without_positions_leaves_and_is_stopped_in_its_hold_mode() {
    // ArduPilot keeps flying GUIDED without our set-points (it stops after GUID_TIMEOUT): the
    // companion drops it after 3 s without a position and sends it to BRAKE; the rest go on.
    let sc = narrow_passage();
    let (r, _) = memory_flight_with(
        "no-positions-formation",
        sc.clone(),
        SitlOptions::new(Flavour::ArduPilot),
        tapped(positions_stop(Duration::from_secs(30))),
    );
    assert_eq!(r.outcome, Outcome::Reached, "{:?}", r.events);
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, Event::Left { system_id: 1, why } if why.contains("no position"))),
        "{:?}",
        r.events
    );
    let left = r
        .events
        .iter()
        .position(|e| matches!(e, Event::Left { system_id: 1, .. }))
        .unwrap();
    assert!(
        r.events[left..]
            .iter()
            .any(|e| matches!(e, Event::Holding { system_id: 1, mode } if mode == "BRAKE")),
        "{:?}",
        r.events
    );
}

#[test]
fn after_a_stall_buffered_samples_are_not_answered_as_fresh() {
    // The companion stalls for 2 s in the formation flight; the samples the vehicles sent
    // meanwhile arrive at once. None of them is answered: every set-point echoes a sample
    // taken at most telemetry_max_age_s before it left.
    let sc = narrow_passage();
    let max_age = Duration::from_secs_f64(sc.file.mission.telemetry_max_age_s);
    let mut worst = Duration::ZERO;
    let mut answered_stale = 0;
    let tap = |t: Duration, d: Direction, _v: usize, bytes: &[u8]| {
        if d == Direction::ToVehicle {
            let mut st = proto::wire::WireStats::default();
            proto::wire::parse_datagram(bytes, &mut st, |_, m| {
                if let mavlink::dialects::ardupilotmega::MavMessage::SET_POSITION_TARGET_LOCAL_NED(
                    sp,
                ) = m
                    && sp.time_boot_ms > 0
                {
                    let age = t.saturating_sub(Duration::from_millis(u64::from(sp.time_boot_ms)));
                    worst = worst.max(age);
                    if age > max_age {
                        answered_stale += 1;
                    }
                }
            });
        }
        true
    };
    let (r, _) = memory_flight_with(
        "stall",
        sc,
        SitlOptions::new(Flavour::Px4),
        Hooks {
            tap: Box::new(tap),
            stall: Some((Duration::from_secs(20), Duration::from_secs(22))),
            ..Hooks::default()
        },
    );
    assert_eq!(answered_stale, 0, "worst age answered {worst:?}");
    // PX4's own failsafe acted while nothing came from us.
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, Event::Left { why, .. } if why.contains("AUTO.RTL"))),
        "{:?}",
        r.events
    );
}

#[test]
fn a_vehicle_sent_to_hold_as_it_falls_silent_and_then_lost_ends_nothing() {
    // The leader dies at 18 s, but one more heartbeat of it arrives at 18.5 s (as when its
    // last heartbeat trails its last position): at 21 s it has no position yet is still heard,
    // so it is sent to hold; at 21.5 s it is lost, and the hold command is never answered.
    // That unanswered command is no start-up failure: the other four finish.
    let sc = narrow_passage();
    let mut o = SitlOptions::new(Flavour::Px4);
    o.kill = vec![(2, Duration::from_secs(18))];
    let offboard = forgery::px4_armed_heartbeat(proto::autopilot::Mode::Offboard);
    let own: std::net::SocketAddr = "127.0.0.1:40003".parse().unwrap();
    let inject = vec![(
        Duration::from_millis(18_500),
        own,
        2,
        forgery::frame(3, 0, &offboard),
    )];
    let (r, out) = memory_flight_with(
        "held-then-lost",
        sc.clone(),
        o,
        Hooks {
            inject,
            ..Hooks::default()
        },
    );
    assert_eq!(r.outcome, Outcome::Reached, "{:?}", r.events);
    assert_safe(&r, sc.params.r_a);
    assert_eq!(flying_at_end(&out), vec![0, 1, 3, 4]);
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, Event::Left { system_id: 3, why } if why.contains("no position"))),
        "{:?}",
        r.events
    );
}

#[test]
fn forged_frames_change_nothing_and_are_counted() {
    let sc = narrow_passage();
    let o = || SitlOptions::new(Flavour::Px4);
    let (_, clean) = memory_flight("forge-clean", sc.clone(), o());
    // A forger elsewhere on the network, speaking for system 3 (vehicle 2): positions and a
    // heartbeat in AUTO.LOITER, every 20 ms between 15 and 20 s.
    let elsewhere: std::net::SocketAddr = "10.0.0.66:5555".parse().unwrap();
    let mut inject = Vec::new();
    for k in 0..250u32 {
        let t = Duration::from_millis(15_000 + 20 * u64::from(k));
        let msg = if k % 50 == 0 {
            forgery::loiter_heartbeat()
        } else {
            forgery::position(15_000 + 20 * k, -3.0)
        };
        inject.push((t, elsewhere, 2, forgery::frame(3, k as u8, &msg)));
    }
    let (r, out) = memory_flight_with(
        "forge-elsewhere",
        sc.clone(),
        o(),
        Hooks {
            inject,
            ..Hooks::default()
        },
    );
    assert_safe(&r, sc.params.r_a);
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    assert_eq!(
        timing["routing"]["foreign_source"], 250,
        "{}",
        timing["routing"]
    );
    assert_eq!(
        std::fs::read(clean.join("trajectory.csv")).unwrap(),
        std::fs::read(out.join("trajectory.csv")).unwrap(),
        "the forged frames moved nothing"
    );

    // The same forger behind the vehicle's own address (a spoofed source): wild samples are
    // dropped as implausible, one heartbeat does not take the vehicle out of the formation.
    let own: std::net::SocketAddr = "127.0.0.1:40003".parse().unwrap();
    // Each 5 ms after a true sample, stamped with its own (newer) time.
    let at = |k: u32| 16_005 + 20 * k;
    let wild = [
        forgery::position(at(0), 1e30),
        forgery::position(at(1), f32::NAN),
        forgery::position(at(2), 1000.0),
        forgery::position(4_000_000_000, 0.0),
        forgery::loiter_heartbeat(),
    ];
    let inject = wild
        .iter()
        .zip(0u32..)
        .map(|(m, k)| {
            (
                Duration::from_millis(u64::from(at(k))),
                own,
                2,
                forgery::frame(3, 200 + k as u8, m),
            )
        })
        .collect();
    let (r, out) = memory_flight_with(
        "forge-own",
        sc.clone(),
        o(),
        Hooks {
            inject,
            ..Hooks::default()
        },
    );
    assert_safe(&r, sc.params.r_a);
    assert!(
        !r.events.iter().any(|e| matches!(e, Event::Left { .. })),
        "{:?}",
        r.events
    );
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    let v = &timing["vehicles"][2];
    for key in [
        "dropped_out_of_reach",
        "dropped_non_finite",
        "dropped_position_jump",
        "dropped_time_jump",
    ] {
        assert_eq!(v[key], 1, "{key}: {v}");
    }
    let clean_timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(clean.join("timing.json")).unwrap()).unwrap();
    let unconfirmed = |t: &serde_json::Value| t["vehicles"][2]["unconfirmed_heartbeats"].as_u64();
    assert_eq!(
        unconfirmed(&timing),
        unconfirmed(&clean_timing).map(|n| n + 1),
        "the forged heartbeat is the one more not believed"
    );
    assert_eq!(
        std::fs::read(clean.join("trajectory.csv")).unwrap(),
        std::fs::read(out.join("trajectory.csv")).unwrap(),
        "the forged frames moved nothing"
    );
}

/// Ten vehicles through the narrow passage, flown with each autopilot's identified response
/// (`docs/sitl.md`): safe, because the safety filter gives vehicles that answer late and
/// overshoot the time to close a gap (`mission.safety_time_constant_s`). With the offline
/// run's 0.25 s, the filter kept the references apart and the vehicles came to 8 and 1 cm of
/// each other, with 6 collisions each; from n = 7 no flight of either model was safe.
#[test]
fn ten_vehicles_with_the_identified_responses_pass_safely() {
    let mut file = narrow_passage().file;
    file.formation.n = 10;
    file.start.spread = 2.0;
    let sc = Scenario::from_file(file, &repo_path("configs/narrow-passage.toml")).unwrap();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let (r, _) = memory_flight(
            &format!("ten-{flavour}"),
            sc.clone(),
            SitlOptions::new(flavour),
        );
        eprintln!(
            "{flavour}: {} steps, closest pair after the start {:.3} m, least clearance {:.3} m",
            r.summary.steps,
            r.summary.min_pair_distance_after_start,
            r.summary.min_obstacle_clearance
        );
        assert_safe(&r, sc.params.r_a);
    }
}
