//! Control-step and whole-run benchmarks.
//!
//! `cargo bench -p companion --bench control`

use companion::sim::Simulation;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use proto::vshape::{desired_position, leader_index};
use proto::world::narrow_passage;
use proto::{Controller, Params, Scenario, UavState, World, v2};
use std::hint::black_box;
use std::path::Path;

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
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut group = c.benchmark_group("narrow_passage_run");
    group.sample_size(30);
    for (name, file) in [
        ("default", "configs/narrow-passage.toml"),
        ("reference", "configs/reference/narrow-passage.toml"),
    ] {
        let sc = Scenario::load(&root.join(file)).unwrap();
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut sim = Simulation::new(&sc, 1).unwrap();
                let outcome = sim.run(|_| {});
                assert!(outcome.reached_goal);
                black_box(outcome.steps)
            })
        });
    }
    group.finish();
}

/// `companion simulate` as a user runs it: the whole process (start, scenario parsing, the run,
/// trajectory.csv, metrics.csv, summary.json) into a fresh directory, without the figures.
/// The floor beside it is the same binary printing its version: process start alone.
fn simulate_process(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let exe = env!("CARGO_BIN_EXE_companion");
    let scenario = root.join("configs/narrow-passage.toml");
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

criterion_group!(benches, control_step, narrow_passage_run, simulate_process);
criterion_main!(benches);
