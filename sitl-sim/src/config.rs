//! What a simulation run is: vehicles, world, ports, time mode and faults, checked before
//! anything binds; and the port map it ends up with.

use crate::faults::FaultSpec;
use crate::fleet::FleetConfig;
use crate::vehicle::{GeoPoint, ModelParams, VehicleConfig};
use proto::autopilot::{Flavour, NETWORK_SIZE, system_id};
use proto::{Scenario, Vec2, World, v2};
use std::fmt;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::time::Duration;

/// Most vehicles one simulation runs (the scenario's bound on n).
pub const MAX_VEHICLES: usize = 5000;

/// How sim time relates to wall time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeMode {
    /// Sim time = `speedup` x wall time (1.0 is real time). Every rate and timeout of the
    /// vehicles runs on sim time.
    RealTime { speedup: f64 },
    /// The clock advances only when no controlled vehicle waits for an answer to its
    /// telemetry; `timeout` (wall) releases a wait; `pace` caps the speed (x real time).
    Lockstep {
        timeout: Duration,
        pace: Option<f64>,
    },
    /// Exact lock-step with one in-process client that takes turns with the simulation
    /// ([`crate::turns`]): deterministic under any fault, no wall-clock wait.
    Turns,
}

/// Where each vehicle's stream schedule sits in time ([`VehicleConfig::stream_phase`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum StreamPhases {
    /// In real time, each vehicle's schedule is shifted by its own phase, drawn from the
    /// seed: as independent autopilots, which booted at unrelated instants and send on their
    /// own schedules. The lock-step modes keep one grid whatever this says, so that a
    /// period's telemetry of the whole fleet comes at one instant (one turn, one gate).
    #[default]
    Independent,
    /// Every vehicle on one grid from sim time zero, in real time too: a period's telemetry
    /// of the whole fleet comes as one burst (the worst case for a client's intake).
    Aligned,
}

/// The widest phase drawn: over a second, a vehicle's phase is spread evenly within every
/// stream interval up to a second.
const PHASE_SPAN_US: u64 = 1_000_000;

/// Where the vehicles send before anyone has talked to them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RemotePlan {
    pub host: IpAddr,
    pub base: u16,
    pub stride: u16,
    /// PX4 sends instances from 10 on all to 14549.
    pub cap: Option<u16>,
}

/// Everything a simulation run needs. Start from [`SimConfig::new`] (the autopilot's own
/// SITL port convention) or [`SimConfig::loopback`] (ephemeral ports, for tests and for
/// running in-process), then change fields.
#[derive(Clone, Debug)]
pub struct SimConfig {
    pub flavour: Flavour,
    /// One local origin (spawn point) per vehicle, in the formation frame; `len()` is N.
    pub origins: Vec<Vec2>,
    pub world: World,
    /// Two vehicles closer than this collide (m).
    pub r_a: f64,
    /// Geographic position of the formation frame's origin; each vehicle's home is offset
    /// from it by its spawn point.
    pub home: GeoPoint,
    pub model: ModelParams,
    /// `None`: the flavour's default (PX4 3.5 s, ArduPilot 5 s).
    pub boot_delay: Option<Duration>,
    pub physics_dt: Duration,
    pub bind_host: IpAddr,
    /// First vehicle's port (vehicle i binds `bind_base + i * port_stride`); `None` binds
    /// ephemeral ports.
    pub bind_base: Option<u16>,
    pub port_stride: u16,
    pub remote: Option<RemotePlan>,
    /// Put the vehicles behind shared ports, told apart by system id: network k of
    /// [`NETWORK_SIZE`] vehicles listens on this port + k (0: ephemeral ports).
    pub shared_port: Option<u16>,
    pub time: TimeMode,
    pub stream_phases: StreamPhases,
    /// Faults for all links, then per-vehicle overrides.
    pub faults: FaultSpec,
    pub vehicle_faults: Vec<(usize, FaultSpec)>,
    pub seed: u64,
    /// Stop by itself at this sim time.
    pub stop_at: Option<Duration>,
    /// MAVLink 2 signing key of every vehicle: they sign what they send and act only on
    /// correctly signed, fresh frames.
    pub signing_key: Option<proto::signing::Key>,
}

