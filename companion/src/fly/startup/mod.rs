//! From "heard nothing" to "holding at formation height", per vehicle: the connection steps
//! every autopilot shares, then each flavour's own sequence (`px4`, `ardupilot`).

pub mod ardupilot;
mod arm;
pub mod px4;

use super::event::Event;
use super::flight::{FlightCore, Phase};
use super::spec::{Limits, QUIET_STREAMS};
use super::vehicle::{Connect, Cx, Fail, State, Timer, Vehicle};
use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
use proto::autopilot::Flavour;
use proto::link::CommandOutcome;

/// LOCAL_POSITION_NED's message id, for SET_MESSAGE_INTERVAL.
const LOCAL_POSITION_NED_ID: f32 = 32.0;

/// A heartbeat arrived: once the flavour is known, ask for telemetry at the control rate
/// (ArduPilot streams nothing unasked; PX4 defaults to 30 Hz).
pub fn on_heartbeat(v: &mut Vehicle, cx: &mut Cx) {
    if v.state == State::Connect(Connect::Heartbeat) && v.link.flavour.is_some() {
        v.state = State::Connect(Connect::Telemetry);
        let interval_us = cx.lim.dt.as_micros() as f32;
        v.command(
            cx,
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [LOCAL_POSITION_NED_ID, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
    }
}

/// The streams we never read, off: each request sent once, its answer not awaited (a lost one
/// only leaves a stream on). Sent while no SET_MESSAGE_INTERVAL of ours is in flight, so no
/// answer can be taken for another's.
fn quiet(v: &mut Vehicle, cx: &mut Cx) {
    for id in QUIET_STREAMS {
        let msg = proto::link::command_long(
            v.sys(),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [id as f32, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            0,
        );
        cx.out.send(cx.now, cx.i, &msg, false);
    }
}

/// The first position: the flavour's own sequence begins.
fn begin(v: &mut Vehicle, cx: &mut Cx) -> Result<(), Fail> {
    match v.flavour() {
        Flavour::Px4 => {
            px4::begin(v, cx);
            Ok(())
        }
        Flavour::ArduPilot => ardupilot::begin(v, cx),
    }
}

pub fn on_telemetry(v: &mut Vehicle, cx: &mut Cx) -> Result<(), Fail> {
    match v.state {
        State::Connect(Connect::Position) => begin(v, cx)?,
        State::Px4(s) => px4::on_telemetry(v, cx, s),
        State::ArduPilot(s) => ardupilot::on_telemetry(v, cx, s),
        State::Ready => v.send_hold(cx, v.altitude_hold(cx.lim)),
        _ => {}
    }
    Ok(())
}

pub fn on_armed(v: &mut Vehicle, cx: &mut Cx) {
    match v.state {
        State::Px4(s) => px4::on_armed(v, cx, s),
        State::ArduPilot(s) => ardupilot::on_armed(v, cx, s),
        _ => {}
    }
}

pub fn on_command_done(
    v: &mut Vehicle,
    cx: &mut Cx,
    cmd: MavCmd,
    outcome: CommandOutcome,
) -> Result<(), Fail> {
    let r = match outcome {
        CommandOutcome::Answered(r) => r,
        CommandOutcome::Unanswered => {
            return Err(format!("system {}: no COMMAND_ACK for {cmd:?}", v.sys()));
        }
    };
    match v.state {
        State::Connect(Connect::Telemetry) if cmd == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
            if r != MavResult::MAV_RESULT_ACCEPTED {
                return Err(format!(
                    "system {}: SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED answered {r:?}",
                    v.sys()
                ));
            }
            v.state = State::Connect(Connect::Position);
            if cx.lim.quiet_streams {
                quiet(v, cx);
            }
            if v.link.telemetry.is_some() {
                begin(v, cx)?;
            }
        }
        State::Px4(s) => px4::on_answer(v, cx, s, cmd, r)?,
        State::ArduPilot(s) => ardupilot::on_answer(v, cx, s, cmd, r)?,
        _ => {}
    }
    Ok(())
}

pub fn on_timer(v: &mut Vehicle, cx: &mut Cx, t: Timer) -> Result<(), Fail> {
    match v.state {
        State::Px4(s) => px4::on_timer(v, cx, s, t),
        State::ArduPilot(s) => ardupilot::on_timer(v, cx, s, t),
        _ => Ok(()),
    }
}

/// Within the tolerance of the formation height, or above it.
fn at_height(v: &Vehicle, lim: &Limits) -> bool {
    v.altitude()
        .is_some_and(|a| (a - lim.altitude).abs() <= lim.tol || a >= lim.altitude)
}

/// At height: hold for `settle_s` before counting as ready.
fn settle(v: &mut Vehicle, cx: &mut Cx) {
    cx.timers.set(Timer::Phase(cx.i), cx.now + cx.lim.settle);
    cx.out.event(Event::AtHeight {
        system_id: v.sys(),
        altitude: v.altitude().unwrap_or(f64::NAN),
    });
}

fn climb_timeout(v: &Vehicle, cx: &Cx) -> Fail {
    let alt = v
        .altitude()
        .map_or("no position".to_owned(), |a| format!("at {a:.2} m"));
    format!(
        "system {}: did not reach {} m in {} s ({alt})",
        v.sys(),
        cx.lim.altitude,
        cx.lim.climb.as_secs_f64()
    )
}

impl FlightCore {
    /// The connect deadline: every vehicle still connecting is named, with what it lacks
    /// (and, with signing, how many frames were refused).
    pub(in crate::fly) fn connect_deadline(&mut self) {
        if self.phase != Phase::Startup {
            return;
        }
        let missing: Vec<String> = self
            .vehicles
            .iter()
            .filter(|v| v.state.connecting())
            .map(|v| {
                let what = if v.link.last_heartbeat.is_none() {
                    "no heartbeat"
                } else {
                    "no position"
                };
                format!("system {} at {} ({what})", v.sys(), v.spec.endpoint)
            })
            .collect();
        if !missing.is_empty() {
            let refused = self
                .signing_stats()
                .filter(|s| s.rejected() > 0)
                .map(|s| {
                    format!(
                        "; {} frames refused by signature ({} unsigned, {} badly signed, {} replayed, {} stale): do both ends hold the same key?",
                        s.rejected(),
                        s.unsigned,
                        s.bad_signature,
                        s.replayed,
                        s.stale
                    )
                })
                .unwrap_or_default();
            self.fail(format!(
                "timed out waiting for {}{refused}",
                missing.join(", ")
            ));
        }
    }
}
