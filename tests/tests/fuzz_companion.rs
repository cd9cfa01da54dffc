//! The companion's link layer under fuzz: 10^5 hostile datagrams (random, truncated,
//! bit-flipped, CRC-valid with wild contents) never panic it, never grow its memory, and
//! change nothing in a flight (the memory test is `fuzz_core_memory`, alone in its process).

use companion::fly::harness::Hooks;
use companion::fly::{Outcome, SitlOptions};
use integration_tests::flights::{assert_safe, memory_flight, memory_flight_with, narrow_passage};
use integration_tests::fuzz::{Fuzzer, hostile};
use proto::autopilot::Flavour;
use std::time::Duration;

const DATAGRAMS: usize = 100_000;

#[test]
fn a_flight_under_a_hundred_thousand_hostile_datagrams_flies_as_a_clean_one() {
    let sc = narrow_passage();
    let o = || SitlOptions::new(Flavour::Px4);
    let (_, clean) = memory_flight("fuzz-clean", sc.clone(), o());
    let mut fz = Fuzzer::new(7, (1..=5).collect());
    // Spread over the whole flight, start-up included (the in-memory vehicles are at
    // 127.0.0.1:40001 and up).
    let inject = (0..DATAGRAMS)
        .map(|k| {
            let (from, v, d) = hostile(&mut fz, k, 40_000);
            (Duration::from_micros(k as u64 * 400), from, v, d)
        })
        .collect();
    let (r, out) = memory_flight_with(
        "fuzz-flight",
        sc.clone(),
        o(),
        Hooks {
            inject,
            ..Hooks::default()
        },
    );
    assert_eq!(r.outcome, Outcome::Reached, "{:?}", r.events);
    assert_safe(&r, sc.params.r_a);
    assert_eq!(
        std::fs::read(clean.join("trajectory.csv")).unwrap(),
        std::fs::read(out.join("trajectory.csv")).unwrap(),
        "the hostile datagrams changed the flight"
    );
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    let routing = &timing["routing"];
    let dropped =
        routing["foreign_source"].as_u64().unwrap() + routing["unknown_system"].as_u64().unwrap();
    assert!(dropped > 10_000, "{routing}");
}
