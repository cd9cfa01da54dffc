//! Control-step and whole-run benchmarks.
//!
//! `cargo bench -p companion --bench control`
//!
//! `numpy_anchor` times the reference narrow-passage run beside a numpy port of the published
//! loop (`benches/numpy_reference.py`, in a venv it creates under the target directory) and
//! prints both medians and their ratio, then times the two by turns, a pair of batches at a
//! time, and prints the median of the pairs' ratios:
//! `cargo bench -p companion --bench control -- numpy_anchor`.

mod anchor;

use companion::sim::Simulation;
use criterion::{
    BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group, criterion_main,
};
use proto::vshape::{desired_position, leader_index};
use proto::world::narrow_passage;
use proto::{Controller, Obstacle, Params, Polygon, Scenario, UavState, World, v2};
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const REFERENCE: &str = "configs/reference/narrow-passage.toml";

fn repo_file(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// One whole offline run to the goal, as `companion simulate` does it without outputs.
fn run_to_goal(sc: &Scenario) -> Simulation {
    let mut sim = Simulation::new(sc, 1).unwrap();
    let outcome = sim.run(|_| {});
    assert!(outcome.reached_goal);
    sim
}

/// n UAVs on their slots of a V with 5 % jitter, so every pair term is evaluated.
fn spread_v(n: usize, params: &Params) -> Vec<UavState> {
    let l = leader_index(n);
    (0..n)
        .map(|i| {
            let p = desired_position(i, l, v2(0.0, 3.5), 0.0, params.d, params.alpha);
            let jitter = v2(
                ((i * 7919) % 101) as f64 / 101.0 - 0.5,
                ((i * 104_729) % 103) as f64 / 103.0 - 0.5,
            );
            let mut s = UavState::at(p + jitter * 0.05 * params.d);
            s.v = v2(1.0, 0.0);
            s
        })
        .collect()
}

fn control_step(c: &mut Criterion) {
    let params = Params::default();
    let world = World::new(narrow_passage(0.7));
    let mut group = c.benchmark_group("control_step");
    for n in [5usize, 50, 500, 1000, 5000] {
        let states = spread_v(n, &params);
        let mut ctl = Controller::new(params);
        let mut out = Vec::with_capacity(n);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                ctl.commands(black_box(&states), &world, v2(22.0, 3.5), &mut out);
                black_box(out.len())
            })
        });
    }
    group.finish();
}

fn narrow_passage_run(c: &mut Criterion) {
    let mut group = c.benchmark_group("narrow_passage_run");
    group.sample_size(30);
    for (name, file) in [
        ("default", "configs/narrow-passage.toml"),
        ("reference", REFERENCE),
    ] {
        let sc = Scenario::load(&repo_file(file)).unwrap();
        group.bench_function(name, |b| {
            b.iter(|| black_box(run_to_goal(&sc).step_index()))
        });
    }
    // The same walls with every edge cut into 16 collinear pieces: 80 edges a wall, as a map
    // traced from real surroundings has, where the polygon search is most of a step.
    let mut sc = Scenario::load(&repo_file(REFERENCE)).unwrap();
    for o in &mut sc.world.obstacles {
        if let Obstacle::Polygon(poly) = o {
            let v = poly.vertices();
            let cut = (0..v.len())
                .flat_map(|k| {
                    let (a, b) = (v[k], v[(k + 1) % v.len()]);
                    (0..16).map(move |j| a + (b - a) * (j as f64 / 16.0))
                })
                .collect();
            *o = Obstacle::Polygon(Polygon::new(cut).unwrap());
        }
    }
    group.bench_function("reference_80_edge_walls", |b| {
        b.iter(|| black_box(run_to_goal(&sc).step_index()))
    });
    group.finish();
}

