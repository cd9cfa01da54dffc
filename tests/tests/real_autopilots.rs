//! The companion flying real PX4 and ArduPilot SITL autopilots (`../shared/autopilots`, or
//! `VSHAPE_PX4_DIR` / `VSHAPE_ARDUPILOT_DIR`) as a user runs it: the `companion` binary against
//! the scenario files in `configs/real/`, on the wall clock.
//!
//! Each test starts its own instances (one set at a time: they bind fixed ports) and skips
//! with one line where the autopilots are absent (a failure under `VSHAPE_REQUIRE=1`). What is
//! asserted is what a user must be able to rely on: the goal reached, no obstacle entered, no
//! pair closer than r_a after the start, a formation time within 1.5x the offline run's, and
//! every vehicle in its hold mode (or landed) at the end.

use integration_tests::autopilots::{ARDUPILOT_BASE_PORT, ATTEMPTS, Autopilots};
use integration_tests::scratch::Scratch;
use integration_tests::{companion_binary, repo_path};
use proto::autopilot::Flavour;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// What a flight left behind.
struct Flight {
    code: Option<i32>,
    log: String,
    summary: serde_json::Value,
    out: PathBuf,
    /// The flight's directory (scenario and `out`), kept while the flight is looked at.
    _dir: Scratch,
}

impl Flight {
    fn f64(&self, key: &str) -> f64 {
        self.summary[key].as_f64().unwrap_or(f64::NAN)
    }

    /// Lines of the log after the first one containing `marker`.
    fn after(&self, marker: &str) -> &str {
        self.log
            .split_once(marker)
            .map(|(_, rest)| rest)
            .unwrap_or("")
    }
}

/// The scenario of `configs/real/` for `flavour`, with its vehicles pointed at `ap` and
/// `mission` lines appended.
fn scenario(ap: &Autopilots, mission: &str, dir: &Path) -> PathBuf {
    let n = ap.instances.len();
    let name = format!("{}-sitl-{n}.toml", ap.flavour.name());
    let mut text = std::fs::read_to_string(repo_path(&format!("configs/real/{name}"))).unwrap();
    if ap.flavour == Flavour::ArduPilot {
        for i in 0..n as u16 {
            text = text.replace(
                &format!("udpin:127.0.0.1:{}", 14_550 + 10 * i),
                &format!("udpin:127.0.0.1:{}", ARDUPILOT_BASE_PORT + 10 * i),
            );
        }
    }
    for (i, inst) in ap.instances.iter().enumerate() {
        assert!(
            text.contains(&inst.url()),
            "vehicle {i} ({}) is in the scenario",
            inst.url()
        );
    }
    text = text.replace("[mission]\n", &format!("[mission]\n{mission}\n"));
    std::fs::create_dir_all(dir).unwrap();
    let file = dir.join(name);
    std::fs::write(&file, text).unwrap();
    file
}

/// [`fly`] against `n` fresh instances of `flavour` (`configs/real/FLAVOUR-sitl-N.toml`), flown once more on fresh ones when an
/// autopilot reported a fault of its own simulation ([`Autopilots::own_fault`]: on a busy
/// machine PX4's real-time simulation starves, and the flight then says nothing of the
/// companion); `None` where the autopilot is not here. The instances are returned for the
/// test's checks of their consoles, and stay alive until it ends.
fn fly_fresh(
    flavour: Flavour,
    n: usize,
    name: &str,
    mission: &str,
    args: &[&str],
    on_formation: impl Fn(&Child, &Autopilots),
) -> Option<(Autopilots, Flight)> {
    let mut attempt = 0;
    loop {
        attempt += 1;
        let ap = Autopilots::start(flavour, n, 1.0)?;
        let f = fly(name, &ap, mission, args, &on_formation);
        match ap.own_fault() {
            Some(fault) if attempt < ATTEMPTS => {
                eprintln!(
                    "{name}, attempt {attempt}: the autopilot failed on its own ({fault}); flying again"
                );
            }
            _ => return Some((ap, f)),
        }
    }
}

