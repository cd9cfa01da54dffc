//! Soaks in memory on a virtual clock: injected faults of the bundled SITL show up in the
//! window they happen in and fail the threshold they break, and only that one.

use companion::fly::harness::fly_in_memory;
use companion::fly::{FlyReport, Outcome, SitlOptions, SoakRun};
use companion::timing::WindowReport;
use companion::timing::verdict::{Check, Verdict};
use integration_tests::flights::options;
use integration_tests::repo_path;
use integration_tests::scratch::Scratch;
use proto::Scenario;
use proto::autopilot::Flavour;
use std::path::Path;
use std::time::Duration;

/// Soak course, 2 minutes of formation flight, vehicles set up by `sitl`.
fn soak(name: &str, sitl: impl FnOnce(&mut SitlOptions)) -> (FlyReport, Scratch) {
    let sc = Scenario::load(&repo_path("configs/soak.toml")).unwrap();
    let mut o = SitlOptions::new(Flavour::Px4);
    sitl(&mut o);
    let (mut opts, out) = options(name, sc, o, false);
    opts.in_memory = true;
    opts.soak = Some(SoakRun {
        duration: Duration::from_secs(120),
        laps: 0,
    });
    (fly_in_memory(&opts).unwrap(), out)
}

fn check<'a>(v: &'a Verdict, name: &str) -> &'a Check {
    v.checks
        .iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no check {name} in {v:#?}"))
}

fn failed(v: &Verdict) -> Vec<&str> {
    v.checks
        .iter()
        .filter(|c| !c.pass)
        .map(|c| c.name.as_str())
        .collect()
}

fn windows(out: &Path) -> Vec<WindowReport> {
    std::fs::read_to_string(out.join("timing.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// The window that holds flight time `t`.
fn window_of(ws: &[WindowReport], t: f64) -> &WindowReport {
    ws.iter()
        .find(|w| w.start_s <= t && t < w.end_s)
        .unwrap_or_else(|| panic!("no window holds {t} s"))
}

#[test]
fn a_clean_soak_passes_every_threshold_and_flies_back_and_forth() {
    let (r, out) = soak("clean", |_| {});
    let v = r.verdict.as_ref().unwrap();
    assert_eq!(r.outcome, Outcome::Completed);
    assert!(v.pass, "{:#?}", v);
    assert!(r.legs >= 2, "flew there and back: {} legs", r.legs);
    assert!(r.summary.safe, "{:?}", r.summary);
    let ws = windows(&out);
    // Judged: the windows wholly inside the 120 s of formation flight.
    assert!(v.windows_judged >= 10, "{}", v.windows_judged);
    assert_eq!(
        ws.iter().filter(|w| w.checked).count() as u64,
        v.windows_judged
    );
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    // Every vehicle's LOCAL_POSITION_NED at its requested 50 Hz, and the gap histogram of
    // every stream kept in the run's figures.
    for s in t["run"]["sources"].as_array().unwrap() {
        let lpn = s["streams"]
            .as_array()
            .unwrap()
            .iter()
            .find(|st| st["name"] == "LOCAL_POSITION_NED")
            .unwrap();
        let hz = lpn["rate_hz"].as_f64().unwrap();
        assert!((hz - 50.0).abs() < 1.0, "{hz}");
        assert!(!lpn["inter_buckets"].as_array().unwrap().is_empty());
    }
    assert_eq!(t["verdict"]["pass"], true);
}

#[test]
fn a_killed_vehicle_fails_its_rate_and_gap_in_the_window_it_died() {
    let (r, out) = soak("kill", |o| o.kill = vec![(2, Duration::from_secs(63))]);
    let v = r.verdict.as_ref().unwrap();
    assert!(!v.pass);
    let ws = windows(&out);
    let died = window_of(&ws, 63.0);
    for name in ["min_rate LOCAL_POSITION_NED", "min_rate HEARTBEAT"] {
        let c = check(v, name);
        let first = c.first_failure.as_ref().unwrap();
        assert!(first.source.starts_with("system 3 "), "{name}: {first:?}");
        assert_eq!(first.at_s, died.start_s, "{name}: the window of the death");
    }
    let gap = check(v, "max_gap LOCAL_POSITION_NED");
    let first = gap.first_failure.as_ref().unwrap();
    assert!(first.source.starts_with("system 3 "), "{first:?}");
    assert!(
        (first.at_s - 63.0).abs() < 0.05,
        "the gap begins at the death: {first:?}"
    );
    // Nothing else broke: the others kept their streams, and no frame was lost.
    assert!(check(v, "max_loss").pass, "{:#?}", check(v, "max_loss"));
    let mut f = failed(v);
    f.sort();
    assert_eq!(
        f,
        [
            "max_gap HEARTBEAT",
            "max_gap LOCAL_POSITION_NED",
            "min_rate HEARTBEAT",
            "min_rate LOCAL_POSITION_NED"
        ]
    );
    // The window before the death passed for that vehicle.
    let before = window_of(&ws, 55.0);
    let s3 = before
        .sources
        .iter()
        .find(|s| s.key.system_id == 3)
        .unwrap();
    let lpn = s3
        .streams
        .iter()
        .find(|s| s.name == "LOCAL_POSITION_NED")
        .unwrap();
    assert!(lpn.rate_hz > 45.0, "{lpn:?}");
}

#[test]
fn datagram_loss_fails_the_loss_threshold_only() {
    let (r, _) = soak("loss", |o| o.faults.loss = 0.05);
    let v = r.verdict.as_ref().unwrap();
    let loss = check(v, "max_loss");
    assert!(!loss.pass);
    let worst = loss.worst.as_ref().unwrap().value;
    assert!((0.02..0.2).contains(&worst), "worst window loss {worst}");
    // 5 % of 50 Hz leaves more than the 40 Hz asked for.
    assert!(check(v, "min_rate LOCAL_POSITION_NED").pass);
    assert_eq!(failed(v), ["max_loss"], "{:#?}", v);
}

#[test]
fn a_link_outage_fails_the_gap_in_its_window() {
    let down = (Duration::from_secs(70), Duration::from_millis(70_800));
    let (r, out) = soak("link-down", |o| o.faults.link_down = Some(down));
    let v = r.verdict.as_ref().unwrap();
    let gap = check(v, "max_gap LOCAL_POSITION_NED");
    assert!(!gap.pass);
    let first = gap.first_failure.as_ref().unwrap();
    assert!((first.at_s - 70.0).abs() < 0.05, "{first:?}");
    assert!((780.0..900.0).contains(&first.value), "{first:?}");
    // Every vehicle's gap, in the window of the outage, and no other window.
    let ws = windows(&out);
    let hit = window_of(&ws, 70.0);
    for s in &hit.sources {
        let lpn = s
            .streams
            .iter()
            .find(|x| x.name == "LOCAL_POSITION_NED")
            .unwrap();
        assert!(lpn.max_gap_ms > 780.0, "{s:?}");
    }
    for w in ws.iter().filter(|w| w.checked && w.index != hit.index) {
        for s in &w.sources {
            let lpn = s
                .streams
                .iter()
                .find(|x| x.name == "LOCAL_POSITION_NED")
                .unwrap();
            assert!(lpn.max_gap_ms < 100.0, "window {}: {lpn:?}", w.index);
        }
    }
    assert_eq!(gap.failures, 5, "one failing window per vehicle");
    // The rate over that window stays above 40 Hz.
    assert!(check(v, "min_rate LOCAL_POSITION_NED").pass);
    assert_eq!(r.outcome, Outcome::Completed);
}
