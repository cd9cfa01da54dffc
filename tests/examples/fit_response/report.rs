//! The report over a directory of CSVs: per flavour, the telemetry, the fits, the models'
//! residuals and the figure tables.

use crate::data::{Run, experiment_files, load};
use crate::fit::{families, fit, kpos_grid};
use crate::model::Model;
use crate::simulate::rms;
use crate::tables::figures;
use std::collections::BTreeMap;
use std::path::Path;

/// The experiments with velocity set-points, on which the response is fitted.
const VEL_EXPS: [&str; 4] = ["a1", "a2", "b", "c"];
/// The experiments with position (+ velocity) set-points, on which the position gains are.
const POS_EXPS: [&str; 3] = ["d1", "d2", "e"];

/// A model and the name the tables give it.
type Named = (String, Model);

pub fn report(dir: &Path) -> Result<(), String> {
    let mut by_flavour: BTreeMap<String, Vec<Run>> = BTreeMap::new();
    for p in experiment_files(dir)? {
        let r = load(&p)?;
        by_flavour.entry(r.flavour.clone()).or_default().push(r);
    }
    for (flavour, runs) in &by_flavour {
        println!("# {flavour}\n");
        telemetry(runs);
        let get = |e: &str| runs.iter().find(|r| r.exp == e);
        let vel_runs: Vec<&Run> = VEL_EXPS.iter().filter_map(|e| get(e)).collect();
        let pos_runs: Vec<&Run> = POS_EXPS.iter().filter_map(|e| get(e)).collect();
        let models = fitted_models(&vel_runs, &pos_runs);
        residuals(runs, &models, &vel_runs, &pos_runs);

        // Figures: the measurement, the SITL's first-order model, the refitted first-order model and the
        // best model (lowest RMS) for velocity and for position set-points.
        let best = |runs: &[&Run], names: &[&str]| {
            models
                .iter()
                .filter(|(n, _)| names.contains(&n.as_str()))
                .min_by(|a, b| rms(&a.1, runs).total_cmp(&rms(&b.1, runs)))
                .cloned()
        };
        let pick = |extra: Option<Named>| {
            let mut v: Vec<Named> = models[..2].to_vec();
            v.extend(extra);
            v
        };
        let vel_models = pick(best(&vel_runs, &["PI-drag", "shaped"]));
        let pos_models = pick(best(
            &pos_runs,
            &[
                "PI-drag",
                "shaped",
                "PI-drag, ki refit on position set-points",
            ],
        ));
        figures(runs, &vel_models, &pos_models);
    }
    Ok(())
}

/// Rate and arrival latency of each run's telemetry.
fn telemetry(runs: &[Run]) {
    println!("Telemetry: ");
    for r in runs {
        let span = r.samples.last().unwrap().t - r.samples[0].t;
        println!(
            "- {}: {} samples, {:.1} Hz, mean arrival latency beyond the quickest {:.1} ms",
            r.name,
            r.samples.len(),
            (r.samples.len() - 1) as f64 / span,
            r.latency_ms
        );
    }
    println!();
}

/// The SITL's first-order model, then each family fitted on the velocity experiments and its
/// position gains on the position ones.
fn fitted_models(vel_runs: &[&Run], pos_runs: &[&Run]) -> Vec<Named> {
    let mut models: Vec<Named> = vec![("sitl-sim now".into(), Model::sitl_first_order())];
    for fam in families() {
        let (m, _) = fit(fam.base, &fam.free, vel_runs);
        let (m, _) = fit(m, &fam.pos_free, pos_runs);
        models.push((fam.name.into(), m));
        if fam.name == "PI-drag" {
            // The integrator refitted with the position loop, for position set-points.
            let (mp, _) = fit(
                m,
                &[kpos_grid(), ("ki", vec![0.2, 0.4, 0.6, 0.8, 1.0, 1.5])],
                pos_runs,
            );
            models.push(("PI-drag, ki refit on position set-points".into(), mp));
        }
    }
    models
}

/// The models' parameters and RMS velocity errors, per group of experiments and per run.
fn residuals(runs: &[Run], models: &[Named], vel_runs: &[&Run], pos_runs: &[&Run]) {
    println!("## Fitted models (grid search)\n");
    println!(
        "| model | parameters | RMS vel. error, velocity exps (m/s) | RMS, pos+vel/pos exps (m/s) |"
    );
    println!("|---|---|---|---|");
    for (name, m) in models {
        println!(
            "| {name} | `{}` | {:.3} | {:.3} |",
            m.describe(),
            rms(m, vel_runs),
            rms(m, pos_runs)
        );
    }
    println!();
    print!("| model |");
    for r in runs {
        print!(" {} |", r.exp);
    }
    println!();
    print!("|---|");
    for _ in runs {
        print!("---|");
    }
    println!();
    for (name, m) in models {
        print!("| {name} |");
        for r in runs {
            print!(" {:.3} |", rms(m, &[r]));
        }
        println!();
    }
    println!();
}