/// Runs `companion fly` against `ap`; `on_formation` is called once the formation flight
/// starts, with the companion's process.
fn fly(
    name: &str,
    ap: &Autopilots,
    mission: &str,
    args: &[&str],
    on_formation: impl FnOnce(&Child, &Autopilots),
) -> Flight {
    let dir = Scratch::new("vshape-real", name);
    let file = scenario(ap, mission, &dir);
    let out = dir.join("run");
    let mut child = Command::new(companion_binary())
        .arg("fly")
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .arg("--no-plots")
        .args(args)
        .env("RUST_LOG", "info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run companion");
    let mut log = String::new();
    let mut hook = Some(on_formation);
    for line in BufReader::new(child.stderr.take().unwrap()).lines() {
        let line = line.unwrap();
        if !line.contains(" progress ") {
            log.push_str(&line);
            log.push('\n');
        }
        if line.contains("formation flight starts")
            && let Some(h) = hook.take()
        {
            h(&child, ap);
        }
    }
    let code = child.wait().unwrap().code();
    let summary = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    eprintln!(
        "{name}: exit {code:?}, steps {}, formation time {:.1} s, closest pair after the start {:.3} m, least clearance {:.3} m",
        summary["steps"],
        summary["sim_time_s"].as_f64().unwrap_or(f64::NAN),
        summary["min_pair_distance_after_start"]
            .as_f64()
            .unwrap_or(f64::NAN),
        summary["min_obstacle_clearance"]
            .as_f64()
            .unwrap_or(f64::NAN)
    );
    Flight {
        code,
        log,
        summary,
        out,
        _dir: dir,
    }
}

/// The offline run of the same scenario: the formation time a flight is held to.
fn offline_time(ap: &Autopilots) -> f64 {
    let dir = Scratch::new("vshape-real", "offline");
    let file = scenario(ap, "", &dir);
    let sc = proto::Scenario::load(&file).unwrap();
    companion::simulate::simulate_to_dir(&sc, 1, &dir.join("sim"), || 0.0)
        .unwrap()
        .sim_time_s
}

fn assert_safe_at_goal(f: &Flight, ap: &Autopilots) {
    let why = || format!("{}\n{}", f.log, ap.consoles());
    assert_eq!(f.code, Some(0), "exit 0 is safe at the goal: {}", why());
    assert_eq!(f.summary["safe"], true, "{}", f.summary);
    let r_a = f.f64("r_a");
    assert!(
        f.f64("min_pair_distance_after_start") > r_a,
        "{}",
        f.summary
    );
    assert!(f.f64("min_obstacle_clearance") > 0.0, "{}", f.summary);
    let offline = offline_time(ap);
    let t = f.f64("sim_time_s");
    assert!(
        t <= 1.5 * offline,
        "formation time {t:.1} s against {offline:.1} s offline"
    );
    assert!(f.out.join("timing.json").exists());
}

/// The bundled SITL of the same flavour, in memory, flies the same scenario as `f` did on the
/// real autopilots: same outcome, closest pair and least clearance within 0.1 m, formation time
/// within 20 %.
fn assert_bundled_sitl_agrees(f: &Flight, ap: &Autopilots) {
    let dir = f.out.parent().unwrap();
    let file = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "toml"))
        .unwrap();
    let out = dir.join("bundled");
    let o = Command::new(companion_binary())
        .arg("fly")
        .arg(&file)
        .args([
            "--sitl",
            "--sitl-flavour",
            ap.flavour.name(),
            "--in-memory",
            "--no-plots",
        ])
        .arg("--out")
        .arg(&out)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let b: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let g = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let line = |k: &str| format!("{k}: real {:.3}, bundled {:.3}", g(&f.summary, k), g(&b, k));
    eprintln!(
        "bundled {} against real: {}; {}; {}",
        ap.flavour,
        line("sim_time_s"),
        line("min_pair_distance_after_start"),
        line("min_obstacle_clearance")
    );
    assert_eq!(
        o.status.code(),
        f.code,
        "same outcome: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for k in ["min_pair_distance_after_start", "min_obstacle_clearance"] {
        assert!((g(&f.summary, k) - g(&b, k)).abs() < 0.1, "{}", line(k));
    }
    let (tr, tb) = (g(&f.summary, "sim_time_s"), g(&b, "sim_time_s"));
    assert!((tb / tr - 1.0).abs() < 0.2, "{}", line("sim_time_s"));
}

/// Every vehicle reported `what` after `marker` in the log.
fn all_say(f: &Flight, marker: &str, what: impl Fn(u8) -> String, systems: &[u8]) {
    let after = f.after(marker);
    for &s in systems {
        let w = what(s);
        assert!(
            after.contains(&w),
            "expected '{w}' after '{marker}':\n{}",
            f.log
        );
    }
}

fn sleep_then(secs: f64) {
    std::thread::sleep(Duration::from_secs_f64(secs));
}

