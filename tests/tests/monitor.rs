//! The monitor's core against the bundled SITL's pure fleet, in memory on a virtual clock:
//! it hears every stream of every vehicle while sending only heartbeats, and a vehicle that
//! dies fails its stream thresholds in the window it died in.

use companion::monitor::{MonitorCore, Output};
use companion::timing::WindowReport;
use companion::timing::verdict::Judge;
use integration_tests::repo_path;
use proto::Scenario;
use proto::autopilot::Flavour;
use proto::endpoint::Endpoint;
use sitl_sim::fleet::{Fleet, Route};
use sitl_sim::rig::{RigOptions, fleet_config};
use std::net::SocketAddr;
use std::time::Duration;

fn address(i: usize) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 40_001 + i as u16))
}

/// Monitors 5 PX4 vehicles for `secs` of virtual time, vehicle 1 dying at 23.5 s; returns the
/// windows and the fleet.
fn monitor(secs: u64) -> (Vec<WindowReport>, MonitorCore, Fleet) {
    let sc = Scenario::load(&repo_path("configs/soak.toml")).unwrap();
    let mut rig = RigOptions::new(Flavour::Px4);
    rig.kill = vec![(1, Duration::from_millis(23_500))];
    let mut fleet = Fleet::new(fleet_config(&sc, 1, &rig, 0).unwrap());
    let endpoints = (0..fleet.len())
        .map(|i| Endpoint::UdpOut(address(i)))
        .collect();
    let mut core = MonitorCore::new(endpoints, &sc.soak, true, None);
    let mut windows = Vec::new();
    let mut now = Duration::ZERO;
    let end = Duration::from_secs(secs);
    while now <= end {
        core.handle_timeout(now);
        let deadline = loop {
            match core.poll_output() {
                Output::Transmit { link, bytes, .. } => {
                    fleet.on_datagram(Route::Vehicle(link), &bytes, |_| {})
                }
                Output::Window(w) => windows.push(*w),
                Output::Timeout(d) => break d,
            }
        };
        fleet.advance(now);
        while let Some((i, bytes)) = fleet.poll_transmit() {
            core.handle_datagram(now, i, address(i), &bytes);
        }
        now = fleet
            .poll_timeout()
            .min(deadline)
            .max(now + Duration::from_nanos(1));
    }
    (windows, core, fleet)
}

#[test]
fn a_dead_vehicle_fails_its_streams_in_the_window_it_died() {
    let sc = Scenario::load(&repo_path("configs/soak.toml")).unwrap();
    let (windows, core, fleet) = monitor(60);
    assert_eq!(windows.len(), 6, "a window every 10 s");
    let mut judge = Judge::new(&sc.soak, true);
    for w in &windows {
        assert!(w.checked, "a monitor judges from the start");
        judge.window(w);
    }
    let v = judge.finish(&core.timing().run(core.now()));
    // PX4 streams LOCAL_POSITION_NED at 30 Hz by default: under the 40 Hz a flight needs,
    // for every vehicle from the second window on (the first only finds the streams).
    let rate = v
        .checks
        .iter()
        .find(|c| c.name == "min_rate LOCAL_POSITION_NED")
        .unwrap();
    assert!(!rate.pass);
    let gap = v
        .checks
        .iter()
        .find(|c| c.name == "max_gap LOCAL_POSITION_NED")
        .unwrap();
    let first = gap.first_failure.as_ref().unwrap();
    assert_eq!(first.source, "system 2 LOCAL_POSITION_NED");
    assert!((first.at_s - 23.5).abs() < 0.05, "{first:?}");
    // The dead vehicle's window: nothing after 23.5 s; every window after: nothing at all.
    let died = &windows[2];
    let s2 = |w: &WindowReport| {
        let s = w.sources.iter().find(|s| s.key.system_id == 2).unwrap();
        s.streams
            .iter()
            .find(|x| x.name == "LOCAL_POSITION_NED")
            .unwrap()
            .clone()
    };
    assert!((s2(died).rate_hz - 10.5).abs() < 0.5, "{:?}", s2(died));
    for w in &windows[3..] {
        assert_eq!(s2(w).count, 0);
    }
    // The others' streams, heard in full: heartbeats at 1 Hz, positions at 30 Hz, no loss.
    for w in &windows[1..] {
        for s in w.sources.iter().filter(|s| s.key.system_id != 2) {
            assert_eq!(s.lost, 0);
            for x in &s.streams {
                match x.name.as_str() {
                    "HEARTBEAT" => assert!((x.rate_hz - 1.0).abs() < 0.11, "{x:?}"),
                    "LOCAL_POSITION_NED" => assert!((x.rate_hz - 30.0).abs() < 0.5, "{x:?}"),
                    _ => {}
                }
            }
        }
    }
    // Only heartbeats reached the vehicles: not one command or set-point.
    for v in fleet.summary().vehicles {
        assert_eq!(v.vehicle.commands + v.vehicle.setpoints_accepted, 0);
    }
}
