//! Where a run's windows go as they close: a line of timing.jsonl each (with the process's
//! resident memory), the verdict's judge, and the figures of the progress line. Shared by
//! the flight record and the monitor.

use super::verdict::{Judge, Verdict};
use super::{RunTiming, WindowReport};
use anyhow::{Context, Result};
use proto::scenario::Soak;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Resident memory of this process (KiB), where the OS tells it.
pub fn rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4)
}

/// CPU time this process has used (user, system; s), where the OS tells it.
pub fn cpu_seconds() -> Option<(f64, f64)> {
    cpu_seconds_of("/proc/self/stat")
}

/// CPU time the calling thread has used (user, system; s).
pub fn thread_cpu_seconds() -> Option<(f64, f64)> {
    cpu_seconds_of("/proc/thread-self/stat")
}

/// Fields 14 and 15 of stat(5). Linux reports them in USER_HZ ticks, 100 per second on every
/// architecture it runs on.
fn cpu_seconds_of(stat: &str) -> Option<(f64, f64)> {
    let s = std::fs::read_to_string(stat).ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = s.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |k: usize| f.get(k)?.parse::<f64>().ok().map(|t| t / 100.0);
    Some((tick(11)?, tick(12)?))
}

/// The latest figures for a progress line.
#[derive(Clone, Debug, Default)]
pub struct Progress {
    pub t_s: f64,
    /// A soak's legs flown.
    pub legs: u64,
    /// Lowest rate of a judged stream in the last window: (Hz, who).
    pub worst_rate: Option<(f64, String)>,
    /// Longest gap of any judged stream so far (ms).
    pub longest_gap_ms: f64,
    /// Highest telemetry-to-set-point p99 in the last window (ms).
    pub latency_p99_ms: f64,
    pub rss_kib: Option<u64>,
}

impl Progress {
    pub fn line(&self) -> String {
        let laps = match self.legs {
            0 => String::new(),
            l => format!("  laps {:.1}", l as f64 / 2.0),
        };
        let rate = match &self.worst_rate {
            Some((hz, who)) => format!("{hz:.1} Hz ({who})"),
            None => "-".into(),
        };
        format!(
            "t {:.0} s{laps}  worst rate {rate}  longest gap {:.0} ms  latency p99 {:.2} ms  rss {} KiB",
            self.t_s,
            self.longest_gap_ms,
            self.latency_p99_ms,
            self.rss_kib.map_or("-".into(), |k| k.to_string())
        )
    }

    fn window(&mut self, w: &WindowReport, soak: &Soak) {
        self.t_s = w.end_s;
        self.rss_kib = w.rss_kib;
        self.worst_rate = None;
        for s in &w.sources {
            for st in &s.streams {
                let Some(rule) = soak.rule(st.id) else {
                    continue;
                };
                let lower = self
                    .worst_rate
                    .as_ref()
                    .is_none_or(|(r, _)| st.rate_hz < *r);
                if rule.min_rate_hz.is_some() && st.due && lower {
                    self.worst_rate = Some((st.rate_hz, format!("{} {}", s.name, st.name)));
                }
                if rule.max_gap.is_some() {
                    self.longest_gap_ms = self.longest_gap_ms.max(st.max_gap_ms);
                }
            }
        }
        self.latency_p99_ms = w
            .setpoints
            .iter()
            .map(|s| s.latency_ms.p99)
            .fold(0.0, f64::max);
    }
}

pub struct WindowLog {
    jsonl: BufWriter<File>,
    judge: Option<Judge>,
    soak: Soak,
    pub progress: Progress,
}

impl WindowLog {
    /// `judge`: build a verdict (`latency`: judging the telemetry-to-set-point latency).
    pub fn create(dir: &Path, soak: &Soak, judge: Option<bool>) -> Result<Self> {
        let path = dir.join("timing.jsonl");
        let f = File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        Ok(Self {
            jsonl: BufWriter::new(f),
            judge: judge.map(|latency| Judge::new(soak, latency)),
            soak: soak.clone(),
            progress: Progress::default(),
        })
    }

    pub fn window(&mut self, mut w: WindowReport) -> Result<()> {
        w.rss_kib = rss_kib();
        serde_json::to_writer(&mut self.jsonl, &w)?;
        self.jsonl
            .write_all(b"\n")
            .context("cannot write timing.jsonl")?;
        if let Some(j) = &mut self.judge {
            j.window(&w);
        }
        self.progress.window(&w, &self.soak);
        Ok(())
    }

    /// Flushes timing.jsonl; the verdict, if one was asked for.
    pub fn finish(&mut self, run: &RunTiming) -> Result<Option<Verdict>> {
        self.jsonl.flush().context("cannot write timing.jsonl")?;
        Ok(self.judge.take().map(|j| j.finish(run)))
    }
}
