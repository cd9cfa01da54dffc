//! What the companion and the simulated autopilots share.
//!
//! Everything here is pure: no IO, no clock reads. Time, when it matters, comes in as an
//! argument, so the same code runs in real time, sped up, in lock-step and in tests.

pub mod autopilot;
pub mod behaviour;
pub mod clock;
pub mod controller;
pub mod endpoint;
pub mod flags;
pub mod frame;
pub mod geom;
pub mod grid;
pub mod link;
pub mod params;
pub mod safety;
pub mod scenario;
pub mod seq;
pub mod signing;
pub mod start;
pub mod timers;
pub mod vehicle_clock;
pub mod vshape;
pub mod wire;
pub mod world;

pub use controller::{Command, Controller, FormationFrame, Terms, UavState};
pub use geom::{Vec2, v2};
pub use params::{Gains, Params, Profile};
pub use scenario::{Scenario, ScenarioError};
pub use world::{Obstacle, Polygon, Sightings, World};
