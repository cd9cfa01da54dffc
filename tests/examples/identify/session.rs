//! One flight from the ground: parameters, telemetry, takeoff to the hover point, the
//! experiments, landing.

use crate::args::Args;
use crate::experiments::experiments;
use crate::flight::Flight;
use crate::params::record_params;
use crate::setpoints::vel;
use crate::stream::{RATE, Stream};
use integration_tests::sitl_client::{Client, ids};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Whether `f` holds within `secs`, polled every 50 ms.
fn wait_until(secs: f64, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// Flies the experiments that `args` selects and writes their CSVs, the parameters' first
/// (they are independent of the flight).
pub fn fly(c: &Client, st: &Mutex<Stream>, args: &Args) -> Result<(), String> {
    let fl = args.flavour;
    let name = fl.name();
    record_params(c, fl, &args.out)?;
    telemetry(c)?;

    let ground = c.last_position().unwrap();
    let home = [ground.x, ground.y, -args.alt];
    let f = Flight { c, st, home };
    take_off(&f, fl, args.alt)?;

    for e in experiments(home) {
        let exp = e.name;
        if args
            .only
            .as_ref()
            .is_some_and(|o| !o.iter().any(|x| x == exp))
        {
            continue;
        }
        if !c.armed() {
            return Err(format!("disarmed before experiment {exp}"));
        }
        let mode = c.mode();
        if mode != Some(Mode::Offboard) {
            return Err(format!("mode {mode:?} before experiment {exp}"));
        }
        let text = f.experiment(exp, e.secs, e.prog);
        let path = args.out.join(format!("{name}-{exp}.csv"));
        std::fs::write(&path, text).map_err(|e| e.to_string())?;
        eprintln!("wrote {}", path.display());
    }
    f.reposition();
    land(c, st);
    Ok(())
}

/// Asks for LOCAL_POSITION_NED at the set-point rate and reports the rate it comes at.
fn telemetry(c: &Client) -> Result<(), String> {
    let r = c.set_interval(ids::LOCAL_POSITION_NED, RATE);
    eprintln!("SET_MESSAGE_INTERVAL LOCAL_POSITION_NED {RATE} Hz: {r:?}");
    if !wait_until(240.0, || c.last_position().is_some()) {
        return Err("no LOCAL_POSITION_NED".into());
    }
    let mark = c.mark();
    std::thread::sleep(Duration::from_secs(3));
    eprintln!(
        "LOCAL_POSITION_NED rate {:.1} Hz",
        c.rate(mark, ids::LOCAL_POSITION_NED)
    );
    Ok(())
}

/// OFFBOARD / GUIDED, armed, and at `alt` above the ground: PX4 climbs on velocity
/// set-points, ArduPilot on NAV_TAKEOFF.
fn take_off(f: &Flight, fl: Flavour, alt: f32) -> Result<(), String> {
    let c = f.c;
    let z_t = -alt;
    let t_arm;
    match fl {
        Flavour::Px4 => {
            // Climb with velocity set-points in OFFBOARD: stream first, then switch and arm.
            f.run(Box::new(move |_, n| (vel(0.0, 0.0, z_t, n), "takeoff")));
            std::thread::sleep(Duration::from_millis(1500));
            if !wait_until(60.0, || {
                c.set_mode(Mode::Offboard) == Some(MavResult::MAV_RESULT_ACCEPTED)
            }) {
                return Err("OFFBOARD refused".into());
            }
            if !wait_until(60.0, || c.arm(true) == Some(MavResult::MAV_RESULT_ACCEPTED)) {
                return Err("arming refused".into());
            }
            t_arm = Instant::now();
        }
        Flavour::ArduPilot => {
            if c.set_mode(Mode::Offboard) != Some(MavResult::MAV_RESULT_ACCEPTED) {
                return Err("GUIDED refused".into());
            }
            // The EKF may need a while longer than the first position.
            if !wait_until(180.0, || {
                let ok = c.arm(true) == Some(MavResult::MAV_RESULT_ACCEPTED);
                if !ok {
                    std::thread::sleep(Duration::from_secs(2));
                }
                ok
            }) {
                return Err("arming refused".into());
            }
            t_arm = Instant::now();
            let r = c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., alt]);
            if r != Some(MavResult::MAV_RESULT_ACCEPTED) {
                return Err(format!("NAV_TAKEOFF: {r:?}"));
            }
        }
    }
    eprintln!("armed; climbing to {alt} m");
    if !wait_until(60.0, || c.last_position().is_some_and(|l| l.z < z_t + 0.3)) {
        return Err("did not reach the altitude".into());
    }
    eprintln!(
        "at {:.1} m {:.1} s after arming",
        -c.last_position().unwrap().z,
        t_arm.elapsed().as_secs_f64()
    );
    if fl == Flavour::ArduPilot {
        // Let the takeoff finish before set-points take over.
        std::thread::sleep(Duration::from_secs(2));
    }
    Ok(())
}

/// NAV_LAND with the stream stopped; disarms if the autopilot has not within 90 s.
fn land(c: &Client, st: &Mutex<Stream>) {
    eprintln!("landing");
    let r = c.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
    eprintln!("NAV_LAND: {r:?}");
    st.lock().unwrap().prog = None;
    if !wait_until(90.0, || !c.armed()) {
        eprintln!("still armed after landing: disarming");
        let _ = c.arm(false);
    }
    eprintln!("disarmed");
}
