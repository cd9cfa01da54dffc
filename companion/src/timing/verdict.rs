//! A soak's verdict: each threshold of `[soak]` judged over the run's windows, passed or
//! failed, with its worst offender and when, and the first failure.

use super::{RunTiming, WindowReport};
use proto::scenario::Soak;
use serde::{Deserialize, Serialize};

/// One value of one sender at one time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Offence {
    pub value: f64,
    pub source: String,
    pub at_s: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// e.g. `min_rate LOCAL_POSITION_NED`, `max_gap HEARTBEAT`, `max_loss`, `latency_p99`.
    pub name: String,
    pub limit: f64,
    pub unit: String,
    /// Stream windows (or vehicles, for the latency) judged, and how many failed.
    pub judged: u64,
    pub failures: u64,
    pub pass: bool,
    /// The value furthest on the wrong side (or nearest to it, when all pass).
    pub worst: Option<Offence>,
    pub first_failure: Option<Offence>,
    pub note: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub pass: bool,
    /// Windows that lay wholly in the judged part of the run.
    pub windows_judged: u64,
    pub checks: Vec<Check>,
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    MinRate(u32),
    MaxGap(u32),
    Loss,
    Latency,
}

struct Acc {
    kind: Kind,
    check: Check,
}

impl Acc {
    fn new(kind: Kind, name: String, limit: f64, unit: &str) -> Self {
        Self {
            kind,
            check: Check {
                name,
                limit,
                unit: unit.into(),
                judged: 0,
                failures: 0,
                pass: true,
                worst: None,
                first_failure: None,
                note: None,
            },
        }
    }

    /// Judges one value: for a minimum rate lower is worse, for the rest higher.
    fn judge(&mut self, value: f64, source: impl FnOnce() -> String, at_s: f64) {
        let c = &mut self.check;
        let low_bad = matches!(self.kind, Kind::MinRate(_));
        let fails = if low_bad {
            value < c.limit
        } else {
            value > c.limit
        };
        let worse = c.worst.as_ref().is_none_or(|w| {
            if low_bad {
                value < w.value
            } else {
                value > w.value
            }
        });
        c.judged += 1;
        if !fails && !worse {
            return;
        }
        let o = Offence {
            value,
            source: source(),
            at_s,
        };
        if fails {
            c.failures += 1;
            c.pass = false;
            if c.first_failure.is_none() {
                c.first_failure = Some(o.clone());
            }
        }
        if worse {
            c.worst = Some(o);
        }
    }
}

/// Builds the verdict window by window.
pub struct Judge {
    accs: Vec<Acc>,
    windows: u64,
    latency: bool,
}

impl Judge {
    /// `latency`: whether telemetry-to-set-point latency is judged (not when the flight clock
    /// is virtual and latency is not wall time).
    pub fn new(soak: &Soak, latency: bool) -> Self {
        let mut accs = Vec::new();
        for r in &soak.streams {
            if let Some(hz) = r.min_rate_hz {
                accs.push(Acc::new(
                    Kind::MinRate(r.id),
                    format!("min_rate {}", r.name),
                    hz,
                    "Hz",
                ));
            }
            if let Some(g) = r.max_gap {
                accs.push(Acc::new(
                    Kind::MaxGap(r.id),
                    format!("max_gap {}", r.name),
                    g.as_secs_f64() * 1e3,
                    "ms",
                ));
            }
        }
        accs.push(Acc::new(
            Kind::Loss,
            "max_loss".into(),
            soak.max_loss,
            "fraction",
        ));
        accs.push(Acc::new(
            Kind::Latency,
            "latency_p99".into(),
            soak.latency_p99.as_secs_f64() * 1e3,
            "ms",
        ));
        Self {
            accs,
            windows: 0,
            latency,
        }
    }

    pub fn window(&mut self, w: &WindowReport) {
        if !w.checked {
            return;
        }
        self.windows += 1;
        for s in &w.sources {
            let who = || s.name.clone();
            for a in &mut self.accs {
                match a.kind {
                    Kind::Loss => a.judge(s.loss, who, w.start_s),
                    Kind::MinRate(id) => {
                        for st in s.streams.iter().filter(|st| st.id == id && st.due) {
                            a.judge(st.rate_hz, || format!("{} {}", who(), st.name), w.start_s);
                        }
                    }
                    Kind::MaxGap(id) => {
                        for st in s.streams.iter().filter(|st| st.id == id) {
                            if st.due || st.count > 0 {
                                let src = || format!("{} {}", who(), st.name);
                                a.judge(st.max_gap_ms, src, st.max_gap_at_s);
                            }
                        }
                    }
                    Kind::Latency => {}
                }
            }
        }
    }

    pub fn finish(mut self, run: &RunTiming) -> Verdict {
        for a in &mut self.accs {
            if a.kind != Kind::Latency {
                continue;
            }
            if !self.latency {
                a.check.note = Some(
                    "not judged: the flight clock was not wall time (lock-step or in memory)"
                        .into(),
                );
                continue;
            }
            for s in run.setpoints.iter().filter(|s| s.latency_ms.count > 0) {
                let who = || format!("set-points to system {}", s.system_id);
                a.judge(s.latency_ms.p99, who, run.end_s);
            }
        }
        for a in &mut self.accs {
            if a.check.judged == 0 && a.check.note.is_none() {
                a.check.note = Some("nothing to judge".into());
            }
        }
        let checks: Vec<Check> = self.accs.into_iter().map(|a| a.check).collect();
        Verdict {
            pass: self.windows > 0 && checks.iter().all(|c| c.pass),
            windows_judged: self.windows,
            checks,
        }
    }
}

impl Verdict {
    /// One line per check, for the terminal.
    pub fn lines(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.windows_judged == 0 {
            out.push("FAIL no full window lay in the judged part of the run".into());
        }
        for c in &self.checks {
            let state = if c.pass { "pass" } else { "FAIL" };
            let mut l = format!("{state} {} (limit {} {})", c.name, c.limit, c.unit);
            if let Some(w) = &c.worst {
                l.push_str(&format!(
                    ": worst {:.4} {} by {} at {:.1} s",
                    w.value, c.unit, w.source, w.at_s
                ));
            }
            if !c.pass {
                l.push_str(&format!("; {} of {} failed", c.failures, c.judged));
                if let Some(f) = &c.first_failure {
                    l.push_str(&format!(", first by {} at {:.1} s", f.source, f.at_s));
                }
            }
            if let Some(n) = &c.note {
                l.push_str(&format!(" ({n})"));
            }
            out.push(l);
        }
        out
    }
}
