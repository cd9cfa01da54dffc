//! The candidate models under the parameter names of the command line and the report.
//!
//! A model is the bundled simulator's horizontal response (`sitl_sim::vehicle::response`),
//! so that what is fitted here is what the simulator flies, plus the speed limit, which the
//! simulator takes from the vehicle's configuration rather than from the response.

use sitl_sim::vehicle::response::Response;

pub const INF: f64 = f64::INFINITY;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Model {
    pub r: Response,
    /// Horizontal speed limit of the commanded velocity (m/s).
    pub v_max: f64,
}

impl Model {
    /// The bundled SITL's generic first-order model (sitl-sim `ModelParams::default`), the one
    /// it flew when the measurements were made: the baseline of docs/identification.md.
    pub fn sitl_first_order() -> Model {
        Model {
            r: Response::first_order(0.5, 3.0),
            v_max: 10.0,
        }
    }

    /// No delay, shaper, integrator, limit, lag or drag: velocity loop gain 2, position gain 1.
    /// `--eval` starts from this.
    pub const OFF: Model = Model {
        r: Response {
            delay: 0.0,
            kpos: 1.0,
            shape_accel: INF,
            shape_jerk: INF,
            kv: 2.0,
            ki: 0.0,
            a_max: INF,
            lag: 0.0,
            drag: 0.0,
            kt: 0.0,
        },
        v_max: 10.0,
    };

    /// The parameter names, in the order `describe` lists them. `shape_a`, `shape_j` and `tau`
    /// are the response's `shape_accel`, `shape_jerk` and `lag`.
    pub const NAMES: [&'static str; 11] = [
        "delay", "kpos", "v_max", "shape_a", "shape_j", "kv", "ki", "a_max", "tau", "drag", "kt",
    ];

    fn slot(&mut self, k: &str) -> &mut f64 {
        let r = &mut self.r;
        match k {
            "delay" => &mut r.delay,
            "kpos" => &mut r.kpos,
            "v_max" => &mut self.v_max,
            "shape_a" => &mut r.shape_accel,
            "shape_j" => &mut r.shape_jerk,
            "kv" => &mut r.kv,
            "ki" => &mut r.ki,
            "a_max" => &mut r.a_max,
            "tau" => &mut r.lag,
            "drag" => &mut r.drag,
            "kt" => &mut r.kt,
            _ => panic!("no parameter {k}"),
        }
    }

    pub fn get(&self, k: &str) -> f64 {
        let mut m = *self;
        *m.slot(k)
    }

    pub fn set(&mut self, k: &str, v: f64) {
        *self.slot(k) = v;
    }

    /// The parameters that are in use (`off` ones left out: no shaper, zero gains, no limit).
    pub fn describe(&self) -> String {
        Self::NAMES
            .iter()
            .filter(|k| {
                let v = self.get(k);
                match **k {
                    "v_max" => v != 10.0,
                    "delay" | "kpos" | "kv" => true,
                    _ => v != 0.0 && v.is_finite(),
                }
            })
            .map(|k| format!("{k}={}", fmt_param(self.get(k))))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// `name=value,...` (`inf` for no limit) over [`Model::OFF`].
    pub fn parse(s: &str) -> Result<Model, String> {
        let mut m = Model::OFF;
        for kv in s.split(',').filter(|x| !x.is_empty()) {
            let (k, v) = kv.split_once('=').ok_or(format!("bad parameter {kv}"))?;
            if !Model::NAMES.contains(&k) {
                return Err(format!("unknown parameter {k} (known: {:?})", Model::NAMES));
            }
            let v: f64 = if v == "inf" {
                INF
            } else {
                v.parse().map_err(|e| format!("{k}: {e}"))?
            };
            m.set(k, v);
        }
        Ok(m)
    }
}

/// Three decimals at most, trailing zeros dropped.
fn fmt_param(v: f64) -> String {
    if v.is_infinite() {
        "inf".into()
    } else {
        let s = format!("{v:.3}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_owned()
    }
}
