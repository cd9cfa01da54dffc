//! timing.jsonl and timing.json read back for the timing figures and the verdict table. Only
//! flights and soaks leave them, so a run directory without timing.jsonl (or with an empty
//! one) reports exactly as before; one that has them must have both whole, or the report
//! names the file at fault instead of drawing half a picture.

use super::ReportError;
use crate::timing::stream::StreamWindow;
use crate::timing::verdict::{Check, Verdict};
use crate::timing::{RunTiming, SourceKey, SourceWindow, WindowReport};
use serde::Deserialize;
use std::ops::Range;
use std::path::{Path, PathBuf};

pub const TIMING_JSONL: &str = "timing.jsonl";
pub const TIMING_JSON: &str = "timing.json";
/// LOCAL_POSITION_NED: the telemetry the controller steers by, so the stream whose timing
/// the figures show.
pub const POSITION_ID: u32 = 32;
pub const POSITION_NAME: &str = "LOCAL_POSITION_NED";

/// The keys of timing.json the report draws; the rest (wire, routing, vehicles) are left to
/// readers of the file.
#[derive(Deserialize)]
struct TimingJson {
    run: RunTiming,
    #[serde(default)]
    verdict: Option<Verdict>,
    #[serde(default)]
    clock: Option<String>,
}

/// A run's message timing: every window, the run, and a soak's verdict.
#[derive(Clone, Debug)]
pub struct TimingData {
    pub windows: Vec<WindowReport>,
    pub run: RunTiming,
    /// `None` for a flight, which is not judged.
    pub verdict: Option<Verdict>,
    /// The flight clock ("wall", "sim", "virtual"), if timing.json says.
    pub clock: Option<String>,
    /// Every sender of any window in order of first appearance, with its name in the last
    /// window that has it: one colour and one row per sender in every figure.
    pub sources: Vec<(SourceKey, String)>,
}

impl TimingData {
    /// Reads the timing files of `dir`: `None` when timing.jsonl is absent or has no window.
    pub fn load(dir: &Path) -> Result<Option<Self>, ReportError> {
        let jsonl = dir.join(TIMING_JSONL);
        let text = match std::fs::read_to_string(&jsonl) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(ReportError::Read {
                    path: jsonl,
                    source,
                });
            }
        };
        let windows = parse_windows(&jsonl, &text)?;
        if windows.is_empty() {
            return Ok(None);
        }
        let json = dir.join(TIMING_JSON);
        let text = std::fs::read_to_string(&json).map_err(|source| ReportError::Read {
            path: json.clone(),
            source,
        })?;
        let file: TimingJson = serde_json::from_str(&text).map_err(|e| ReportError::Parse {
            path: json.clone(),
            line: e.line(),
            message: format!("not the timing of a run: {e}"),
        })?;
        let sources = sources(&windows);
        Ok(Some(Self {
            windows,
            run: file.run,
            verdict: file.verdict,
            clock: file.clock,
            sources,
        }))
    }

    /// The verdict's check called `name` (e.g. `max_loss`), if the run was judged on it.
    pub fn check(&self, name: &str) -> Option<&Check> {
        self.verdict
            .as_ref()?
            .checks
            .iter()
            .find(|c| c.name == name)
    }

    /// Where sender `key` is in [`TimingData::sources`].
    pub fn source_index(&self, key: SourceKey) -> Option<usize> {
        self.sources.iter().position(|(k, _)| *k == key)
    }

    /// The colour index of the vehicle with `system_id`: the first sender with that id, so
    /// a vehicle's set-points share its telemetry's colour.
    pub fn system_index(&self, system_id: u8) -> Option<usize> {
        self.sources
            .iter()
            .position(|(k, _)| k.system_id == system_id)
    }

    /// From the first window's start to the last one's end.
    pub fn time_range(&self) -> Range<f64> {
        let t0 = self
            .windows
            .iter()
            .map(|w| w.start_s)
            .fold(f64::INFINITY, f64::min);
        let t1 = self
            .windows
            .iter()
            .map(|w| w.end_s)
            .fold(f64::NEG_INFINITY, f64::max);
        if t0.is_finite() && t1 > t0 {
            t0..t1
        } else {
            let t0 = if t0.is_finite() { t0 } else { 0.0 };
            t0..t0 + 1.0
        }
    }

    /// The windows a soak did not judge (start-up, the last partial one), to shade them; none
    /// for a flight, where nothing is judged and shading everything would say nothing.
    pub fn unjudged(&self) -> Vec<Range<f64>> {
        if self.verdict.is_none() {
            return Vec::new();
        }
        self.windows
            .iter()
            .filter(|w| !w.checked)
            .map(|w| w.start_s..w.end_s)
            .collect()
    }

    /// Whether any window timed a set-point's latency (not so on a virtual clock).
    pub fn has_latency(&self) -> bool {
        self.windows
            .iter()
            .any(|w| w.setpoints.iter().any(|s| s.latency_ms.count > 0))
    }

    pub fn gap_count(&self) -> u64 {
        self.run.gaps.len() as u64 + self.run.gaps_not_logged
    }
}