#[test]
fn px4_three_vehicles_pass_safely_and_land() {
    let Some((ap, f)) = fly_fresh(Flavour::Px4, 3, "px4-land", "", &["--land"], |_, _| {}) else {
        return;
    };
    assert_safe_at_goal(&f, &ap);
    assert_bundled_sitl_agrees(&f, &ap);
    all_say(
        &f,
        "reached the goal",
        |s| format!("system {s}: landed and disarmed"),
        &[1, 2, 3],
    );
}

/// `n` real ArduCopters through the passage: safe at the goal, as the bundled SITL predicts,
/// every one holding in BRAKE at the end.
fn ardupilot_passes_safely_and_holds(n: usize, name: &str) {
    let Some((ap, f)) = fly_fresh(Flavour::ArduPilot, n, name, "", &[], |_, _| {}) else {
        return;
    };
    assert_safe_at_goal(&f, &ap);
    assert_bundled_sitl_agrees(&f, &ap);
    let systems: Vec<u8> = (1..=n as u8).collect();
    all_say(
        &f,
        "reached the goal",
        |s| format!("system {s}: holding in BRAKE"),
        &systems,
    );
}

#[test]
fn ardupilot_three_vehicles_pass_safely_and_hold() {
    ardupilot_passes_safely_and_holds(3, "ardupilot");
}

/// Seven vehicles, where the flight's safety time constant is what keeps them apart: with the
/// offline run's 0.25 s a pair of these came to 0.09 m (exit 3) in two runs out of two; with
/// the default 2.5 s, 0.50 m (`docs/fly.md`). ArduCopter instances are light enough for seven
/// to run in real time on two cores; seven PX4 ones are not.
#[test]
fn ardupilot_seven_vehicles_pass_safely_and_hold() {
    ardupilot_passes_safely_and_holds(7, "ardupilot-7");
}

#[test]
fn px4_leader_killed_mid_flight_the_others_reform_and_finish() {
    // The leader (slot 1, system 2) dies 8 s into the formation flight.
    let Some((ap, f)) = fly_fresh(Flavour::Px4, 3, "px4-kill", "", &[], |_, ap| {
        sleep_then(8.0);
        ap.kill(1);
    }) else {
        return;
    };
    let why = format!("{}\n{}", f.log, ap.consoles());
    assert_eq!(f.code, Some(0), "the two left reach the goal safely: {why}");
    assert!(f.log.contains("re-forming a V of 2"), "{why}");
    assert_eq!(f.summary["safe"], true, "{}", f.summary);
}

#[test]
fn px4_ctrl_c_sends_every_vehicle_to_hold() {
    let Some((_ap, f)) = fly_fresh(Flavour::Px4, 3, "px4-ctrl-c", "", &[], |child, _| {
        sleep_then(5.0);
        let _ = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status();
    }) else {
        return;
    };
    assert_eq!(f.code, Some(130), "{}", f.log);
    all_say(
        &f,
        "Ctrl-C: stopping every vehicle",
        |s| format!("system {s}: holding in AUTO.LOITER"),
        &[1, 2, 3],
    );
}

#[test]
fn px4_hold_all_holds_the_rest_when_one_is_lost() {
    let Some((_ap, f)) = fly_fresh(
        Flavour::Px4,
        3,
        "px4-hold-all",
        "on_vehicle_lost = \"hold_all\"",
        &[],
        |_, ap| {
            sleep_then(6.0);
            ap.kill(2);
        },
    ) else {
        return;
    };
    assert_eq!(f.code, Some(1), "a lost vehicle ends the flight: {}", f.log);
    all_say(
        &f,
        "it leaves the formation",
        |s| format!("system {s}: holding in AUTO.LOITER"),
        &[1, 2],
    );
}

#[test]
fn ardupilot_land_all_lands_the_rest_when_one_is_lost() {
    let t0 = Instant::now();
    let Some((_ap, f)) = fly_fresh(
        Flavour::ArduPilot,
        3,
        "ardupilot-land-all",
        "on_vehicle_lost = \"land_all\"",
        &[],
        |_, ap| {
            sleep_then(6.0);
            ap.kill(0);
        },
    ) else {
        return;
    };
    eprintln!("land_all flight: {:.0} s wall", t0.elapsed().as_secs_f64());
    assert_eq!(f.code, Some(1), "a lost vehicle ends the flight: {}", f.log);
    all_say(
        &f,
        "it leaves the formation",
        |s| format!("system {s}: landed and disarmed"),
        &[2, 3],
    );
}
