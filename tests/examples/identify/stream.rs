//! The set-point stream: one thread sends the current program's set-points at a fixed rate,
//! and logs them, while the flight swaps programs.

use crate::setpoints::{Gen, Now, Sp, message};
use integration_tests::sitl_client::Client;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Set-point rate (Hz).
pub const RATE: f64 = 50.0;

/// A set-point as sent, with its phase.
pub struct SpRow {
    pub at: Instant,
    pub seg: &'static str,
    pub sp: Sp,
}

/// Shared between the sending thread and the flight.
pub struct Stream {
    /// The program being sent; none, nothing is sent.
    pub prog: Option<Gen>,
    /// When it started.
    pub t0: Instant,
    /// Every set-point sent, until the flight takes it.
    pub log: Vec<SpRow>,
    /// Ends the sending thread.
    pub stop: bool,
}

impl Stream {
    pub fn new() -> Stream {
        Stream {
            prog: None,
            t0: Instant::now(),
            log: Vec::new(),
            stop: false,
        }
    }
}

/// Sends the current program's set-points at [`RATE`] until told to stop.
pub fn stream_loop(c: &Client, st: &Mutex<Stream>) {
    let period = Duration::from_secs_f64(1.0 / RATE);
    let mut next = Instant::now();
    loop {
        {
            let mut s = st.lock().unwrap();
            if s.stop {
                return;
            }
            if let Some(l) = c.last_position() {
                let now = Now::of(&l);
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
