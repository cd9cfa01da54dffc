//! One formation control period, shared by the offline simulator and the flight core, so that
//! `simulate` and `fly` end at the same goal check and step limit and update the UAVs in the
//! same order (the profile's synchronous or sequential update).

use proto::controller::{Command, Controller, UavState};
use proto::params::UpdateOrder;
use proto::safety::{Safety, SafetyFilter};
use proto::scenario::Scenario;
use proto::vshape::leader_index;
use proto::{Sightings, Vec2, World};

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
    /// Each UAV's sightings of the polygons, kept between steps of the sequential update.
    sightings: Vec<Sightings>,
    step: u64,
    /// The step the current goal was set at.
    leg_start: u64,
    /// A lower speed limit for now (a soak's turn at an end of the course).
    speed_cap: Option<f64>,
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
            sightings: Vec::new(),
            step: 0,
            leg_start: 0,
            speed_cap: None,
        }
    }

    /// The stepper of a flight: the safety filter closes gaps no faster than the mission's
    /// time constant allows, as vehicles that lag their set-points need
    /// (`mission.safety_time_constant_s`).
    pub fn for_flight(scenario: &Scenario) -> Self {
        let mut st = Self::new(scenario);
        if let Some(safety) = &mut st.safety {
            safety.filter.tau = scenario.file.mission.safety_time_constant_s;
        }
        st
    }

    /// Periods stepped so far.
    pub fn step_index(&self) -> u64 {
        self.step
    }

    pub fn goal(&self) -> Vec2 {
        self.goal
    }

    /// Slows every command to `cap` (m/s) until it is lifted with `None`: uniform scaling keeps
    /// the behaviour stack's and the safety filter's directions, and vehicles that lag their
    /// references stay closer to them while the formation turns through itself.
    pub fn set_speed_cap(&mut self, cap: Option<f64>) {
        self.speed_cap = cap;
    }

    /// Turns the run toward another goal, with `run.max_steps` again to reach it: a soak's
    /// next leg.
    pub fn set_goal(&mut self, goal: Vec2) {
        self.goal = goal;
        self.leg_start = self.step;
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
        } else if self.step - self.leg_start >= self.max_steps {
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
                for (s, c) in states.iter_mut().zip(commands.iter_mut()) {
                    if let Some(cap) = self.speed_cap {
                        c.u = proto::geom::saturate(c.u, cap);
                    }
                    s.advance(c.u, self.dt);
                }
            }
            UpdateOrder::Sequential => {
                commands.clear();
                let leader = leader_index(states.len());
                let mut frame = self.controller.frame(states, self.goal);
                Sightings::one_each(&mut self.sightings, states.len());
                for i in 0..states.len() {
                    let mut c = self.controller.command_in(
                        i,
                        states,
                        &frame,
                        &self.world,
                        self.goal,
                        Some(&mut self.sightings[i]),
                    );
                    if let Some(safety) = &mut self.safety {
                        self.positions.clear();
                        self.positions.extend(states.iter().map(|s| s.p));
                        c.u = safety.apply_one(i, &self.positions, c.u, &self.world);
                    }
                    if let Some(cap) = self.speed_cap {
                        c.u = proto::geom::saturate(c.u, cap);
                    }
                    states[i].advance(c.u, self.dt);
                    commands.push(c);
                    // The frame is the leader's: it moves when the leader does.
                    if i == leader {
                        frame = self.controller.frame(states, self.goal);
                    }
                }
            }
        }
        self.step += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The soak course is flyable both ways: forward, a dwell at the goal, back to the start
    /// centre, six legs, every one reached, no pair inside r_a and no wall touched.
    #[test]
    fn the_soak_course_flies_back_and_forth() {
        let sc = Scenario::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/soak.toml"
        )))
        .unwrap();
        let mut st = Stepper::new(&sc);
        let mut states: Vec<UavState> = sc
            .start_positions(1)
            .unwrap()
            .into_iter()
            .map(UavState::at)
            .collect();
        let mut cmds = Vec::new();
        let (mut min_pair, mut min_clear) = (f64::INFINITY, f64::INFINITY);
        for leg in 0..6 {
            st.set_goal(if leg % 2 == 0 {
                sc.goal
            } else {
                sc.start_center
            });
            let mut k = 0;
            while st.step(&mut states, &mut cmds).is_ok() {
                k += 1;
                if leg == 0 && k < 200 {
                    continue; // the start spread is tighter than r_a
                }
                for i in 0..states.len() {
                    min_clear = min_clear.min(sc.world.clearance(states[i].p));
                    for j in 0..i {
                        min_pair = min_pair.min((states[i].p - states[j].p).norm());
                    }
                }
            }
            assert!(
                st.leader_at_goal(&states),
                "leg {leg} not reached in {k} steps"
            );
            for _ in 0..250 {
                st.advance(&mut states, &mut cmds);
            }
        }
        assert!(min_pair > sc.params.r_a, "closest pair {min_pair}");
        assert!(min_clear > 0.0, "least clearance {min_clear}");
    }
}
