//! The figure tables of one flavour (markdown): the measurement next to each model.

use crate::data::Run;
use crate::metrics::{pos_step_fig, reversal_fig, sine_fig, step_fig};
use crate::model::Model;
use crate::view::View;

/// `digits` decimals, or `n/a`.
fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("n/a".into(), |v| format!("{v:.digits$}"))
}

/// Velocity steps, reversals, the lateral sine, pos+vel tracking and position steps, each for
/// the measurement and the models of its kind of set-point.
pub fn figures(runs: &[Run], vel_models: &[(String, Model)], pos_models: &[(String, Model)]) {
    let get = |e: &str| runs.iter().find(|r| r.exp == e);
    fn views<'r>(r: &'r Run, models: &[(String, Model)]) -> Vec<(String, View<'r>)> {
        let mut v = vec![("measured".to_owned(), View::measured(r))];
        for (n, m) in models {
            v.push((n.clone(), View::model(r, m)));
        }
        v
    }
    println!("## Velocity steps (a)\n");
    println!(
        "| step | source | t10 (s) | t90 (s) | rise 10-90 (s) | overshoot (%) | v(end of hold)/v_sp | peak acc (m/s²) | stop to 10 % (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for e in ["a1", "a2"] {
        let Some(r) = get(e) else { continue };
        for (n, w) in views(r, vel_models) {
            if let Some(f) = step_fig(&w) {
                let rise = match (f.t10, f.t90) {
                    (Some(a), Some(b)) => Some(b - a),
                    _ => None,
                };
                println!(
                    "| 0 -> {} m/s | {n} | {} | {} | {} | {:.1} | {:.3} | {:.2} | {} |",
                    f.amp,
                    opt(f.t10, 2),
                    opt(f.t90, 2),
                    opt(rise, 2),
                    f.overshoot,
                    f.end_ratio,
                    f.peak_acc,
                    opt(f.stop90, 2)
                );
            }
        }
    }
    println!();
    println!("## Velocity reversal +2 -> -2 m/s east (b) and as a moving pos+vel reference (d2)\n");
    println!(
        "| experiment | source | v before (m/s) | to cross 0 (s) | to -1.8 (s) | min v (m/s) | peak acc (m/s²) | v at end (m/s) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for e in ["b", "d2"] {
        let Some(r) = get(e) else { continue };
        let models = if e == "b" { vel_models } else { pos_models };
        for (n, w) in views(r, models) {
            if let Some(f) = reversal_fig(&w) {
                println!(
                    "| {e} | {n} | {:.2} | {} | {} | {:.2} | {:.2} | {:.2} |",
                    f.before,
                    opt(f.cross, 2),
                    opt(f.to_m18, 2),
                    f.min,
                    f.peak_acc,
                    f.end
                );
            }
        }
    }
    println!();
    if let Some(r) = get("c") {
        println!("## Lateral sine, 1 m/s amplitude, while cruising 1 m/s north (c)\n");
        println!(
            "| source | gain 4 s | lag 4 s (deg / ms) | gain 2 s | lag 2 s (deg / ms) | gain 1 s | lag 1 s (deg / ms) |"
        );
        println!("|---|---|---|---|---|---|---|");
        for (n, w) in views(r, vel_models) {
            print!("| {n} |");
            for (seg, period) in [("sine4", 4.0), ("sine2", 2.0), ("sine1", 1.0)] {
                match sine_fig(&w, seg, period) {
                    Some((g, lag)) => print!(
                        " {g:.2} | {lag:.0} / {:.0} |",
                        lag / 360.0 * period * 1000.0
                    ),
                    None => print!(" n/a | n/a |"),
                }
            }
            println!();
        }
        println!();
    }
    println!("## Position + velocity set-points: tracking error |p - p_ref| (m)\n");
    println!("| window | source | mean | p95 | max |");
    println!("|---|---|---|---|---|");
    let windows: [(&str, &str, f64, f64); 5] = [
        (
            "d1",
            "steady cruise 1.5 m/s (6-12 s after the reference starts)",
            8.0,
            14.0,
        ),
        ("d1", "after the 0.5 m lateral step (6 s)", 14.0, 20.0),
        ("d1", "after the stop (7 s)", 20.0, 27.0),
        ("d2", "reversal, +2 m/s phase (4 s)", 2.0, 6.0),
        ("d2", "reversal, -2 m/s phase and stop (10 s)", 6.0, 16.0),
    ];
    for (e, label, a, b) in windows {
        let Some(r) = get(e) else { continue };
        for (n, w) in views(r, pos_models) {
            let t0 = w.seg_start("hover").unwrap_or(0.0);
            let s = w.tracking(t0 + a, t0 + b);
            println!(
                "| {e}: {label} | {n} | {:.3} | {:.3} | {:.3} |",
                s.mean, s.p95, s.max
            );
        }
    }
    if let Some(r) = get("d1") {
        println!();
        for (n, w) in views(r, pos_models) {
            let t0 = w.seg_start("hover").unwrap_or(0.0);
            println!(
                "- d1 {n}: mean along-track offset in steady cruise {:.3} m (negative: behind the reference)",
                w.mean_offset(t0 + 8.0, t0 + 14.0, 0)
            );
        }
    }
    println!();
    if let Some(r) = get("e") {
        println!("## Position-only steps of 1 m (e)\n");
        println!(
            "| step | source | distance (m) | t10 (s) | t90 (s) | overshoot (%) | settle within 0.1 m (s) |"
        );
        println!("|---|---|---|---|---|---|---|");
        for seg in ["north", "east", "back"] {
            for (n, w) in views(r, pos_models) {
                if let Some(f) = pos_step_fig(&w, seg) {
                    println!(
                        "| {seg} | {n} | {:.2} | {} | {} | {:.1} | {} |",
                        f.dist,
                        opt(f.t10, 2),
                        opt(f.t90, 2),
                        f.overshoot,
                        opt(f.settle, 2)
                    );
                }
            }
        }
        println!();
    }
}
