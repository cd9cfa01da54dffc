//! With the bundled SITL the companion turns off the streams it never reads at connect; for
//! real vehicles it leaves them, unless asked. Either way the flight is the same.

use companion::fly::SitlOptions;
use companion::fly::harness::{Direction, fly_in_memory_with};
use integration_tests::flights::{carries, narrow_passage, options, tapped};
use proto::autopilot::Flavour;
use std::cell::Cell;

/// ATTITUDE frames from the vehicles after the first 5 s of flight time, and the trajectory.
fn attitude_after_connect(name: &str, quiet: Option<bool>) -> (u64, Vec<u8>) {
    let (mut o, out) = options(name, narrow_passage(), SitlOptions::new(Flavour::Px4), true);
    o.quiet_streams = quiet;
    let n = Cell::new(0u64);
    let hooks = tapped(|t, dir, _, bytes| {
        if dir == Direction::FromVehicle && t.as_secs() >= 5 && carries(bytes, 30) {
            n.set(n.get() + 1);
        }
        true
    });
    let r = fly_in_memory_with(&o, hooks).unwrap();
    assert_eq!(r.outcome, companion::fly::Outcome::Reached, "{name}");
    (n.get(), std::fs::read(out.join("trajectory.csv")).unwrap())
}

#[test]
fn unread_streams_are_off_with_the_bundled_sitl_and_on_when_asked() {
    let (quiet, a) = attitude_after_connect("quiet-default", None);
    let (loud, b) = attitude_after_connect("quiet-off", Some(false));
    assert_eq!(quiet, 0, "ATTITUDE still streamed");
    // Five PX4 vehicles at 100 Hz for the whole flight.
    assert!(loud > 10_000, "{loud} ATTITUDE frames");
    assert!(a == b, "the streams we do not read change nothing");
}