impl SimConfig {
    /// N vehicles 2 m apart along the east axis, on the autopilot's SITL ports: PX4 binds
    /// 14580+i and sends to 14540+i (14549 from instance 10 on); ArduPilot sends to
    /// 14550+10i from an ephemeral port.
    pub fn new(flavour: Flavour, n: usize) -> Self {
        let (bind_base, port_stride, remote) = match flavour {
            Flavour::Px4 => (
                Some(14580),
                1,
                Some(RemotePlan {
                    host: IpAddr::V4(Ipv4Addr::LOCALHOST),
                    base: 14540,
                    stride: 1,
                    cap: Some(14549),
                }),
            ),
            Flavour::ArduPilot => (
                None,
                10,
                Some(RemotePlan {
                    host: IpAddr::V4(Ipv4Addr::LOCALHOST),
                    base: 14550,
                    stride: 10,
                    cap: None,
                }),
            ),
        };
        Self {
            flavour,
            origins: (0..n).map(|i| v2(0.0, 2.0 * i as f64)).collect(),
            world: World::new(vec![]),
            r_a: 0.3,
            home: match flavour {
                Flavour::Px4 => GeoPoint::PX4_DEFAULT,
                Flavour::ArduPilot => GeoPoint::ARDUPILOT_DEFAULT,
            },
            model: ModelParams::of(flavour),
            boot_delay: None,
            physics_dt: Duration::from_micros(2500),
            bind_host: IpAddr::V4(Ipv4Addr::LOCALHOST),
            bind_base,
            port_stride,
            remote,
            shared_port: None,
            time: TimeMode::RealTime { speedup: 1.0 },
            stream_phases: StreamPhases::default(),
            faults: FaultSpec::default(),
            vehicle_faults: vec![],
            seed: 1,
            stop_at: None,
            signing_key: None,
        }
    }

    /// Like [`SimConfig::new`] but on ephemeral loopback ports and with no default remote:
    /// vehicles stay silent until a client talks to them, so parallel runs cannot cross.
    pub fn loopback(flavour: Flavour, n: usize) -> Self {
        Self {
            bind_base: None,
            remote: None,
            ..Self::new(flavour, n)
        }
    }

    /// N, spawn points, obstacles and r_a from a scenario (start positions sampled with the
    /// scenario's seed when it lists none).
    pub fn from_scenario(flavour: Flavour, s: &Scenario) -> Result<Self, SimError> {
        Self::from_scenario_seeded(flavour, s, s.run.seed)
    }

    /// Like [`SimConfig::from_scenario`] with another seed (a `--seed` override): the start
    /// positions and the fault streams both follow it.
    pub fn from_scenario_seeded(
        flavour: Flavour,
        s: &Scenario,
        seed: u64,
    ) -> Result<Self, SimError> {
        // The same start positions the companion computes for this scenario and seed.
        let origins = s
            .start_positions(seed)
            .map_err(|e| SimError::Config(e.to_string()))?;
        Ok(Self {
            origins,
            world: s.world.clone(),
            r_a: s.params.r_a,
            seed,
            ..Self::new(flavour, s.n)
        })
    }

    pub(crate) fn validate(&self) -> Result<(), SimError> {
        let n = self.origins.len();
        if n == 0 || n > MAX_VEHICLES {
            return Err(SimError::Config(format!(
                "need 1..={MAX_VEHICLES} vehicles, got {n} (system ids repeat in networks of {NETWORK_SIZE})"
            )));
        }
        for (k, f) in std::iter::once(&self.faults)
            .chain(self.vehicle_faults.iter().map(|(_, f)| f))
            .enumerate()
        {
            f.validate()
                .map_err(|e| SimError::Config(format!("faults #{k}: {e}")))?;
        }
        if let Some((i, _)) = self.vehicle_faults.iter().find(|(i, _)| *i >= n) {
            return Err(SimError::Config(format!(
                "faults name vehicle {i}, but there are {n}"
            )));
        }
        match self.time {
            TimeMode::RealTime { speedup } if !(speedup.is_finite() && speedup > 0.0) => {
                return Err(SimError::Config(format!(
                    "speedup must be > 0 (got {speedup})"
                )));
            }
            TimeMode::Lockstep { pace: Some(p), .. } if !(p.is_finite() && p > 0.0) => {
                return Err(SimError::Config(format!(
                    "lock-step pace must be > 0 (got {p})"
                )));
            }
            _ => {}
        }
        if self.physics_dt.is_zero() {
            return Err(SimError::Config("physics step must be > 0".into()));
        }
        Ok(())
    }

