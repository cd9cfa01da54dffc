//! The offline simulator: eq. 1 integrated at dt with the behaviour stack in the loop.
//! Pure: no IO and no clock, so a run is a function of the scenario and the seed.

use proto::controller::{Command, Controller, UavState};
use proto::params::UpdateOrder;
use proto::scenario::Scenario;
use proto::start::StartError;

/// A running offline simulation.
pub struct Simulation<'a> {
    scenario: &'a Scenario,
    controller: Controller,
    states: Vec<UavState>,
    commands: Vec<Command>,
    step: u64,
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Outcome {
    pub reached_goal: bool,
    pub steps: u64,
}

impl<'a> Simulation<'a> {
    pub fn new(scenario: &'a Scenario, seed: u64) -> Result<Self, StartError> {
        let states = scenario
            .start_positions(seed)?
            .into_iter()
            .map(UavState::at)
            .collect();
        Ok(Self {
            scenario,
            controller: Controller::new(scenario.params),
            states,
            commands: Vec::new(),
            step: 0,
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
        self.step
    }

    pub fn time(&self) -> f64 {
        self.step as f64 * self.scenario.run.dt
    }

    pub fn leader_at_goal(&self) -> bool {
        let l = proto::vshape::leader_index(self.states.len());
        (self.states[l].p - self.scenario.goal).norm() <= self.scenario.run.goal_tolerance
    }

    /// One control period for every UAV.
    pub fn step(&mut self) {
        let sc = self.scenario;
        let dt = sc.run.dt;
        match sc.params.profile.update {
            UpdateOrder::Synchronous => {
                self.controller
                    .commands(&self.states, &sc.world, sc.goal, &mut self.commands);
                for (s, c) in self.states.iter_mut().zip(&self.commands) {
                    s.advance(c.u, dt);
                }
            }
            UpdateOrder::Sequential => {
                self.commands.clear();
                for i in 0..self.states.len() {
                    let c = self.controller.command(i, &self.states, &sc.world, sc.goal);
                    self.states[i].advance(c.u, dt);
                    self.commands.push(c);
                }
            }
        }
        self.step += 1;
    }

    /// Runs until the leader is within the goal tolerance or `max_steps`, calling `observe`
    /// on the start and after every step.
    pub fn run(&mut self, mut observe: impl FnMut(&Simulation)) -> Outcome {
        observe(self);
        while !self.leader_at_goal() && self.step < self.scenario.run.max_steps {
            self.step();
            observe(self);
        }
        Outcome {
            reached_goal: self.leader_at_goal(),
            steps: self.step,
        }
    }
}
