//! ArduPilot's way into formation flight: GUIDED is accepted at any time, arming once its EKF
//! uses GPS, and it climbs under its own NAV_TAKEOFF (a set-point would cancel the takeoff),
//! so no set-point goes out before the vehicle is at height.

use super::arm::{self, Arming};
use super::{at_height, settle};
use crate::fly::vehicle::{Cx, Fail, State, Timer, Vehicle};
use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
use proto::autopilot::Mode;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ArduStartup {
    SetMode,
    Arm(Arming),
    /// NAV_TAKEOFF sent, not answered yet.
    Takeoff,
    /// Climbing under the autopilot's own takeoff.
    Climb,
    /// At height on altitude-hold set-points, so the takeoff has handed over to us.
    Settle,
}

impl ArduStartup {
    pub fn armed(&self) -> bool {
        matches!(
            self,
            ArduStartup::Takeoff | ArduStartup::Climb | ArduStartup::Settle
        )
    }
}

fn enter(v: &mut Vehicle, s: ArduStartup) {
    v.state = State::ArduPilot(s);
}

/// The first position arrived.
pub fn begin(v: &mut Vehicle, cx: &mut Cx) -> Result<(), Fail> {
    enter(v, ArduStartup::SetMode);
    v.set_mode(cx, Mode::Offboard)
}

pub fn on_telemetry(v: &mut Vehicle, cx: &mut Cx, s: ArduStartup) {
    match s {
        ArduStartup::Climb if at_height(v, cx.lim) => {
            enter(v, ArduStartup::Settle);
            settle(v, cx);
        }
        ArduStartup::Settle => v.send_hold(cx, v.altitude_hold(cx.lim)),
        _ => {}
    }
}

fn armed(v: &mut Vehicle, cx: &mut Cx) {
    enter(v, ArduStartup::Takeoff);
    // Zeros, not NaN, in the fields ArduCopter ignores: its SITL traps floating-point
    // exceptions, and a NaN in a command has aborted it (docs/sitl.md).
    let alt = cx.lim.altitude as f32;
    v.command(
        cx,
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt],
    );
}

pub fn on_armed(v: &mut Vehicle, cx: &mut Cx, s: ArduStartup) {
    if let ArduStartup::Arm(_) = s {
        cx.timers.clear(Timer::Phase(cx.i));
        armed(v, cx);
    }
}

pub fn on_timer(v: &mut Vehicle, cx: &mut Cx, s: ArduStartup, t: Timer) -> Result<(), Fail> {
    match (s, t) {
        (ArduStartup::Arm(_), Timer::Retry(_)) => arm::retry(v, cx),
        (ArduStartup::Arm(_), Timer::Phase(_)) => {
            arm::on_deadline(v, cx)?;
            armed(v, cx);
        }
        (ArduStartup::Climb, Timer::Phase(_)) => return Err(super::climb_timeout(v, cx)),
        (ArduStartup::Settle, Timer::Phase(_)) => v.state = State::Ready,
        _ => {}
    }
    Ok(())
}

pub fn on_answer(
    v: &mut Vehicle,
    cx: &mut Cx,
    s: ArduStartup,
    cmd: MavCmd,
    r: MavResult,
) -> Result<(), Fail> {
    let accepted = r == MavResult::MAV_RESULT_ACCEPTED;
    let refused = |what: &str, v: &Vehicle| {
        format!(
            "system {}: {what} refused ({r:?}) {}",
            v.sys(),
            v.link.recent_texts()
        )
    };
    match (s, cmd) {
        (ArduStartup::SetMode, MavCmd::MAV_CMD_DO_SET_MODE) => {
            if !accepted {
                return Err(refused("GUIDED", v));
            }
            let a = arm::start(v, cx);
            enter(v, ArduStartup::Arm(a));
        }
        (ArduStartup::Arm(a), MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) => {
            let now_armed = arm::on_answer(v, cx, a, r)?;
            if now_armed {
                cx.timers.clear(Timer::Phase(cx.i));
                armed(v, cx);
            }
        }
        (ArduStartup::Takeoff, MavCmd::MAV_CMD_NAV_TAKEOFF) => {
            if !accepted {
                return Err(refused("takeoff", v));
            }
            enter(v, ArduStartup::Climb);
            cx.timers.set(Timer::Phase(cx.i), cx.now + cx.lim.climb);
        }
        _ => {}
    }
    Ok(())
}
