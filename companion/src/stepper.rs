//! One formation control period, shared by the offline simulator and the flight core, so that
//! `simulate` and `fly` end at the same goal check and step limit and update the UAVs in the
//! same order (the profile's synchronous or sequential update).

use proto::controller::{Command, Controller, UavState};
use proto::params::UpdateOrder;
use proto::scenario::Scenario;
use proto::vshape::leader_index;
use proto::{Vec2, World};

/// Why a run stops stepping.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepEnd {
    /// The leader is within the goal tolerance.
    Reached,
    /// `run.max_steps` periods flown.
    StepLimit,
}

/// The behaviour stack with the run's goal, limits and update order.
pub struct Stepper {
    controller: Controller,
    world: World,
    goal: Vec2,
    tolerance: f64,
    max_steps: u64,
    dt: f64,
    order: UpdateOrder,
    step: u64,
}

impl Stepper {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            controller: Controller::new(scenario.params),
            world: scenario.world.clone(),
            goal: scenario.goal,
            tolerance: scenario.run.goal_tolerance,
            max_steps: scenario.run.max_steps,
            dt: scenario.run.dt,
            order: scenario.params.profile.update,
            step: 0,
        }
    }

    /// Periods stepped so far.
    pub fn step_index(&self) -> u64 {
        self.step
    }

    pub fn goal(&self) -> Vec2 {
        self.goal
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// The world the behaviour stack sees (a flight adds the vehicles it lost as obstacles).
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    pub fn leader_at_goal(&self, states: &[UavState]) -> bool {
        !states.is_empty()
            && (states[leader_index(states.len())].p - self.goal).norm() <= self.tolerance
    }

    /// One control period: first the goal check, then the step limit, then a command for every
    /// UAV, each state advanced by eq. 1 (`p += u dt`, heading along `u`). In the sequential
    /// update UAV `i` sees the advanced states of UAVs `0..i`. For the offline simulator the
    /// advanced states are the next sample; for a flight they predict where each vehicle will
    /// be one period on, and carry the applied velocity and heading into the next step.
    pub fn step(
        &mut self,
        states: &mut [UavState],
        commands: &mut Vec<Command>,
    ) -> Result<(), StepEnd> {
        if self.leader_at_goal(states) {
            return Err(StepEnd::Reached);
        }
        if self.step >= self.max_steps {
            return Err(StepEnd::StepLimit);
        }
        match self.order {
            UpdateOrder::Synchronous => {
                self.controller
                    .commands(states, &self.world, self.goal, commands);
                for (s, c) in states.iter_mut().zip(commands.iter()) {
                    s.advance(c.u, self.dt);
                }
            }
            UpdateOrder::Sequential => {
                commands.clear();
                for i in 0..states.len() {
                    let c = self.controller.command(i, states, &self.world, self.goal);
                    states[i].advance(c.u, self.dt);
                    commands.push(c);
                }
            }
        }
        self.step += 1;
        Ok(())
    }
}
