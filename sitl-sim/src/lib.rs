//! Simulated PX4 and ArduPilot autopilots speaking MAVLink 2 over UDP.
//!
//! Layers, from pure to IO:
//! - [`vehicle`]: one autopilot as a pure state machine (message or tick + `now` in,
//!   messages + next deadline out). No clock, no socket.
//! - [`faults`]: seeded link faults in sim time, pure.
//! - [`fleet`]: all vehicles, their links, collision detection and the lock-step gate, pure.
//! - [`driver`]: the thin tokio layer: UDP sockets, the clock (real, sped up or lock-step).
//! - [`rig`]: vehicles for a scenario, started in-process for a client program, which can
//!   take [`turns`] with the simulation for exact lock-step.
//!
//! [`Sim::spawn`] starts everything in-process; see `docs/sitl.md`.

mod config;
pub mod driver;
pub mod faults;
pub mod fleet;
pub mod monitor;
pub mod rig;
pub mod turns;
mod unknown;
pub mod vehicle;
pub mod wire;

pub use driver::{
    PortMap, Sim, SimConfig, SimError, SimHandle, StreamPhases, TimeMode, VehiclePorts,
};
pub use faults::FaultSpec;
pub use fleet::{CollisionEvent, CollisionKind, Summary};
pub use vehicle::{GeoPoint, ModelParams, Response, Stream, Vehicle, VehicleConfig};
