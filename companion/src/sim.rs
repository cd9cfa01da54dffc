//! The offline simulator: eq. 1 integrated at dt with the behaviour stack in the loop.
//! Pure: no IO and no clock, so a run is a function of the scenario and the seed.

use crate::stepper::Stepper;
use proto::controller::{Command, UavState};
use proto::scenario::Scenario;
use proto::start::StartError;

/// A running offline simulation.
pub struct Simulation {
    stepper: Stepper,
    dt: f64,
    states: Vec<UavState>,
    commands: Vec<Command>,
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Outcome {
    pub reached_goal: bool,
    pub steps: u64,
}

impl Simulation {
    pub fn new(scenario: &Scenario, seed: u64) -> Result<Self, StartError> {
        let states = scenario
            .start_positions(seed)?
            .into_iter()
            .map(UavState::at)
            .collect();
        Ok(Self {
            stepper: Stepper::new(scenario),
            dt: scenario.run.dt,
            states,
            commands: Vec::new(),
        })
    }

    pub fn states(&self) -> &[UavState] {
        &self.states
    }

    /// The commands applied in the last step (empty before the first).
    pub fn commands(&self) -> &[Command] {
        &self.commands
    }

    pub fn step_index(&self) -> u64 {
        self.stepper.step_index()
    }

    pub fn time(&self) -> f64 {
        self.step_index() as f64 * self.dt
    }

    pub fn leader_at_goal(&self) -> bool {
        self.stepper.leader_at_goal(&self.states)
    }

    /// Runs until the leader is within the goal tolerance or `max_steps`, calling `observe`
    /// on the start and after every step.
    pub fn run(&mut self, mut observe: impl FnMut(&Simulation)) -> Outcome {
        observe(self);
        while self
            .stepper
            .step(&mut self.states, &mut self.commands)
            .is_ok()
        {
            observe(self);
        }
        Outcome {
            reached_goal: self.leader_at_goal(),
            steps: self.step_index(),
        }
    }
}