/// Our reference-profile run and the numpy port of the published loop, in one group and one
/// process, checked to compute the same run first; prints one line with both medians.
fn numpy_anchor(c: &mut Criterion) {
    let path = repo_file(REFERENCE);
    let sc = Scenario::load(&path).unwrap();
    let ours = run_to_goal(&sc);
    let (checked, mut numpy) = match anchor::start(&path, &ours) {
        Ok(started) => started,
        Err(why) => {
            println!("numpy anchor skipped: {why}");
            return;
        }
    };
    let mut group = c.benchmark_group("numpy_anchor");
    let rust_samples = 30;
    let mut rust = anchor::Samples::default();
    group.sample_size(rust_samples);
    group.bench_function("rust_reference", |b| {
        b.iter_custom(|iters| {
            let t = Instant::now();
            for _ in 0..iters {
                black_box(run_to_goal(&sc).step_index());
            }
            rust.record(iters, t.elapsed())
        })
    });
    // A numpy run takes tenths of a second: a few runs per sample, each sample alike.
    let numpy_samples = 10;
    let mut py = anchor::Samples::default();
    group
        .sample_size(numpy_samples)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(8));
    group.bench_function("numpy_reference", |b| {
        b.iter_custom(|iters| py.record(iters, numpy.time(iters)))
    });
    group.finish();
    let pairs = interleaved_ratios(&sc, &mut numpy);
    drop(numpy);
    if let (Some(r), Some(p)) = (rust.median(rust_samples), py.median(numpy_samples)) {
        println!(
            "reference narrow-passage run: rust {}, numpy {} (numpy {}), ratio {:.0}x, same {} \
             steps, final positions within {:.0e} m",
            anchor::human(r),
            anchor::human(p),
            checked.numpy_version,
            p.as_secs_f64() / r.as_secs_f64(),
            checked.steps,
            checked.max_position_diff
        );
    }
    let (lo, mid, hi) = (pairs[0], pairs[pairs.len() / 2], pairs[pairs.len() - 1]);
    println!(
        "reference narrow-passage run, interleaved: {} pairs of {RUST_RUNS_PER_PAIR} rust runs \
         and one numpy run, each pair's ratio: median {mid:.0}x (from {lo:.0}x to {hi:.0}x)",
        pairs.len()
    );
}

/// Rust runs in each interleaved pair: about as long as the one numpy run beside it.
const RUST_RUNS_PER_PAIR: u32 = 500;

/// The two loops timed by turns, a pair at a time, each pair's ratio sorted: the groups above
/// run one after the other, so a host that speeds up or slows down between them moves their
/// ratio, where it moves both halves of a pair alike.
fn interleaved_ratios(sc: &Scenario, numpy: &mut anchor::Numpy) -> Vec<f64> {
    let mut ratios: Vec<f64> = (0..15)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..RUST_RUNS_PER_PAIR {
                black_box(run_to_goal(sc).step_index());
            }
            let rust = t.elapsed().as_secs_f64() / f64::from(RUST_RUNS_PER_PAIR);
            numpy.time(1).as_secs_f64() / rust
        })
        .collect();
    ratios.sort_by(f64::total_cmp);
    ratios
}

/// `companion simulate` as a user runs it: the whole process (start, scenario parsing, the run,
/// trajectory.csv, metrics.csv, summary.json) into a fresh directory, without the figures.
/// The floor beside it is the same binary printing its version: process start alone.
fn simulate_process(c: &mut Criterion) {
    let exe = env!("CARGO_BIN_EXE_companion");
    let scenario = repo_file("configs/narrow-passage.toml");
    let base = std::env::temp_dir().join(format!("simulate-bench-{}", std::process::id()));
    let mut group = c.benchmark_group("simulate_process");
    group.sample_size(30);
    let mut k = 0u64;
    group.bench_function("narrow_passage_with_outputs", |b| {
        b.iter(|| {
            k += 1;
            let out = base.join(k.to_string());
            let st = std::process::Command::new(exe)
                .arg("simulate")
                .arg(&scenario)
                .arg("--out")
                .arg(&out)
                .arg("--no-plots")
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null())
                .status()
                .unwrap();
            assert!(st.success());
        })
    });
    group.bench_function("process_start_floor", |b| {
        b.iter(|| {
            let st = std::process::Command::new(exe)
                .arg("--version")
                .stdout(std::process::Stdio::null())
                .status()
                .unwrap();
            assert!(st.success());
        })
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&base);
}

criterion_group!(
    benches,
    control_step,
    narrow_passage_run,
    numpy_anchor,
    simulate_process
);
criterion_main!(benches);
