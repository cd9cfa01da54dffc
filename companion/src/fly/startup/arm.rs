//! Arming with retries: both autopilots refuse it for a while after boot (estimator, pre-arm
//! checks), each with its own answer code.

use crate::fly::spec::ARM_RETRY;
use crate::fly::vehicle::{Cx, Fail, Timer, Vehicle};
use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
use proto::autopilot::Flavour;
use std::time::Duration;

/// Arming in progress: refused attempts are retried until `deadline`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arming {
    pub deadline: Duration,
}

const ARM: [f32; 7] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];

/// Sends the first ARM and arms the deadline.
pub fn start(v: &mut Vehicle, cx: &mut Cx) -> Arming {
    let deadline = cx.now + cx.lim.arm;
    v.command(cx, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM);
    cx.timers.set(Timer::Phase(cx.i), deadline);
    Arming { deadline }
}

/// The refused-for-now answers: PX4 says TEMPORARILY_REJECTED, ArduPilot FAILED while its
/// pre-arm checks fail.
fn retryable(f: Flavour, r: MavResult) -> bool {
    r == MavResult::MAV_RESULT_TEMPORARILY_REJECTED
        || (r == MavResult::MAV_RESULT_FAILED && f == Flavour::ArduPilot)
}

/// The autopilot answered an ARM: `Ok(true)` armed, `Ok(false)` to be retried.
pub fn on_answer(v: &mut Vehicle, cx: &mut Cx, a: Arming, r: MavResult) -> Result<bool, Fail> {
    if r == MavResult::MAV_RESULT_ACCEPTED {
        cx.timers.clear(Timer::Retry(cx.i));
        return Ok(true);
    }
    let texts = v.link.recent_texts();
    let sys = v.sys();
    if !retryable(v.flavour(), r) {
        return Err(format!("system {sys}: arming refused ({r:?}) {texts}"));
    }
    if cx.now >= a.deadline {
        let secs = cx.lim.arm.as_secs_f64();
        return Err(format!(
            "system {sys}: not armed after {secs} s (last answer {r:?}) {texts}"
        ));
    }
    cx.timers.set(Timer::Retry(cx.i), cx.now + ARM_RETRY);
    Ok(false)
}

pub fn retry(v: &mut Vehicle, cx: &mut Cx) {
    v.command(cx, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM);
}

/// The arming deadline passed: armed by now (the answer may have been lost), or failed.
pub fn on_deadline(v: &Vehicle, cx: &mut Cx) -> Result<(), Fail> {
    cx.timers.clear(Timer::Retry(cx.i));
    if v.link.armed {
        return Ok(());
    }
    Err(format!(
        "system {}: not armed after {} s {}",
        v.sys(),
        cx.lim.arm.as_secs_f64(),
        v.link.recent_texts()
    ))
}
