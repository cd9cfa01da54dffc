//! The speed anchor: the published narrow-passage loop ported to numpy
//! (`benches/numpy_reference.py`), run as a child process that criterion times through
//! `iter_custom`, so our run and a competent port of the published one are measured in the same
//! bench run, on the same machine load.
//!
//! Before any timing the port's `--check` run must give our step count and final positions: a
//! ratio against a port that computes something else would be worthless, so a mismatch panics.

#[path = "../../../tests/venv.rs"]
mod venv;

use companion::sim::Simulation;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Duration;

/// Within this (m) the port's final positions count as ours (see the script's docstring for
/// where the two may differ in the last bits).
const TOLERANCE: f64 = 1e-6;

/// What the port reported from its `--check` run, once checked against ours.
pub struct Checked {
    pub steps: u64,
    pub numpy_version: String,
    /// Largest distance between a UAV's final position in the two runs (m).
    pub max_position_diff: f64,
}

/// The port's `--serve` process: each request runs the loop `iters` times.
pub struct Numpy {
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: BufReader<ChildStdout>,
}

/// The port, checked and started; `Err` says why the anchor cannot run here (no python3, or
/// no package registry to install numpy from).
pub fn start(scenario: &Path, ours: &Simulation) -> Result<(Checked, Numpy), String> {
    let python = venv(Path::new(env!("CARGO_TARGET_TMPDIR")))?;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/numpy_reference.py");
    let checked = check(&python, &script, scenario, ours);
    let mut child = Command::new(&python)
        .arg(&script)
        .arg("--serve")
        .arg("--scenario")
        .arg(scenario)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("start numpy_reference.py --serve");
    let stdin = child.stdin.take();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    Ok((
        checked,
        Numpy {
            child,
            stdin,
            stdout,
        },
    ))
}

impl Numpy {
    /// Wall time of `iters` whole runs, measured inside the child with `time.perf_counter`,
    /// so the pipe round trip and the interpreter start are not counted against numpy.
    pub fn time(&mut self, iters: u64) -> Duration {
        let stdin = self.stdin.as_mut().unwrap();
        writeln!(stdin, "{iters}").unwrap();
        stdin.flush().unwrap();
        let mut line = String::new();
        self.stdout.read_line(&mut line).unwrap();
        let secs: f64 = line
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("numpy_reference.py --serve answered {line:?}"));
        Duration::from_secs_f64(secs)
    }
}

impl Drop for Numpy {
    /// Closing stdin ends the serve loop; waiting reaps the child.
    fn drop(&mut self) {
        drop(self.stdin.take());
        let _ = self.child.wait();
    }
}

/// Runs `--check` and panics unless it ran our steps to our final positions.
fn check(python: &Path, script: &Path, scenario: &Path, ours: &Simulation) -> Checked {
    let out = Command::new(python)
        .arg(script)
        .arg("--check")
        .arg("--scenario")
        .arg(scenario)
        .output()
        .expect("run numpy_reference.py --check");
    assert!(
        out.status.success(),
        "numpy_reference.py --check failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("--check prints JSON");
    let steps = v["steps"].as_u64().expect("steps");
    let finals = v["final_positions"].as_array().expect("final_positions");
    assert!(
        steps == ours.step_index() && v["reached_goal"] == true && ours.leader_at_goal(),
        "the numpy anchor computes another run: {steps} steps (goal reached: {}), ours {} \
         (goal reached: {})",
        v["reached_goal"],
        ours.step_index(),
        ours.leader_at_goal()
    );
    assert_eq!(
        finals.len(),
        ours.states().len(),
        "the numpy anchor's UAV count"
    );
    let max_position_diff = finals
        .iter()
        .zip(ours.states())
        .map(|(p, s)| {
            let (x, y) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            (x - s.p.x).hypot(y - s.p.y)
        })
        .fold(0.0, f64::max);
    assert!(
        max_position_diff <= TOLERANCE,
        "the numpy anchor's final positions differ from ours by {max_position_diff} m"
    );
    Checked {
        steps,
        numpy_version: v["numpy"].as_str().unwrap_or("?").to_owned(),
        max_position_diff,
    }
}

/// A venv with numpy under the bench's target directory, created on first use and reused (the
/// integration test `numpy_anchor` shares it). `Err` only where python3 or the registry is
/// missing; any other pip failure panics.
fn venv(base: &Path) -> Result<PathBuf, String> {
    venv::create(base, "numpy", &["numpy"]).map_err(|e| e.to_string())
}

/// Per-iteration times of one criterion benchmark, recorded by its `iter_custom` routine.
#[derive(Default)]
pub struct Samples(Vec<Duration>);

impl Samples {
    /// Passes `elapsed` through to criterion and keeps `elapsed / iters`.
    pub fn record(&mut self, iters: u64, elapsed: Duration) -> Duration {
        self.0.push(Duration::from_secs_f64(
            elapsed.as_secs_f64() / iters.max(1) as f64,
        ));
        elapsed
    }

    /// Median of the last `n` records: criterion calls the routine once per measurement sample
    /// after its warm-up calls, so these are the samples its own median is taken over.
    pub fn median(&self, n: usize) -> Option<Duration> {
        let mut last: Vec<Duration> = self.0[self.0.len().saturating_sub(n)..].to_vec();
        if last.is_empty() {
            return None;
        }
        last.sort();
        let m = last.len() / 2;
        Some(if last.len() % 2 == 1 {
            last[m]
        } else {
            (last[m - 1] + last[m]) / 2
        })
    }
}

/// `d` with three significant digits in a fitting unit.
pub fn human(d: Duration) -> String {
    let s = d.as_secs_f64();
    let (v, unit) = if s >= 1.0 {
        (s, "s")
    } else if s >= 1e-3 {
        (s * 1e3, "ms")
    } else {
        (s * 1e6, "us")
    };
    let digits = if v >= 100.0 {
        0
    } else if v >= 10.0 {
        1
    } else {
        2
    };
    format!("{v:.digits$} {unit}")
}
