//! Response figures and model fits for the CSVs that the `identify` example records (see
//! docs/identification.md).
//!
//! ```text
//! # figures, grid-search fits and residuals for every flavour found in the directory (markdown):
//! cargo run -p integration-tests --release --example fit_response -- [--dir docs/identification]
//! # one candidate model simulated on the given CSVs: RMS velocity error per file
//! cargo run -p integration-tests --release --example fit_response -- \
//!     --eval delay=0.1,kv=2,a_max=3 docs/identification/px4-a1.csv ...
//! # measured and simulated velocity and position at every sample of one CSV (CSV out)
//! cargo run -p integration-tests --release --example fit_response -- \
//!     --trace delay=0.1,kv=2,a_max=3 docs/identification/px4-d1.csv
//! ```
//!
//! The model (horizontal axes; a simulator can reproduce it step by step):
//!
//! 1. the set-point in force is the latest one sent at least `delay` seconds ago;
//! 2. the commanded velocity is its velocity, plus `kpos * (p_sp - p)` when it carries a
//!    position (norm limited to `v_max`);
//! 3. optionally (`shape_a`, `shape_j` finite) a jerk-limited kinematic shaper, ArduPilot's
//!    `shape_vel_accel_xy`, turns it into a reference `(p_r, v_r, a_r)`: a
//!    square-root controller of gain `shape_j / shape_a` on the velocity error, acceleration
//!    limited to `shape_a`, its rate of change to `shape_j`. Position targets are then shaped as
//!    in `shape_pos_vel_accel_xy` (4.5): `p` in step 2 is `p_r` and the
//!    correction goes through a square-root controller of gain `kpos`, limited to `shape_a / 2`.
//!    Without a shaper `v_r` is the command and `a_r` zero;
//! 4. a velocity loop asks for `a_r + kv * e + ki * integral(e)`, limited to `a_max`, with
//!    `e = v_r + kt * (p_r - p) - v` (`kt` only with a shaper), which the vehicle
//!    produces after a first-order lag `tau`;
//! 5. the vehicle accelerates by that minus a linear drag `drag * v`.
//!
//! Steps 2 to 5 are the bundled simulator's horizontal response, run here through its own code
//! (`sitl_sim::vehicle::response`, where `shape_a`, `shape_j` and `tau` are called
//! `shape_accel`, `shape_jerk` and `lag`), so that a fitted model is what the simulator flies.
//! Its generic first-order model (`ModelParams::default`) is the special case
//! `kv = 1/0.5, a_max = 3`, everything else zero or off, `kpos = 1`.

mod data;
mod fit;
mod metrics;
mod model;
mod report;
mod simulate;
mod tables;
mod view;

use data::{Run, load};
use model::Model;
use simulate::{rms, simulate};
use std::path::Path;
use view::View;

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("--eval") => eval(&args[1..]),
        Some("--trace") => trace(&args[1..]),
        Some("--dir") => match args.get(1) {
            Some(d) => report::report(Path::new(d)),
            None => Err("--dir needs a directory".into()),
        },
        None => report::report(&integration_tests::repo_path("docs/identification")),
        Some(a) => Err(format!("unknown argument {a}")),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fit_response: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// `--eval MODEL CSV...`: the model's RMS velocity error on each run and on all of them.
fn eval(args: &[String]) -> Result<(), String> {
    let m = Model::parse(args.first().ok_or("--eval needs a model")?)?;
    println!("model {}", m.describe());
    let runs: Vec<Run> = args[1..]
        .iter()
        .map(|p| load(Path::new(p)))
        .collect::<Result<_, _>>()?;
    for r in &runs {
        println!(
            "{}: RMS horizontal velocity error {:.3} m/s",
            r.name,
            rms(&m, &[r])
        );
    }
    let all: Vec<&Run> = runs.iter().collect();
    println!("all: {:.3} m/s", rms(&m, &all));
    Ok(())
}

/// `--trace MODEL CSV`: measured and simulated velocity and position, and the reference
/// position, at every sample (CSV).
fn trace(args: &[String]) -> Result<(), String> {
    let m = Model::parse(args.first().ok_or("--trace needs a model")?)?;
    let r = load(Path::new(args.get(1).ok_or("--trace needs a CSV")?))?;
    let tr = simulate(&m, &r);
    let w = View::measured(&r);
    println!("t,vx,vy,model_vx,model_vy,x,y,model_x,model_y,ref_x,ref_y");
    for (i, s) in r.samples.iter().enumerate() {
        let rf = w.p_ref(s.t).unwrap_or([f64::NAN; 2]);
        println!(
            "{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}",
            s.t,
            s.v[0],
            s.v[1],
            tr.v[i][0],
            tr.v[i][1],
            s.p[0],
            s.p[1],
            tr.p[i][0],
            tr.p[i][1],
            rf[0],
            rf[1]
        );
    }
    Ok(())
}
