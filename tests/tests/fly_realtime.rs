//! The UDP driver in real time (not lock-stepped): many vehicles' telemetry arrives in bursts
//! on one shared socket, and the driver takes in what is queued between the core's outputs.
//! Nothing may be lost on the way: on a clean loopback link every frame each vehicle sent
//! reaches the core. The check is on sequence numbers, so it holds however slow the machine.

use companion::fly::{FlyOptions, SitlOptions, fly};
use integration_tests::flights::{narrow_passage, out_dir};
use proto::Scenario;
use proto::autopilot::Flavour;
use std::path::Path;

#[test]
fn a_real_time_flight_of_forty_loses_no_frame_on_a_clean_link() {
    let mut file = narrow_passage().file;
    file.formation.n = 40;
    file.world.narrow_passage = None;
    file.world.bounds = None;
    file.start.center = [0.0, 0.0];
    file.start.spread = 6.0;
    file.goal.position = [1000.0, 0.0];
    file.run.max_steps = 150;
    let sc = Scenario::from_file(file, Path::new("realtime-40.toml")).unwrap();
    let out = out_dir("realtime-40");
    let mut o = FlyOptions::new(sc, 1, out.to_path_buf());
    // Every default stream on: several datagrams per vehicle per period, so a burst is far
    // longer than one take-in of the driver.
    o.quiet_streams = Some(false);
    o.sitl = Some(SitlOptions::new(Flavour::Px4));
    let rt = companion::fly::runtime(&o).unwrap();
    let r = rt.block_on(fly(o)).unwrap();
    assert!(r.summary.steps >= 100, "{:?} {:?}", r.outcome, r.summary);
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    let vehicles = timing["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.len(), 40);
    for v in vehicles {
        assert_eq!(v["sequence_gaps"], 0, "system {}: {v}", v["system_id"]);
        assert!(
            v["telemetry_samples"].as_u64().unwrap() >= r.summary.steps,
            "system {}: {v}",
            v["system_id"]
        );
    }
    assert_eq!(timing["routing"]["foreign_source"], 0);
    assert_eq!(timing["routing"]["unknown_system"], 0);
    let _ = std::fs::remove_dir_all(&out);
}
