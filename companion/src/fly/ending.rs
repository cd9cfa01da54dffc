//! The end of a flight, per vehicle: zero velocity, then the autopilot's hold mode (PX4
//! AUTO.LOITER, ArduPilot BRAKE), then NAV_LAND when asked; done when the vehicle confirms.

use super::event::Event;
use super::vehicle::{Cx, State, Vehicle};
use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
use proto::autopilot::{Flavour, Mode};
use proto::link::CommandOutcome;

/// Hold mode of a flavour.
pub fn hold_mode(f: Flavour) -> Mode {
    match f {
        Flavour::ArduPilot => Mode::Brake,
        Flavour::Px4 => Mode::Loiter,
    }
}

/// Sends vehicle `i` to its hold mode, unless it is not ours to stop (never armed, lost,
/// or already done).
pub fn begin_hold(v: &mut Vehicle, cx: &mut Cx, land: bool) {
    if matches!(
        v.state,
        State::Out | State::Done | State::Hold { .. } | State::Land
    ) {
        return;
    }
    let controlled = v.link.mode == Some(Mode::Offboard) || v.link.armed;
    if !controlled || !v.link.alive(cx.now, cx.lim.hb_timeout) {
        v.state = State::Done;
        return;
    }
    hold(v, cx, land);
}

/// Zero velocity, then the hold mode.
pub fn hold(v: &mut Vehicle, cx: &mut Cx, land: bool) {
    let mode = hold_mode(v.flavour());
    v.send_hold(cx, 0.0);
    v.state = State::Hold { mode };
    if v.set_mode(cx, mode).is_err() {
        v.state = State::Done;
        return;
    }
    on_mode(v, cx, land);
}

/// In its hold mode (or refused it): land if the flight asks for it, else done.
fn after_hold(v: &mut Vehicle, cx: &mut Cx, land: bool) {
    if land {
        v.state = State::Land;
        v.command(cx, MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
    } else {
        v.state = State::Done;
    }
}

/// The heartbeat showed a new mode.
pub fn on_mode(v: &mut Vehicle, cx: &mut Cx, land: bool) {
    if let State::Hold { mode } = v.state
        && v.link.mode == Some(mode)
    {
        cx.out.event(Event::Holding {
            system_id: v.sys(),
            mode: mode.name(v.flavour()).to_owned(),
        });
        after_hold(v, cx, land);
    }
}

/// Disarmed, or the landing command answered: landed once both.
pub fn check_landed(v: &mut Vehicle, cx: &mut Cx) {
    if v.state == State::Land && !v.link.armed && !v.link.command_pending() {
        cx.out.event(Event::Landed { system_id: v.sys() });
        v.state = State::Done;
    }
}

pub fn on_command_done(
    v: &mut Vehicle,
    cx: &mut Cx,
    cmd: MavCmd,
    outcome: CommandOutcome,
    land: bool,
) {
    let failed = |v: &Vehicle, cx: &mut Cx, what: String| {
        cx.out.event(Event::EndCommandFailed {
            system_id: v.sys(),
            what,
        })
    };
    match (v.state, outcome) {
        (State::Hold { .. } | State::Land, CommandOutcome::Unanswered) => {
            failed(v, cx, format!("no answer to {cmd:?}"));
            v.state = State::Done;
        }
        (State::Hold { .. }, CommandOutcome::Answered(r))
            if cmd == MavCmd::MAV_CMD_DO_SET_MODE && r != MavResult::MAV_RESULT_ACCEPTED =>
        {
            failed(v, cx, format!("hold mode refused ({r:?})"));
            after_hold(v, cx, land);
        }
        (State::Land, CommandOutcome::Answered(r))
            if cmd == MavCmd::MAV_CMD_NAV_LAND && r != MavResult::MAV_RESULT_ACCEPTED =>
        {
            failed(v, cx, format!("landing refused ({r:?})"));
            v.state = State::Done;
        }
        (State::Land, _) => check_landed(v, cx),
        _ => {}
    }
}
