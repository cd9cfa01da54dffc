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

mod args;
mod csv;
mod experiments;
mod flight;
mod params;
mod session;
mod setpoints;
mod stream;

use integration_tests::sitl_client::{Client, Target};
use mavlink::dialects::ardupilotmega::MavCmd;
use std::net::SocketAddr;
use std::sync::Mutex;
use stream::{Stream, stream_loop};

fn main() -> std::process::ExitCode {
    let args = match args::parse_args() {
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
    let st = Mutex::new(Stream::new());
    let ok = std::thread::scope(|s| {
        s.spawn(|| stream_loop(&c, &st));
        let r = session::fly(&c, &st, &args);
        // Whatever went wrong, do not leave the vehicle in the air.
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
