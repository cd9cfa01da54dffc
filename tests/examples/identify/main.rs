//! Measures the closed-loop response of a real autopilot (PX4 or ArduCopter SITL) to MAVLink
//! set-points, for fitting the bundled SITL's vehicle model (see docs/identification.md and the
//! `fit_response` example).
//!
//! It connects as a GCS, reads the position-control parameters, asks for LOCAL_POSITION_NED at
//! 50 Hz, switches to OFFBOARD / GUIDED, arms, climbs to `--alt` (5 m), then runs experiments
//! from a steady hover with set-points streamed at 50 Hz, and writes one CSV per experiment:
//!
//! | experiment | set-points |
//! |---|---|
//! | `a1`, `a2` | velocity step 0 -> 1 (2) m/s north for 5 s, then 0 |
//! | `b`  | velocity +2 m/s east for 4 s, then -2 m/s for 4 s, then 0 |
//! | `c`  | 1 m/s north with a lateral sine of 1 m/s amplitude, periods 4 s, 2 s and 1 s |
//! | `d1` | position + velocity: reference moving 1.5 m/s north, a 0.5 m lateral step, a stop |
//! | `d2` | position + velocity: the reversal of `b` as a moving reference |
//! | `e`  | position-only steps of 1 m (north, east, back diagonally) |
//!
//! Velocity set-points (type_mask 0x0DC7) hold the altitude with `vz = 1.0 * (z_target - z)`,
//! since ArduPilot takes velocity on all three axes or none. Between experiments the vehicle
//! flies back to the hover point (not logged). It lands with NAV_LAND at the end.
//!
//! CSV columns: `kind,seg,host_ms,boot_ms,mask,x,y,z,vx,vy,vz`. `kind` is `pos` for a
//! LOCAL_POSITION_NED sample (boot_ms is its time_boot_ms, host_ms its arrival) or `sp` for a
//! set-point sent (host_ms when it was sent; boot_ms the autopilot time then, estimated as host
//! time plus the largest boot - host difference among the samples, i.e. the quickest). host_ms counts from the
//! start of the experiment; `seg` names its phase. Unused set-point fields are empty.
//!
//! Run against a real PX4 SITL (the `bin/px4-*` aliases must resolve: put a directory of
//! symlinks to `bin/px4` first in PATH):
//!
//! ```text
//! W=/tmp/ident; mkdir -p $W/px4bin
//! for f in ../shared/autopilots/px4/bin/px4-*; do b=$(basename $f)
//!   [ $b = px4-alias.sh ] || ln -sf $(realpath ../shared/autopilots/px4/bin/px4) $W/px4bin/$b; done
//! PATH=$W/px4bin:$PATH ../shared/autopilots/start-px4 1 $W     # prints "0 <pid> <dir>"
//! cargo run -p integration-tests --release --example identify -- --flavour px4
//! kill <pid>
//! ```
//!
//! and against ArduCopter (about 40 s until its EKF lets it arm; the tool waits):
//!
//! ```text
//! ../shared/autopilots/start-ardupilot 1 $W                    # prints "0 <pid> <dir>"
//! cargo run -p integration-tests --release --example identify -- --flavour ardupilot
//! kill <pid>
//! ```
//!
//! Options: `--listen PORT` (default 14540 for PX4, 14550 for ArduPilot), `--send HOST:PORT`
//! (default 127.0.0.1:14580 for PX4; ArduPilot is answered where it sends from), `--sysid N`
//! (1), `--alt M` (5), `--out DIR` (docs/identification), `--only a1,b,...` (all).

use integration_tests::sitl_client::{Client, Target, ids};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode, type_mask};
use std::f32::consts::PI;
use std::fmt::Write as _;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Set-point rate (Hz).
const RATE: f64 = 50.0;
/// Gain of the altitude hold carried by velocity set-points (1/s).
const KZ: f32 = 1.0;

struct Args {
    flavour: Flavour,
    listen: u16,
    send: Option<SocketAddr>,
    sysid: u8,
    alt: f32,
    out: PathBuf,
    only: Option<Vec<String>>,
}

