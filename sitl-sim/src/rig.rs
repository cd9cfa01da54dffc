//! The in-process rig: simulated vehicles for a scenario, as a client program starts them.
//!
//! A companion (or a test) that wants vehicles on loopback without a second process asks for
//! them here with a few options; the rig places them at the scenario's start positions, with
//! its obstacles and r_a, and says where each one listens. The same options also describe a
//! fleet for runs in memory, without sockets ([`fleet_config`]).
//!
//! ```no_run
//! # async fn demo(scenario: proto::Scenario) -> Result<(), sitl_sim::SimError> {
//! use sitl_sim::rig::{Rig, RigOptions};
//! use proto::autopilot::Flavour;
//! let mut o = RigOptions::new(Flavour::Px4);
//! o.lockstep = true;
//! let rig = Rig::start(&scenario, 1, &o).await?;
//! for v in rig.vehicles() {
//!     println!("system {} at {} (origin {:?})", v.system_id, v.address, v.origin);
//! }
//! let clock = rig.clock(); // sim time, for the client's own timeouts
//! let turns = rig.turns(); // lock-step: the client takes turns with the simulation
//! let summary = rig.stop().await; // collisions and counters
//! # Ok(()) }
//! ```

use crate::driver::{Sim, SimConfig, SimError, SimHandle, StreamPhases, TimeMode};
use crate::faults::FaultSpec;
use crate::fleet::{FleetConfig, Summary};
use crate::vehicle::ModelParams;
use proto::autopilot::Flavour;
use proto::clock::SharedClock;
use proto::{Scenario, Vec2};
use std::net::SocketAddr;
use std::time::Duration;

/// What the simulated vehicles are like.
#[derive(Clone, Debug, PartialEq)]
pub struct RigOptions {
    pub flavour: Flavour,
    /// Exact lock-step: the client takes turns with the simulation ([`Rig::turns`]), so
    /// the run is deterministic per seed under any fault.
    pub lockstep: bool,
    /// Sim seconds per wall second when not in lock-step.
    pub speedup: f64,
    /// The paper's ideal single integrator (no velocity lag, no acceleration limit).
    pub ideal: bool,
    pub faults: FaultSpec,
    /// Vehicles (by index) that die at a sim time: all their traffic stops.
    pub kill: Vec<(usize, Duration)>,
    /// Time from boot until arming is allowed; the flavour's default when `None`.
    pub boot_delay: Option<Duration>,
    /// The vehicles behind shared ports, told apart by system id (as behind a router): one
    /// port per network of `proto::autopilot::NETWORK_SIZE`.
    pub shared_port: bool,
    /// MAVLink 2 signing key of every vehicle.
    pub signing_key: Option<proto::signing::Key>,
}

impl RigOptions {
    pub fn new(flavour: Flavour) -> Self {
        Self {
            flavour,
            lockstep: false,
            speedup: 1.0,
            ideal: false,
            faults: FaultSpec::default(),
            kill: Vec::new(),
            boot_delay: None,
            shared_port: false,
            signing_key: None,
        }
    }

    /// The simulator settings for `scenario` with these options, on ephemeral loopback ports.
    pub fn sim_config(&self, scenario: &Scenario, seed: u64) -> Result<SimConfig, SimError> {
        let origins = scenario
            .start_positions(seed)
            .map_err(|e| SimError::Config(e.to_string()))?;
        let mut cfg = SimConfig::loopback(self.flavour, scenario.n);
        cfg.origins = origins;
        cfg.world = scenario.world.clone();
        cfg.r_a = scenario.params.r_a;
        cfg.seed = seed;
        cfg.faults = self.faults.clone();
        // Deaths are faults in sim time, so a lock-stepped run stays deterministic.
        cfg.vehicle_faults = self
            .kill
            .iter()
            .map(|&(i, at)| {
                let mut f = self.faults.clone();
                f.die_at = Some(at);
                (i, f)
            })
            .collect();
        cfg.boot_delay = self.boot_delay;
        cfg.signing_key = self.signing_key.clone();
        if self.shared_port {
            cfg.shared_port = Some(0);
        }
        if self.ideal {
            cfg.model = ModelParams::ideal(scenario.params.v_max);
        }
        cfg.time = if self.lockstep {
            TimeMode::Turns
        } else {
            TimeMode::RealTime {
                speedup: self.speedup,
            }
        };
        Ok(cfg)
    }
}

/// The pure fleet of `scenario` under `options`, for runs in memory; checked as `Rig::start`
/// checks it. A run in memory steps the fleet in virtual time from one deadline to the next,
/// as lock-step does, so its vehicles share one stream grid ([`StreamPhases::Aligned`]).
pub fn fleet_config(
    scenario: &Scenario,
    seed: u64,
    options: &RigOptions,
    epoch_us: u64,
) -> Result<FleetConfig, SimError> {
    let mut cfg = options.sim_config(scenario, seed)?;
    cfg.stream_phases = StreamPhases::Aligned;
    cfg.check()?;
    Ok(cfg.fleet_config(epoch_us))
}

/// One simulated vehicle of a running rig.
#[derive(Clone, Debug, PartialEq)]
pub struct RigVehicle {
    pub system_id: u8,
    /// Its local NED origin (spawn point) in the formation frame.
    pub origin: Vec2,
    /// Where it listens (the shared port when there is one).
    pub address: SocketAddr,
}

/// Simulated vehicles running in-process on loopback.
pub struct Rig {
    handle: SimHandle,
    vehicles: Vec<RigVehicle>,
}

impl Rig {
    /// Binds the vehicles' sockets and starts the simulation on the current tokio runtime.
    pub async fn start(
        scenario: &Scenario,
        seed: u64,
        options: &RigOptions,
    ) -> Result<Self, SimError> {
        let cfg = options.sim_config(scenario, seed)?;
        let origins = cfg.origins.clone();
        let handle = Sim::spawn(cfg).await?;
        let vehicles = handle
            .ports()
            .vehicles
            .iter()
            .zip(origins)
            .map(|(v, origin)| RigVehicle {
                system_id: v.system_id,
                origin,
                address: v.local,
            })
            .collect();
        Ok(Self { handle, vehicles })
    }

    pub fn vehicles(&self) -> &[RigVehicle] {
        &self.vehicles
    }

    /// The simulation's clock, for a client whose timeouts must run on sim time.
    pub fn clock(&self) -> SharedClock {
        self.handle.clock()
    }

    /// With `lockstep`: the client's end of the turn-taking. A lock-stepped rig's clock
    /// moves only when the client hands it the turn, so the client must use it.
    pub fn turns(&self) -> Option<crate::turns::Turns> {
        self.handle.turns()
    }

    pub fn handle(&self) -> &SimHandle {
        &self.handle
    }

    /// Stops the simulation and returns its summary (collisions, counters).
    pub async fn stop(self) -> Summary {
        self.handle.stop().await
    }
}
