//! PX4's way into formation flight: set-points must already stream (> 2 Hz for about a second)
//! before OFFBOARD is accepted and before arming in OFFBOARD is; then it climbs on our
//! altitude-hold set-points. Every state answers each telemetry sample with a set-point.

use super::arm::{self, Arming};
use super::{at_height, settle};
use crate::fly::event::Event;
use crate::fly::vehicle::{Cx, Fail, State, Timer, Vehicle};
use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
use proto::autopilot::Mode;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Px4Startup {
    /// Zero-velocity set-points stream before OFFBOARD is asked for.
    PreStream,
    SetMode,
    Arm(Arming),
    /// Climbing in OFFBOARD on altitude-hold set-points.
    Climb,
    /// At height, holding a moment so every vehicle is steady before the formation starts.
    Settle,
}

impl Px4Startup {
    pub fn armed(&self) -> bool {
        matches!(self, Px4Startup::Climb | Px4Startup::Settle)
    }
}

fn enter(v: &mut Vehicle, s: Px4Startup) {
    v.state = State::Px4(s);
}

/// The first position arrived.
pub fn begin(v: &mut Vehicle, cx: &mut Cx) {
    enter(v, Px4Startup::PreStream);
    cx.timers.set(Timer::Phase(cx.i), cx.now + cx.lim.prestream);
    v.send_hold(cx, 0.0);
}

pub fn on_telemetry(v: &mut Vehicle, cx: &mut Cx, s: Px4Startup) {
    match s {
        Px4Startup::PreStream | Px4Startup::SetMode | Px4Startup::Arm(_) => v.send_hold(cx, 0.0),
        Px4Startup::Climb => {
            v.send_hold(cx, v.altitude_hold(cx.lim));
            if at_height(v, cx.lim) {
                enter(v, Px4Startup::Settle);
                settle(v, cx);
            }
        }
        Px4Startup::Settle => v.send_hold(cx, v.altitude_hold(cx.lim)),
    }
}

fn armed(v: &mut Vehicle, cx: &mut Cx) {
    enter(v, Px4Startup::Climb);
    cx.timers.set(Timer::Phase(cx.i), cx.now + cx.lim.climb);
}

pub fn on_armed(v: &mut Vehicle, cx: &mut Cx, s: Px4Startup) {
    // Armed although the answer was lost.
    if let Px4Startup::Arm(_) = s {
        armed(v, cx);
    }
}

pub fn on_timer(v: &mut Vehicle, cx: &mut Cx, s: Px4Startup, t: Timer) -> Result<(), Fail> {
    match (s, t) {
        (Px4Startup::PreStream, Timer::Phase(_)) => {
            if v.link.command_pending() {
                cx.timers.set(Timer::Phase(cx.i), cx.now + cx.lim.dt);
                return Ok(());
            }
            enter(v, Px4Startup::SetMode);
            v.set_mode(cx, Mode::Offboard)?;
        }
        (Px4Startup::Arm(_), Timer::Retry(_)) => arm::retry(v, cx),
        (Px4Startup::Arm(_), Timer::Phase(_)) => {
            arm::on_deadline(v, cx)?;
            armed(v, cx);
        }
        (Px4Startup::Climb, Timer::Phase(_)) => return Err(super::climb_timeout(v, cx)),
        (Px4Startup::Settle, Timer::Phase(_)) => v.state = State::Ready,
        _ => {}
    }
    Ok(())
}

pub fn on_answer(
    v: &mut Vehicle,
    cx: &mut Cx,
    s: Px4Startup,
    cmd: MavCmd,
    r: MavResult,
) -> Result<(), Fail> {
    match (s, cmd) {
        (Px4Startup::SetMode, MavCmd::MAV_CMD_DO_SET_MODE) => match r {
            MavResult::MAV_RESULT_ACCEPTED => {
                let a = arm::start(v, cx);
                enter(v, Px4Startup::Arm(a));
            }
            // PX4 refuses OFFBOARD until set-points have streamed: stream longer.
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED => {
                cx.out.event(Event::Retrying {
                    system_id: v.sys(),
                    what: "OFFBOARD temporarily rejected".into(),
                });
                begin(v, cx);
            }
            _ => {
                return Err(format!(
                    "system {}: OFFBOARD refused ({r:?}) {}",
                    v.sys(),
                    v.link.recent_texts()
                ));
            }
        },
        (Px4Startup::Arm(a), MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) => {
            let now_armed = arm::on_answer(v, cx, a, r)?;
            if now_armed {
                armed(v, cx);
            }
        }
        _ => {}
    }
    Ok(())
}