fn parse_args() -> Result<Args, String> {
    let mut flavour = None;
    let mut listen = None;
    let mut send = None;
    let mut sysid = 1;
    let mut alt = 5.0;
    let mut out = integration_tests::repo_path("docs/identification");
    let mut only = None;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut val = || it.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--flavour" => flavour = Some(val()?.parse::<Flavour>().map_err(|e| e.to_string())?),
            "--listen" => listen = Some(val()?.parse().map_err(|e| format!("--listen: {e}"))?),
            "--send" => send = Some(val()?.parse().map_err(|e| format!("--send: {e}"))?),
            "--sysid" => sysid = val()?.parse().map_err(|e| format!("--sysid: {e}"))?,
            "--alt" => alt = val()?.parse().map_err(|e| format!("--alt: {e}"))?,
            "--out" => out = PathBuf::from(val()?),
            "--only" => only = Some(val()?.split(',').map(str::to_owned).collect()),
            _ => return Err(format!("unknown argument {a}")),
        }
    }
    let flavour = flavour.ok_or("--flavour px4|ardupilot is required")?;
    let (def_listen, def_send) = match flavour {
        Flavour::Px4 => (14540, Some(SocketAddr::from(([127, 0, 0, 1], 14580)))),
        Flavour::ArduPilot => (14550, None),
    };
    Ok(Args {
        flavour,
        listen: listen.unwrap_or(def_listen),
        send: send.or(def_send),
        sysid,
        alt,
        out,
        only,
    })
}

/// One set-point: `mask` says which of `p` and `v` are used.
#[derive(Clone, Copy, Debug)]
struct Sp {
    mask: u16,
    p: [f32; 3],
    v: [f32; 3],
}

/// Latest sample: position and velocity (NED).
#[derive(Clone, Copy, Debug)]
struct Now {
    p: [f32; 3],
    v: [f32; 3],
}