    /// The pure fleet these settings describe: one vehicle per origin, its home offset by its
    /// spawn point, with the model, boot delay and faults. Used by [`Sim::spawn`] and by
    /// in-memory runs that drive the fleet without sockets.
    /// The fleet, its signing clock reading Unix time `epoch_us` (us) at sim time zero.
    pub fn fleet_config(&self, epoch_us: u64) -> FleetConfig {
        let n = self.origins.len();
        let mut faults = vec![self.faults.clone(); n];
        for (i, f) in &self.vehicle_faults {
            if let Some(slot) = faults.get_mut(*i) {
                *slot = f.clone();
            }
        }
        let phases = self.vehicle_phases(n);
        let vehicles = self
            .origins
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let mut v = VehicleConfig::new(self.flavour, system_id(i));
                v.stream_phase = phases[i];
                v.home = self.home.offset(o.x, o.y);
                v.model = self.model;
                v.physics_dt = self.physics_dt;
                if let Some(b) = self.boot_delay {
                    v.boot_delay = b;
                }
                v
            })
            .collect();
        FleetConfig {
            vehicles,
            origins: self.origins.clone(),
            faults,
            world: self.world.clone(),
            r_a: self.r_a,
            seed: self.seed,
            signing_key: self.signing_key.clone(),
            epoch_us,
        }
    }

    /// Each of `n` vehicles' stream phase: drawn from the seed in real time with independent
    /// phases, else zero.
    fn vehicle_phases(&self, n: usize) -> Vec<Duration> {
        use rand::{Rng, SeedableRng};
        let independent = self.stream_phases == StreamPhases::Independent
            && matches!(self.time, TimeMode::RealTime { .. });
        if !independent {
            return vec![Duration::ZERO; n];
        }
        // A stream of its own, apart from the links' faults.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(u64::from(u32::MAX) + 1);
        (0..n)
            .map(|_| Duration::from_micros(rng.random_range(0..PHASE_SPAN_US)))
            .collect()
    }

    /// Checks the settings as [`Sim::spawn`] does, for in-memory runs.
    pub fn check(&self) -> Result<(), SimError> {
        self.validate()
    }

    pub(crate) fn bind_addr(&self, i: usize) -> SocketAddr {
        let port = match self.bind_base {
            Some(b) => b.saturating_add(self.port_stride.saturating_mul(i as u16)),
            None => 0,
        };
        SocketAddr::new(self.bind_host, port)
    }

    pub(crate) fn remote_addr(&self, i: usize) -> Option<SocketAddr> {
        self.remote.map(|r| {
            let mut p = r.base.saturating_add(r.stride.saturating_mul(i as u16));
            if let Some(c) = r.cap {
                p = p.min(c);
            }
            SocketAddr::new(r.host, p)
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("cannot bind {what} to {addr} (is another SITL or client using the port?)")]
    Bind {
        what: String,
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("invalid configuration: {0}")]
    Config(String),
}

/// One vehicle's addresses.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct VehiclePorts {
    pub index: usize,
    pub system_id: u8,
    /// Where the vehicle listens (the shared port when there is one).
    pub local: SocketAddr,
    /// Where it sends until someone talks to it.
    pub remote: Option<SocketAddr>,
}

/// The bound port map, printed at start.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct PortMap {
    pub flavour: String,
    /// The shared port of each network (empty without shared ports).
    pub shared: Vec<SocketAddr>,
    pub vehicles: Vec<VehiclePorts>,
}

impl fmt::Display for PortMap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "sitl-sim {} vehicles, flavour {}",
            self.vehicles.len(),
            self.flavour
        )?;
        for (k, s) in self.shared.iter().enumerate() {
            writeln!(
                f,
                "  network {k}: shared port {s} (vehicles told apart by system id)"
            )?;
        }
        for v in &self.vehicles {
            writeln!(
                f,
                "  vehicle {:3}  sysid {:3}  listens {}  sends to {}",
                v.index,
                v.system_id,
                v.local,
                v.remote
                    .map_or("(the first peer)".to_string(), |r| r.to_string())
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phases(time: TimeMode, phases: StreamPhases, seed: u64) -> Vec<Duration> {
        let mut c = SimConfig::loopback(Flavour::Px4, 20);
        c.time = time;
        c.stream_phases = phases;
        c.seed = seed;
        c.fleet_config(0)
            .vehicles
            .iter()
            .map(|v| v.stream_phase)
            .collect()
    }

    /// In real time every vehicle gets its own phase, the same for the same seed; the
    /// lock-step modes and `Aligned` keep the fleet on one grid.
    #[test]
    fn stream_phases_are_per_vehicle_in_real_time_only() {
        let rt = TimeMode::RealTime { speedup: 1.0 };
        let p = phases(rt, StreamPhases::Independent, 7);
        assert_eq!(p, phases(rt, StreamPhases::Independent, 7));
        assert_ne!(p, phases(rt, StreamPhases::Independent, 8));
        let mut distinct = p.clone();
        distinct.sort();
        distinct.dedup();
        assert_eq!(distinct.len(), p.len(), "{p:?}");
        assert!(p.iter().all(|d| *d < Duration::from_micros(PHASE_SPAN_US)));
        // Spread over the span, not bunched: within a 20 ms period, both halves are used.
        let early = p.iter().filter(|d| d.as_micros() % 20_000 < 10_000).count();
        assert!((3..=17).contains(&early), "{p:?}");
        let lockstep = TimeMode::Lockstep {
            timeout: Duration::from_millis(250),
            pace: None,
        };
        for (time, kind) in [
            (rt, StreamPhases::Aligned),
            (TimeMode::Turns, StreamPhases::Independent),
            (lockstep, StreamPhases::Independent),
        ] {
            assert!(
                phases(time, kind, 7).iter().all(|d| d.is_zero()),
                "{time:?} {kind:?}"
            );
        }
    }
}
