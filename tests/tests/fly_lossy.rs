//! A flight that is not lock-stepped, over a lossy, jittery link. In its own test binary so it
//! does not share the machine with other flights: it runs on the SITL's clock, and a starved
//! process would be a different experiment.

use companion::fly::SitlOptions;
use companion::fly::mission::Outcome;
use integration_tests::flights::{narrow_passage, sitl_flight};
use proto::autopilot::Flavour;
use std::time::Duration;

#[test]
fn lossy_jittery_link_still_reaches_the_goal() {
    // The SITL runs on its own clock (2x real time to keep the test shorter; every rate,
    // timeout and fault runs in sim time) with 5 % loss and 20 ms jitter each way.
    let sc = narrow_passage();
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let mut o = SitlOptions::new(flavour);
        o.speedup = 2.0;
        o.faults.loss = 0.05;
        o.faults.jitter = Duration::from_millis(20);
        let (r, out) = sitl_flight(&format!("lossy-{flavour}"), sc.clone(), o);
        assert_eq!(r.outcome, Outcome::Reached, "{r:?}");
        // Not the lock-step flights' guarantee: with 5 % loss and 20 ms jitter the closest
        // pair after the start came to 0.25-0.32 m over eight runs here, below r_a = 0.3 m in
        // two of them (see docs/fly.md). What must hold: no obstacle is entered and no pair
        // comes anywhere near touching.
        let min = r.summary.min_pair_distance_after_start;
        eprintln!(
            "{flavour}: closest pair after the start {min:.3} m (r_a {} m)",
            sc.params.r_a
        );
        assert!(min > 0.5 * sc.params.r_a, "{:?}", r.summary);
        assert!(r.summary.min_obstacle_clearance > 0.0, "{:?}", r.summary);
        let sitl = r.sitl.as_ref().unwrap();
        assert!(
            sitl.collisions
                .iter()
                .all(|c| matches!(c.kind, sitl_sim::CollisionKind::Pair { .. })),
            "no obstacle entered: {:?}",
            sitl.collisions
        );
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
    }
}