/// A set-point program: (seconds since it started, latest sample) -> (set-point, phase name).
type Gen = Box<dyn FnMut(f64, &Now) -> (Sp, &'static str) + Send>;

struct SpRow {
    at: Instant,
    seg: &'static str,
    sp: Sp,
}

struct Stream {
    prog: Option<Gen>,
    t0: Instant,
    log: Vec<SpRow>,
    stop: bool,
}

/// Velocity set-point with the altitude held at `z_t`.
fn vel(vx: f32, vy: f32, z_t: f32, now: &Now) -> Sp {
    Sp {
        mask: type_mask::VELOCITY,
        p: [f32::NAN; 3],
        v: [vx, vy, (KZ * (z_t - now.p[2])).clamp(-1.5, 1.0)],
    }
}

fn posvel(p: [f32; 3], v: [f32; 3]) -> Sp {
    Sp {
        mask: type_mask::POSITION_VELOCITY,
        p,
        v,
    }
}

fn pos(p: [f32; 3]) -> Sp {
    Sp {
        mask: type_mask::POSITION,
        p,
        v: [f32::NAN; 3],
    }
}

fn message(sp: &Sp, sysid: u8, echo: u32) -> MavMessage {
    let f = |x: f32| if x.is_finite() { x } else { 0.0 };
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: echo,
        x: f(sp.p[0]),
        y: f(sp.p[1]),
        z: f(sp.p[2]),
        vx: f(sp.v[0]),
        vy: f(sp.v[1]),
        vz: f(sp.v[2]),
        type_mask: PositionTargetTypemask::from_bits_truncate(sp.mask),
        target_system: sysid,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

/// Sends the current program's set-points at [`RATE`] until told to stop.
fn stream_loop(c: &Client, st: &Mutex<Stream>) {
    let period = Duration::from_secs_f64(1.0 / RATE);
    let mut next = Instant::now();
    loop {
        {
            let mut s = st.lock().unwrap();
            if s.stop {
                return;
            }
            if let Some(l) = c.last_position() {
                let now = Now {
                    p: [l.x, l.y, l.z],
                    v: [l.vx, l.vy, l.vz],
                };
                let t0 = s.t0;
                if let Some(g) = s.prog.as_mut() {
                    let at = Instant::now();
                    let (sp, seg) = g(at.duration_since(t0).as_secs_f64(), &now);
                    c.send(&message(
                        &sp,
                        c.target.system_id,
                        proto::autopilot::lockstep_echo(l.time_boot_ms),
                    ));
                    s.log.push(SpRow { at, seg, sp });
                }
            }
        }
        next += period;
        match next.checked_duration_since(Instant::now()) {
            Some(d) => std::thread::sleep(d),
            None => next = Instant::now(),
        }
    }
}

struct Flight<'a> {
    c: &'a Client,
    st: &'a Mutex<Stream>,
    /// Hover point (NED) the experiments start from.
    home: [f32; 3],
}

impl Flight<'_> {
    fn run(&self, prog: Gen) -> Instant {
        let mut s = self.st.lock().unwrap();
        s.prog = Some(prog);
        s.t0 = Instant::now();
        s.t0
    }

    fn now(&self) -> Now {
        let l = self.c.last_position().expect("telemetry");
        Now {
            p: [l.x, l.y, l.z],
            v: [l.vx, l.vy, l.vz],
        }
    }

    /// Flies back to the hover point along a reference moving at 2 m/s and waits until the
    /// vehicle is steady there (horizontal speed < 0.05 m/s, within 0.2 m, for 3 s).
    fn reposition(&self) {
        let start = self.now().p;
        let home = self.home;
        let d = [home[0] - start[0], home[1] - start[1], home[2] - start[2]];
        let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let speed = 2.0f32;
        let dur = dist / speed;
        let u = if dist > 1e-3 {
            d.map(|x| x / dist)
        } else {
            [0.0; 3]
        };
        self.run(Box::new(move |t, _| {
            let t = t as f32;
            if t < dur {
                (
                    posvel(
                        std::array::from_fn(|i| start[i] + u[i] * speed * t),
                        u.map(|x| x * speed),
                    ),
                    "reposition",
                )
            } else {
                (posvel(home, [0.0; 3]), "reposition")
            }
        }));
        let end = Instant::now() + Duration::from_secs_f64(f64::from(dur) + 30.0);
        let mut steady_since: Option<Instant> = None;
        while Instant::now() < end {
            std::thread::sleep(Duration::from_millis(50));
            let n = self.now();
            let e = (n.p[0] - home[0]).hypot(n.p[1] - home[1]);
            let ok = e < 0.2 && n.v[0].hypot(n.v[1]) < 0.05 && (n.p[2] - home[2]).abs() < 0.2;
            match (ok, steady_since) {
                (true, None) => steady_since = Some(Instant::now()),
                (true, Some(s)) if s.elapsed() > Duration::from_secs(3) => return,
                (false, _) => steady_since = None,
                _ => {}
            }
        }
        eprintln!("warning: not steady at the hover point after the reposition timeout");
    }

    /// Runs one experiment of `secs` from a steady hover and returns its CSV.
    fn experiment(&self, name: &str, secs: f64, prog: Gen) -> String {
        self.reposition();
        let mark = self.c.mark();
        self.st.lock().unwrap().log.clear();
        let t0 = self.run(prog);
        eprintln!("experiment {name}: {secs} s");
        std::thread::sleep(Duration::from_secs_f64(secs));
        // Hold where the vehicle is while the data are collected.
        let here = self.now().p;
        let t_end = self.run(Box::new(move |_, _| (posvel(here, [0.0; 3]), "hold")));
        let sps: Vec<SpRow> = std::mem::take(&mut self.st.lock().unwrap().log)
            .into_iter()
            .filter(|r| r.at >= t0 && r.at < t_end)
            .collect();
        let samples: Vec<(Instant, LOCAL_POSITION_NED_DATA)> = self
            .c
            .since(mark)
            .into_iter()
            .filter(|r| r.at >= t0 && r.at < t_end)
            .filter_map(|r| match r.msg {
                MavMessage::LOCAL_POSITION_NED(l) => Some((r.at, l)),
                _ => None,
            })
            .collect();
        csv(t0, &sps, &samples)
    }
}

fn ms(t0: Instant, at: Instant) -> i64 {
    at.duration_since(t0).as_millis() as i64
}