/// The LOCAL_POSITION_NED stream of one sender's window, if it was heard by then.
pub fn position(s: &SourceWindow) -> Option<&StreamWindow> {
    s.streams.iter().find(|st| st.id == POSITION_ID)
}

/// One window per non-blank line; a line that is not a whole window is an error naming the
/// file and line (a run cut off mid-write leaves one).
fn parse_windows(path: &Path, text: &str) -> Result<Vec<WindowReport>, ReportError> {
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let w = serde_json::from_str(line).map_err(|e| bad_line(path, k + 1, &e))?;
        out.push(w);
    }
    Ok(out)
}

/// serde's message without its "at line 1" (each window is a line of its own).
fn bad_line(path: &Path, line: usize, e: &serde_json::Error) -> ReportError {
    let text = e.to_string();
    let what = text
        .rsplit_once(" at line ")
        .map_or(text.as_str(), |(m, _)| m);
    ReportError::Parse {
        path: PathBuf::from(path),
        line,
        message: format!("not a timing window: {what} (column {})", e.column()),
    }
}

fn sources(windows: &[WindowReport]) -> Vec<(SourceKey, String)> {
    let mut out: Vec<(SourceKey, String)> = Vec::new();
    for s in windows.iter().flat_map(|w| &w.sources) {
        match out.iter_mut().find(|(k, _)| *k == s.key) {
            Some(entry) => entry.1.clone_from(&s.name),
            None => out.push((s.key, s.name.clone())),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory, removed when the test ends.
    fn dir(name: &str) -> tempfile::TempDir {
        tempfile::Builder::new()
            .prefix(&format!("report-timing-{name}-"))
            .tempdir()
            .unwrap()
    }

    const WINDOW: &str = r#"{"index":0,"start_s":0.0,"end_s":10.0,"checked":true,"rss_kib":100,"sources":[{"link":0,"system_id":1,"component_id":1,"name":"system 1","frames":10,"lost":0,"duplicates":0,"late":0,"loss":0.0,"streams":[]}],"setpoints":[]}"#;
    const RUN: &str = r#"{"window_s":10.0,"windows":1,"end_s":10.0,"sources":[],"untracked_frames":0,"setpoints":[],"gaps":[],"gaps_not_logged":0}"#;

    #[test]
    fn no_or_empty_timing_jsonl_is_no_timing() {
        let t = dir("none");
        let d = t.path();
        assert!(TimingData::load(d).unwrap().is_none());
        std::fs::write(d.join(TIMING_JSONL), "\n").unwrap();
        assert!(TimingData::load(d).unwrap().is_none());
    }

    #[test]
    fn a_whole_pair_of_files_loads_with_or_without_a_verdict() {
        let t = dir("whole");
        let d = t.path();
        std::fs::write(d.join(TIMING_JSONL), format!("{WINDOW}\n{WINDOW}\n")).unwrap();
        let json = format!(r#"{{"clock":"virtual","wire":{{}},"run":{RUN},"verdict":null}}"#);
        std::fs::write(d.join(TIMING_JSON), json).unwrap();
        let t = TimingData::load(d).unwrap().unwrap();
        assert_eq!(t.windows.len(), 2);
        assert!(t.verdict.is_none() && t.unjudged().is_empty());
        assert_eq!(t.sources.len(), 1);
        assert_eq!(t.clock.as_deref(), Some("virtual"));
        assert_eq!(t.time_range(), 0.0..10.0);
    }

    #[test]
    fn a_cut_off_line_or_a_bad_timing_json_is_named() {
        let t = dir("bad");
        let d = t.path();
        let cut = &WINDOW[..WINDOW.len() / 2];
        std::fs::write(d.join(TIMING_JSONL), format!("{WINDOW}\n{cut}\n")).unwrap();
        let e = TimingData::load(d).unwrap_err().to_string();
        assert!(e.contains(TIMING_JSONL) && e.contains(":2:"), "{e}");
        assert!(!e.contains("at line"), "{e}");

        std::fs::write(d.join(TIMING_JSONL), format!("{WINDOW}\n")).unwrap();
        let e = TimingData::load(d).unwrap_err().to_string();
        assert!(e.contains(TIMING_JSON) && e.contains("cannot read"), "{e}");
        std::fs::write(d.join(TIMING_JSON), r#"{"run":{"windows":3}}"#).unwrap();
        let e = TimingData::load(d).unwrap_err().to_string();
        assert!(
            e.contains(TIMING_JSON) && e.contains("missing field"),
            "{e}"
        );
    }
}
