//! Flying the experiments: back to the hover point, then one program while the telemetry is
//! recorded.

use crate::csv::csv;
use crate::setpoints::{Gen, Now, posvel};
use crate::stream::{SpRow, Stream};
use integration_tests::sitl_client::Client;
use mavlink::dialects::ardupilotmega::*;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The vehicle in the air, hovering at `home` between experiments.
pub struct Flight<'a> {
    pub c: &'a Client,
    pub st: &'a Mutex<Stream>,
    /// Hover point (NED) the experiments start from.
    pub home: [f32; 3],
}

impl Flight<'_> {
    /// Switches the stream to `prog`; returns when it started.
    pub fn run(&self, prog: Gen) -> Instant {
        let mut s = self.st.lock().unwrap();
        s.prog = Some(prog);
        s.t0 = Instant::now();
        s.t0
    }

    /// The latest sample.
    pub fn now(&self) -> Now {
        Now::of(&self.c.last_position().expect("telemetry"))
    }

    /// Flies back to the hover point along a reference moving at 2 m/s and waits until the
    /// vehicle is steady there (horizontal speed < 0.05 m/s, within 0.2 m, for 3 s).
    pub fn reposition(&self) {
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
    pub fn experiment(&self, name: &str, secs: f64, prog: Gen) -> String {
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