fn num(x: f32) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        String::new()
    }
}

fn csv(t0: Instant, sps: &[SpRow], samples: &[(Instant, LOCAL_POSITION_NED_DATA)]) -> String {
    // Autopilot clock = host clock + offset; the smallest boot - host difference is the sample
    // that arrived quickest.
    let offset = samples
        .iter()
        .map(|(at, l)| i64::from(l.time_boot_ms) - ms(t0, *at))
        .max()
        .unwrap_or(0);
    // Label samples with the phase of the latest set-point sent before them.
    let mut out = String::from("kind,seg,host_ms,boot_ms,mask,x,y,z,vx,vy,vz\n");
    let mut rows: Vec<(Instant, String)> = Vec::new();
    for r in sps {
        let h = ms(t0, r.at);
        let line = format!(
            "sp,{},{},{},{},{},{},{},{},{},{}\n",
            r.seg,
            h,
            h + offset,
            r.sp.mask,
            num(r.sp.p[0]),
            num(r.sp.p[1]),
            num(r.sp.p[2]),
            num(r.sp.v[0]),
            num(r.sp.v[1]),
            num(r.sp.v[2]),
        );
        rows.push((r.at, line));
    }
    for (at, l) in samples {
        let seg = sps
            .iter()
            .rev()
            .find(|r| r.at <= *at)
            .map_or("start", |r| r.seg);
        let line = format!(
            "pos,{},{},{},,{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}\n",
            seg,
            ms(t0, *at),
            l.time_boot_ms,
            l.x,
            l.y,
            l.z,
            l.vx,
            l.vy,
            l.vz
        );
        rows.push((*at, line));
    }
    rows.sort_by_key(|r| r.0);
    for (_, l) in rows {
        out.push_str(&l);
    }
    out
}

/// Reads one parameter (PARAM_REQUEST_READ), formatted; PX4 sends integers bit-cast into the
/// float.
fn read_param(c: &Client, name: &str) -> Option<String> {
    for _ in 0..3 {
        let mark = c.mark();
        c.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: c.target.system_id,
            target_component: 1,
            param_id: name.into(),
        }));
        let got = c.wait_for(mark, 1.0, |m| {
            matches!(m, MavMessage::PARAM_VALUE(p) if p.param_id.to_str().is_ok_and(|s| s == name))
        });
        if let Some(r) = got {
            let MavMessage::PARAM_VALUE(p) = r.msg else {
                unreachable!()
            };
            let int = matches!(
                p.param_type,
                MavParamType::MAV_PARAM_TYPE_INT32
                    | MavParamType::MAV_PARAM_TYPE_UINT32
                    | MavParamType::MAV_PARAM_TYPE_INT16
                    | MavParamType::MAV_PARAM_TYPE_UINT16
                    | MavParamType::MAV_PARAM_TYPE_INT8
                    | MavParamType::MAV_PARAM_TYPE_UINT8
            );
            return Some(if int && c.flavour() == Flavour::Px4 {
                (p.param_value.to_bits() as i32).to_string()
            } else {
                p.param_value.to_string()
            });
        }
    }
    None
}

const PX4_PARAMS: &[&str] = &[
    "MPC_ACC_HOR",
    "MPC_ACC_HOR_MAX",
    "MPC_JERK_AUTO",
    "MPC_JERK_MAX",
    "MPC_XY_P",
    "MPC_XY_VEL_P_ACC",
    "MPC_XY_VEL_I_ACC",
    "MPC_XY_VEL_D_ACC",
    "MPC_XY_VEL_MAX",
    "MPC_XY_CRUISE",
    "MPC_XY_ERR_MAX",
    "MPC_TILTMAX_AIR",
    "MPC_Z_P",
    "MPC_Z_VEL_P_ACC",
    "MPC_Z_VEL_I_ACC",
    "MPC_Z_VEL_D_ACC",
    "MPC_Z_VEL_MAX_UP",
    "MPC_Z_VEL_MAX_DN",
    "MPC_ACC_UP_MAX",
    "MPC_ACC_DOWN_MAX",
    "MPC_THR_HOVER",
    "MPC_POS_MODE",
    "MC_ROLL_P",
    "MC_ROLLRATE_P",
    "COM_OF_LOSS_T",
    "SIH_MASS",
    "SIH_KDV",
    "SIH_KDW",
];

