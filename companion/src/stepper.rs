//! One formation control period, shared by the offline simulator and the flight core, so that
//! `simulate` and `fly` end at the same goal check and step limit and update the UAVs in the
//! same order (the profile's synchronous or sequential update).

use proto::controller::{Command, Controller, UavState};
use proto::params::UpdateOrder;
use proto::safety::{Safety, SafetyFilter};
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
    /// The scenario's obstacles.
    base: World,
    /// What the behaviour stack sees: the scenario's obstacles and the moving ones.
    world: World,
    goal: Vec2,
    tolerance: f64,
    max_steps: u64,
    dt: f64,
    order: UpdateOrder,
    safety: Option<Safety>,
    positions: Vec<Vec2>,
    speeds: Vec<Vec2>,
    step: u64,
}

impl Stepper {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            controller: Controller::new(scenario.params),
            base: scenario.world.clone(),
            world: scenario.world.clone(),
            goal: scenario.goal,
            tolerance: scenario.run.goal_tolerance,
            max_steps: scenario.run.max_steps,
            dt: scenario.run.dt,
            order: scenario.params.profile.update,
            safety: {
                let p = &scenario.params;
                p.profile.safety_filter.then(|| {
                    Safety::new(SafetyFilter {
                        r_safe: p.r_a + p.profile.safety_margin,
                        clearance: p.profile.safety_clearance,
                        tau: p.profile.safety_time_constant,
                        v_max: p.v_max,
                    })
                })
            },
            positions: Vec::new(),
            speeds: Vec::new(),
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

    /// Adds circles of `radius` at `centers` to the scenario's obstacles for the next steps
    /// (a flight's lost vehicles, which may still be in the air or falling); replaces the
    /// previous set.
    pub fn set_moving_obstacles(&mut self, centers: &[Vec2], radius: f64) {
        if centers.is_empty() && self.world.obstacles.len() == self.base.obstacles.len() {
            return;
        }
        self.world.obstacles.truncate(self.base.obstacles.len());
        self.world.obstacles.extend(
            centers
                .iter()
                .map(|&center| proto::Obstacle::Circle { center, radius }),
        );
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
        if let Some(end) = self.end(states) {
            return Err(end);
        }
        self.advance(states, commands);
        Ok(())
    }

    /// Whether a run with these states is over: the goal check, then the step limit.
    pub fn end(&self, states: &[UavState]) -> Option<StepEnd> {
        if self.leader_at_goal(states) {
            Some(StepEnd::Reached)
        } else if self.step >= self.max_steps {
            Some(StepEnd::StepLimit)
        } else {
            None
        }
    }

    /// The commands and eq. 1 of [`Stepper::step`], without its end checks: for a flight whose
    /// goal check looks at the measured formation while the stack runs on a reference one.
    pub fn advance(&mut self, states: &mut [UavState], commands: &mut Vec<Command>) {
        match self.order {
            UpdateOrder::Synchronous => {
                self.controller
                    .commands(states, &self.world, self.goal, commands);
                if let Some(safety) = &mut self.safety {
                    self.positions.clear();
                    self.positions.extend(states.iter().map(|s| s.p));
                    self.speeds.clear();
                    self.speeds.extend(commands.iter().map(|c| c.u));
                    safety.apply(&self.positions, &mut self.speeds, &self.world);
                    for (c, &u) in commands.iter_mut().zip(&self.speeds) {
                        c.u = u;
                    }
                }
                for (s, c) in states.iter_mut().zip(commands.iter()) {
                    s.advance(c.u, self.dt);
                }
            }
            UpdateOrder::Sequential => {
                commands.clear();
                for i in 0..states.len() {
                    let mut c = self.controller.command(i, states, &self.world, self.goal);
                    if let Some(safety) = &self.safety {
                        self.positions.clear();
                        self.positions.extend(states.iter().map(|s| s.p));
                        c.u = safety.apply_one(i, &self.positions, c.u, &self.world);
                    }
                    states[i].advance(c.u, self.dt);
                    commands.push(c);
                }
            }
        }
        self.step += 1;
    }
}
