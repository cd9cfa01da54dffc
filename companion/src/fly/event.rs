//! What the flight core reports: typed events a driver logs or records, and how the flight
//! ended. Every event names its vehicle by system id.

use proto::autopilot::Flavour;
use proto::controller::{Command, UavState};
use std::fmt;
use std::net::SocketAddr;

/// Why the flight ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// The leader reached the goal.
    Reached,
    /// Stopped by the operator.
    Interrupted,
    /// A vehicle was lost and the policy ended the flight.
    VehicleLost(String),
    /// Start-up or a command failed.
    Failed(String),
    /// `run.max_steps` control steps flown without reaching the goal.
    StepLimit,
    /// A soak flew its duration or its laps.
    Completed,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// First heartbeat of a vehicle.
    Heard {
        system_id: u8,
        flavour: Flavour,
    },
    ModeChanged {
        system_id: u8,
        mode: String,
    },
    ArmedChanged {
        system_id: u8,
        armed: bool,
    },
    StatusText {
        system_id: u8,
        text: String,
    },
    /// A command refused for now is tried again.
    Retrying {
        system_id: u8,
        what: String,
    },
    AtHeight {
        system_id: u8,
        altitude: f64,
    },
    FormationStarted {
        vehicles: usize,
    },
    /// A vehicle left the formation.
    Left {
        system_id: u8,
        why: String,
    },
    Reformed {
        vehicles: usize,
        leader: u8,
    },
    LeaderAtGoal {
        system_id: u8,
        step: u64,
    },
    StepLimit {
        steps: u64,
    },
    Interrupted,
    Holding {
        system_id: u8,
        mode: String,
    },
    Landed {
        system_id: u8,
    },
    /// A command at the end went unanswered or was refused; the vehicle is left as it is.
    EndCommandFailed {
        system_id: u8,
        what: String,
    },
    /// The end timed out with these vehicles not confirming their final mode.
    Unconfirmed {
        system_ids: Vec<u8>,
    },
    /// A vehicle now speaks from another address (after going silent there).
    Repinned {
        system_id: u8,
        from: SocketAddr,
        to: SocketAddr,
    },
    Failed(String),
    /// One control step: the positions it used (formation frame) and the commands that
    /// produced them. `vehicles[k]` is the vehicle index of slot k.
    Sample {
        step: u64,
        t: f64,
        vehicles: Vec<usize>,
        states: Vec<UavState>,
        commands: Vec<Command>,
    },
    /// A soak's leg ended at one end of the course; the formation re-forms there, then turns.
    LegDone {
        leg: u64,
        t: f64,
    },
    /// A soak's next leg begins toward `goal`.
    LegStarted {
        leg: u64,
        goal: proto::Vec2,
    },
    /// One message-timing window closed.
    Window(Box<crate::timing::WindowReport>),
    Finished(Outcome),
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Event::Heard { system_id, flavour } => {
                write!(f, "system {system_id}: heartbeat, {flavour}")
            }
            Event::ModeChanged { system_id, mode } => write!(f, "system {system_id}: mode {mode}"),
            Event::ArmedChanged { system_id, armed } => write!(
                f,
                "system {system_id}: {}",
                if *armed { "armed" } else { "disarmed" }
            ),
            Event::StatusText { system_id, text } => write!(f, "system {system_id} says: {text}"),
            Event::Retrying { system_id, what } => {
                write!(f, "system {system_id}: {what}, retrying")
            }
            Event::AtHeight {
                system_id,
                altitude,
            } => write!(f, "system {system_id}: at formation height {altitude:.2} m"),
            Event::FormationStarted { vehicles } => write!(
                f,
                "all {vehicles} vehicles at height: formation flight starts"
            ),
            Event::Left { system_id, why } => {
                write!(f, "system {system_id}: {why}; it leaves the formation")
            }
            Event::Reformed { vehicles, leader } => write!(
                f,
                "re-forming a V of {vehicles} with system {leader} leading"
            ),
            Event::LeaderAtGoal { system_id, step } => write!(
                f,
                "leader (system {system_id}) reached the goal at step {step}"
            ),
            Event::StepLimit { steps } => {
                write!(
                    f,
                    "{steps} control steps without reaching the goal: stopping"
                )
            }
            Event::Interrupted => write!(
                f,
                "interrupted: zero velocity, then hold mode for every vehicle"
            ),
            Event::Holding { system_id, mode } => {
                write!(f, "system {system_id}: holding in {mode}")
            }
            Event::Landed { system_id } => write!(f, "system {system_id}: landed and disarmed"),
            Event::EndCommandFailed { system_id, what } => write!(f, "system {system_id}: {what}"),
            Event::Unconfirmed { system_ids } => {
                let ids: Vec<String> = system_ids.iter().map(|s| format!("system {s}")).collect();
                write!(
                    f,
                    "end: no confirmation of the final mode in time from {}",
                    ids.join(", ")
                )
            }
            Event::Repinned {
                system_id,
                from,
                to,
            } => write!(
                f,
                "system {system_id}: silent at {from}, now heard from {to}"
            ),
            Event::Failed(why) => write!(f, "error: {why}"),
            Event::Sample { step, t, .. } => write!(f, "step {step} at {t:.2} s"),
            Event::LegDone { leg, t } => write!(f, "leg {leg} done at {t:.1} s: re-forming"),
            Event::LegStarted { leg, goal } => {
                write!(f, "leg {leg} toward ({:.1}, {:.1})", goal.x, goal.y)
            }
            Event::Window(w) => write!(f, "timing window {} closed at {:.1} s", w.index, w.end_s),
            Event::Finished(o) => write!(f, "flight finished: {o:?}"),
        }
    }
}