const ARDUPILOT_PARAMS: &[&str] = &[
    "PSC_POSXY_P",
    "PSC_VELXY_P",
    "PSC_VELXY_I",
    "PSC_VELXY_D",
    "PSC_VELXY_FLTE",
    "PSC_VELXY_FLTD",
    "PSC_JERK_XY",
    "PSC_POSZ_P",
    "PSC_VELZ_P",
    "PSC_ACCZ_P",
    "PSC_JERK_Z",
    "PSC_ANGLE_MAX",
    "WPNAV_ACCEL",
    "WPNAV_ACCEL_Z",
    "WPNAV_SPEED",
    "WPNAV_SPEED_UP",
    "WPNAV_SPEED_DN",
    "WPNAV_RADIUS",
    "ANGLE_MAX",
    "ATC_ACCEL_R_MAX",
    "ATC_ACCEL_P_MAX",
    "ATC_INPUT_TC",
    "ATC_ANG_RLL_P",
    "GUID_TIMEOUT",
    "GUID_OPTIONS",
    "WP_YAW_BEHAVIOR",
    "SCHED_LOOP_RATE",
    "SIM_WIND_SPD",
];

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

fn main() -> std::process::ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("identify: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    let c = Client::connect(Target {
        flavour: args.flavour,
        listen: SocketAddr::from(([0, 0, 0, 0], args.listen)),
        send: args.send,
        system_id: args.sysid,
        speed: 1.0,
        external: true,
    });
    if !c.wait_peer(60.0) {
        eprintln!("identify: nothing heard on port {}", args.listen);
        return std::process::ExitCode::FAILURE;
    }
    c.start_heartbeats();
    std::fs::create_dir_all(&args.out).expect("create the output directory");
    let st = Mutex::new(Stream {
        prog: None,
        t0: Instant::now(),
        log: Vec::new(),
        stop: false,
    });
    let ok = std::thread::scope(|s| {
        s.spawn(|| stream_loop(&c, &st));
        let r = fly(&c, &st, &args);
        if r.is_err() && c.armed() {
            let _ = c.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
        }
        st.lock().unwrap().stop = true;
        r
    });
    match ok {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("identify: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn fly(c: &Client, st: &Mutex<Stream>, args: &Args) -> Result<(), String> {
    let fl = args.flavour;
    let name = fl.name();
    // Parameters first: they are independent of the flight.
    let names = match fl {
        Flavour::Px4 => PX4_PARAMS,
        Flavour::ArduPilot => ARDUPILOT_PARAMS,
    };
    let mut params = String::from("name,value\n");
    for n in names {
        match read_param(c, n) {
            Some(v) => {
                eprintln!("param {n} = {v}");
                let _ = writeln!(params, "{n},{v}");
            }
            None => {
                eprintln!("param {n}: no answer");
                let _ = writeln!(params, "{n},");
            }
        }
    }
    std::fs::write(args.out.join(format!("{name}-params.csv")), params)
        .map_err(|e| e.to_string())?;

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

    let alt = args.alt;
    let z_t = -alt;
    let ground = c.last_position().unwrap();
    let home = [ground.x, ground.y, z_t];
    let f = Flight { c, st, home };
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

    for (exp, secs, prog) in experiments(home) {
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
        let text = f.experiment(exp, secs, prog);
        let path = args.out.join(format!("{name}-{exp}.csv"));
        std::fs::write(&path, text).map_err(|e| e.to_string())?;
        eprintln!("wrote {}", path.display());
    }
    f.reposition();

    eprintln!("landing");
    let r = c.command(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
    eprintln!("NAV_LAND: {r:?}");
    st.lock().unwrap().prog = None;
    if !wait_until(90.0, || !c.armed()) {
        eprintln!("still armed after landing: disarming");
        let _ = c.arm(false);
    }
    eprintln!("disarmed");
    Ok(())
}

/// The experiments: name, duration (s) and set-point program, each from a hover at `home`.
fn experiments(home: [f32; 3]) -> Vec<(&'static str, f64, Gen)> {
    let z_t = home[2];
    let step = |v: f32| -> Gen {
        Box::new(move |t, n| match t {
            t if t < 2.0 => (vel(0.0, 0.0, z_t, n), "hover"),
            t if t < 7.0 => (vel(v, 0.0, z_t, n), "step"),
            _ => (vel(0.0, 0.0, z_t, n), "stop"),
        })
    };
    let reversal: Gen = Box::new(move |t, n| match t {
        t if t < 2.0 => (vel(0.0, 0.0, z_t, n), "hover"),
        t if t < 6.0 => (vel(0.0, 2.0, z_t, n), "east"),
        t if t < 10.0 => (vel(0.0, -2.0, z_t, n), "west"),
        _ => (vel(0.0, 0.0, z_t, n), "stop"),
    });
    // 1 m/s north; lateral sine of 1 m/s: 3 periods of 4 s, 5 of 2 s, 6 of 1 s.
    let sine: Gen = Box::new(move |t, n| {
        let s = |t0: f64, period: f64| (2.0 * PI * ((t - t0) / period) as f32).sin();
        match t {
            t if t < 2.0 => (vel(0.0, 0.0, z_t, n), "hover"),
            t if t < 5.0 => (vel(1.0, 0.0, z_t, n), "cruise"),
            t if t < 17.0 => (vel(1.0, s(5.0, 4.0), z_t, n), "sine4"),
            t if t < 27.0 => (vel(1.0, s(17.0, 2.0), z_t, n), "sine2"),
            t if t < 33.0 => (vel(1.0, s(27.0, 1.0), z_t, n), "sine1"),
            t if t < 35.0 => (vel(1.0, 0.0, z_t, n), "cruise2"),
            _ => (vel(0.0, 0.0, z_t, n), "stop"),
        }
    });
    // Position + velocity: a reference cruising 1.5 m/s north from t = 2 s, stepping 0.5 m
    // east at 14 s, stopping at 20 s.
    let cruise: Gen = Box::new(move |t, _| {
        let t = t as f32;
        let north = |t: f32| home[0] + 1.5 * (t.min(20.0) - 2.0).max(0.0);
        let east = home[1] + if t >= 14.0 { 0.5 } else { 0.0 };
        let v = if (2.0..20.0).contains(&t) { 1.5 } else { 0.0 };
        let seg = match t {
            t if t < 2.0 => "hover",
            t if t < 14.0 => "cruise",
            t if t < 20.0 => "lat_step",
            _ => "stop",
        };
        (posvel([north(t), east, z_t], [v, 0.0, 0.0]), seg)
    });
    // Position + velocity: +2 m/s east for 4 s, -2 m/s for 4 s, then hold; the position is the
    // integral of the velocity.
    let moving_reversal: Gen = Box::new(move |t, _| {
        let t = t as f32;
        let (east, v, seg) = match t {
            t if t < 2.0 => (0.0, 0.0, "hover"),
            t if t < 6.0 => (2.0 * (t - 2.0), 2.0, "east"),
            t if t < 10.0 => (8.0 - 2.0 * (t - 6.0), -2.0, "west"),
            _ => (0.0, 0.0, "stop"),
        };
        (posvel([home[0], home[1] + east, z_t], [0.0, v, 0.0]), seg)
    });
    let pos_steps: Gen = Box::new(move |t, _| {
        let (dn, de, seg) = match t {
            t if t < 2.0 => (0.0, 0.0, "hover"),
            t if t < 9.0 => (1.0, 0.0, "north"),
            t if t < 16.0 => (1.0, 1.0, "east"),
            _ => (0.0, 0.0, "back"),
        };
        (pos([home[0] + dn, home[1] + de, z_t]), seg)
    });
    vec![
        ("a1", 13.0, step(1.0)),
        ("a2", 13.0, step(2.0)),
        ("b", 16.0, reversal),
        ("c", 40.0, sine),
        ("d1", 27.0, cruise),
        ("d2", 16.0, moving_reversal),
        ("e", 23.0, pos_steps),
    ]
}
