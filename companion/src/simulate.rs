//! `companion simulate`: one offline run written to a run directory.

use crate::metrics::{RunEnd, Summary};
use crate::output::RunWriter;
use crate::sim::Simulation;
use anyhow::{Context, Result};
use proto::Scenario;
use std::path::Path;

/// Runs `scenario` with `seed` and writes its run directory. `wall_time_s` is measured by the
/// caller, who owns the clock.
pub fn simulate_to_dir(
    scenario: &Scenario,
    seed: u64,
    out: &Path,
    clock: impl Fn() -> f64,
) -> Result<Summary> {
    let started = clock();
    let mut sim = Simulation::new(scenario, seed)?;
    let mut writer = RunWriter::create(
        out,
        &scenario.params,
        &scenario.world,
        scenario.goal,
        scenario.run.start_window_s,
    )?;
    write_scenario_copy(scenario, out)?;
    let mut failure = None;
    let outcome = sim.run(|s| {
        if failure.is_none()
            && let Err(e) = writer.record(s.step_index(), s.time(), s.states(), s.commands())
        {
            failure = Some(e);
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    writer.finish(&RunEnd {
        scenario: &scenario.name,
        seed,
        n: scenario.n,
        reached_goal: outcome.reached_goal,
        steps: outcome.steps,
        sim_time_s: outcome.steps as f64 * scenario.run.dt,
        wall_time_s: clock() - started,
    })
}

/// Leaves the scenario beside the run's data, so `report` can draw the map, r_a and d from
/// the run directory alone.
pub fn write_scenario_copy(scenario: &Scenario, out: &Path) -> Result<()> {
    let path = out.join(crate::report::SCENARIO_TOML);
    let text = toml::to_string(&scenario.file).context("cannot serialise the scenario")?;
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}
