//! Scenario tests: the shipped scenarios, flown offline, reach the goal safely.

use companion::metrics::Summary;
use companion::simulate::simulate_to_dir;
use integration_tests::repo_path;
use proto::Scenario;
use std::sync::atomic::{AtomicUsize, Ordering};

fn load(rel: &str) -> Scenario {
    Scenario::load(&repo_path(rel)).unwrap_or_else(|e| panic!("{e}"))
}

fn run(sc: &Scenario, seed: u64) -> Summary {
    static RUN: AtomicUsize = AtomicUsize::new(0);
    let k = RUN.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("vshape-test-{}-{k}", std::process::id()));
    let s = simulate_to_dir(sc, seed, &dir, || 0.0).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    s
}

fn assert_safe(s: &Summary, r_a: f64) {
    assert!(s.reached_goal, "{s:?}");
    assert!(s.min_pair_distance_after_start > r_a, "{s:?}");
    assert_eq!(s.collisions, 0, "{s:?}");
    assert!(s.min_obstacle_clearance > 0.0, "{s:?}");
    assert!(s.order_final > 0.9, "{s:?}");
}

#[test]
fn default_profile_crosses_the_narrow_passage_safely() {
    let sc = load("configs/narrow-passage.toml");
    for seed in 1..=8 {
        assert_safe(&run(&sc, seed), sc.params.r_a);
    }
}

#[test]
fn table_scenarios_reach_the_goal_collision_free() {
    for k in 1..=5 {
        let sc = load(&format!("configs/table/scenario-{k}.toml"));
        for seed in 1..=5 {
            let s = run(&sc, seed);
            assert_safe(&s, sc.params.r_a);
            // The V holds its spacing on average: within 40 % of d.
            assert!(
                (s.mean_consecutive_distance - sc.params.d).abs() < 0.4 * sc.params.d,
                "{k}: {s:?}"
            );
        }
    }
}

#[test]
fn reference_profile_reproduces_the_published_run() {
    let sc = load("configs/reference/narrow-passage.toml");
    let s = run(&sc, 0);
    assert!(s.reached_goal);
    // The published code reaches the goal in about 1.8 thousand steps, and after the first
    // second its closest pair stays near 0.37 m.
    assert!((1700..=1900).contains(&s.steps), "{s:?}");
    assert!(
        (s.min_pair_distance_after_start - 0.37).abs() < 0.02,
        "{s:?}"
    );
    assert_eq!(s.collisions, 0);
    // Explicit start positions: the seed does not matter.
    let again = run(&sc, 99);
    assert_eq!(s.steps, again.steps);
    assert_eq!(s.min_pair_distance, again.min_pair_distance);
}

#[test]
fn same_seed_gives_bit_identical_outputs() {
    let sc = load("configs/narrow-passage.toml");
    let base = std::env::temp_dir().join(format!("vshape-det-{}", std::process::id()));
    let read = |d: &std::path::Path| {
        ["trajectory.csv", "metrics.csv"].map(|f| std::fs::read(d.join(f)).unwrap())
    };
    simulate_to_dir(&sc, 42, &base.join("a"), || 0.0).unwrap();
    simulate_to_dir(&sc, 42, &base.join("b"), || 0.0).unwrap();
    simulate_to_dir(&sc, 43, &base.join("c"), || 0.0).unwrap();
    let (a, b, c) = (
        read(&base.join("a")),
        read(&base.join("b")),
        read(&base.join("c")),
    );
    assert_eq!(a, b);
    assert_ne!(a, c);
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn even_formations_fly_too() {
    let mut file = load("configs/narrow-passage.toml").file;
    for n in [2, 4, 6] {
        file.formation.n = n;
        let sc = Scenario::from_file(file.clone(), std::path::Path::new("even.toml")).unwrap();
        let s = run(&sc, 3);
        assert_safe(&s, sc.params.r_a);
    }
}
