//! Message timing of a run, for `fly`, `soak` and `monitor`: every message id heard from every
//! sender and our set-points to every vehicle, per window (one line of timing.jsonl each) and
//! over the run (timing.json), in fixed-size histograms so a day-long run stays as small as a
//! minute-long one. Pure: times come in with every call; no clock, no IO.

pub mod hist;
pub mod log;
pub mod stream;
pub mod verdict;

use hist::{Figures, Windowed};
use proto::scenario::{Soak, message_name};
use proto::seq::SeqTracker;
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Duration;
use stream::{Gap, Stream, StreamRun, StreamWindow};

/// Senders tracked; frames from more (a flood of forged system ids on a monitored link) are
/// only counted.
pub const MAX_SOURCES: usize = 1024;
/// Message ids tracked per sender (an autopilot sends a few dozen); frames of more are only
/// counted, so forged ids cannot grow the memory.
pub const MAX_STREAMS_PER_SOURCE: usize = 48;
/// Gaps kept, with their times, for the run's timeline; later ones are only counted.
pub const GAP_LOG: usize = 10_000;

/// Who sent a frame: the link (socket) it came in on and its MAVLink system and component.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct SourceKey {
    pub link: usize,
    pub system_id: u8,
    pub component_id: u8,
}

/// How a run's timing is judged and cut.
#[derive(Clone, Debug)]
pub struct TimingConfig {
    pub window: Duration,
    /// A gap of a stream without a fixed limit: an inter-arrival over this many medians.
    pub gap_factor: f64,
    /// Fixed gap limits by message id.
    pub max_gaps: BTreeMap<u32, Duration>,
    /// The control period our set-points should keep (their jitter is |interval - dt|).
    pub dt: Duration,
    /// Streams tracked over all senders (each holds two histograms, about 18 KiB); frames of
    /// further ones are only counted.
    pub max_streams: usize,
}

impl TimingConfig {
    pub fn from_soak(soak: &Soak, dt: f64) -> Self {
        Self {
            window: soak.window,
            gap_factor: soak.gap_factor,
            max_gaps: soak
                .streams
                .iter()
                .filter_map(|r| r.max_gap.map(|g| (r.id, g)))
                .collect(),
            dt: Duration::from_secs_f64(dt),
            max_streams: 2048,
        }
    }
}

struct Source {
    key: SourceKey,
    seq: SeqTracker,
    /// `seq` and `frames` when the window began.
    mark: (SeqTracker, u64),
    frames: u64,
    streams: BTreeMap<u32, Stream>,
}

/// Our set-points to one vehicle.
struct Sent {
    system_id: u8,
    stream: Stream,
    jitter: Windowed,
    latency: Windowed,
}

/// A gap of one stream, for the timeline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GapEvent {
    /// `system S` (with `link L` when there are several), and `set-points to system S`.
    pub source: String,
    pub message: String,
    #[serde(flatten)]
    pub gap: Gap,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SourceWindow {
    #[serde(flatten)]
    pub key: SourceKey,
    /// `system S`, with `(link L)` when two links carry that system id.
    pub name: String,
    pub frames: u64,
    pub lost: u64,
    pub duplicates: u64,
    pub late: u64,
    /// Lost / (received + lost), by sequence number.
    pub loss: f64,
    pub streams: Vec<StreamWindow>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SentWindow {
    pub system_id: u8,
    #[serde(flatten)]
    pub stream: StreamWindow,
    pub jitter_ms: Figures,
    /// Wall time from the telemetry that completed a step to its set-point leaving (ms).
    pub latency_ms: Figures,
}

/// One window: a line of timing.jsonl.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowReport {
    pub index: u64,
    pub start_s: f64,
    pub end_s: f64,
    /// Whether the whole window lay in the judged part of the run (a soak's formation flight).
    pub checked: bool,
    /// Resident memory of the process at the window's end (KiB); the writer fills it in.
    #[serde(default)]
    pub rss_kib: Option<u64>,
    pub sources: Vec<SourceWindow>,
    pub setpoints: Vec<SentWindow>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SourceRun {
    #[serde(flatten)]
    pub key: SourceKey,
    pub name: String,
    pub frames: u64,
    pub seq: SeqTotals,
    pub streams: Vec<StreamRun>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SeqTotals {
    pub lost: u64,
    pub duplicates: u64,
    pub late: u64,
}

impl From<SeqTracker> for SeqTotals {
    fn from(s: SeqTracker) -> Self {
        Self {
            lost: s.lost,
            duplicates: s.duplicates,
            late: s.reordered,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SentRun {
    pub system_id: u8,
    #[serde(flatten)]
    pub stream: StreamRun,
    pub jitter_ms: Figures,
    pub latency_ms: Figures,
    /// The latency histogram, `[upper edge ms, count]` (the intervals' is the stream's).
    pub latency_buckets: Vec<[f64; 2]>,
}

/// The whole run, for timing.json.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunTiming {
    pub window_s: f64,
    pub windows: u64,
    pub end_s: f64,
    pub sources: Vec<SourceRun>,
    /// Frames of senders or message ids beyond the limits, only counted.
    pub untracked_frames: u64,
    pub setpoints: Vec<SentRun>,
    pub gaps: Vec<GapEvent>,
    pub gaps_not_logged: u64,
}

pub struct Timing {
    cfg: TimingConfig,
    sources: Vec<Source>,
    index: FxHashMap<SourceKey, usize>,
    untracked: u64,
    streams: usize,
    sent: Vec<Sent>,
    window_start: Duration,
    windows: u64,
    checking: bool,
    /// Checking was on for all of the open window so far.
    window_checked: bool,
    gaps: Vec<GapEvent>,
    gaps_not_logged: u64,
}

fn name_of(id: u32) -> &'static str {
    message_name(id).unwrap_or("unknown id")
}

impl Timing {
    pub fn new(cfg: TimingConfig) -> Self {
        Self {
            cfg,
            sources: Vec::new(),
            index: FxHashMap::default(),
            untracked: 0,
            streams: 0,
            sent: Vec::new(),
            window_start: Duration::ZERO,
            windows: 0,
            checking: false,
            window_checked: false,
            gaps: Vec::new(),
            gaps_not_logged: 0,
        }
    }

    /// Tracks our set-points to a vehicle; returns its index for [`Timing::sent`].
    pub fn add_vehicle(&mut self, system_id: u8) -> usize {
        let f = self.cfg.gap_factor;
        self.sent.push(Sent {
            system_id,
            stream: Stream::new(0, "set-point", None, f),
            jitter: Windowed::default(),
            latency: Windowed::default(),
        });
        self.sent.len() - 1
    }

    /// `system S`, with the link when another link carries the same system id (networks of
    /// 250 behind shared ports), and the component when it is not the autopilot.
    fn label(&self, key: SourceKey) -> String {
        let mut s = format!("system {}", key.system_id);
        if key.component_id != proto::autopilot::AUTOPILOT_COMPONENT {
            s.push_str(&format!(" component {}", key.component_id));
        }
        let twins = self
            .sources
            .iter()
            .filter(|o| o.key.system_id == key.system_id && o.key.link != key.link)
            .count();
        if twins > 0 {
            s.push_str(&format!(" (link {})", key.link));
        }
        s
    }

    fn log_gap(&mut self, source: String, message: &str, gap: Gap) {
        if self.gaps.len() < GAP_LOG {
            self.gaps.push(GapEvent {
                source,
                message: message.to_owned(),
                gap,
            });
        } else {
            self.gaps_not_logged += 1;
        }
    }

    /// One frame heard (a known message id or not: both carry a sequence number).
    pub fn heard(&mut self, now: Duration, key: SourceKey, seq: u8, msg_id: u32) {
        let k = match self.index.get(&key) {
            Some(&k) => k,
            None if self.sources.len() < MAX_SOURCES => {
                self.index.insert(key, self.sources.len());
                self.sources.push(Source {
                    key,
                    seq: SeqTracker::new(),
                    mark: (SeqTracker::new(), 0),
                    frames: 0,
                    streams: BTreeMap::new(),
                });
                self.sources.len() - 1
            }
            None => {
                self.untracked += 1;
                return;
            }
        };
        let s = &mut self.sources[k];
        s.seq.observe(seq);
        s.frames += 1;
        let full =
            s.streams.len() >= MAX_STREAMS_PER_SOURCE || self.streams >= self.cfg.max_streams;
        let stream = match s.streams.entry(msg_id) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(_) if full => {
                self.untracked += 1;
                return;
            }
            std::collections::btree_map::Entry::Vacant(e) => {
                self.streams += 1;
                let fixed = self.cfg.max_gaps.get(&msg_id).copied();
                e.insert(Stream::new(
                    msg_id,
                    name_of(msg_id),
                    fixed,
                    self.cfg.gap_factor,
                ))
            }
        };
        if let Some(gap) = stream.arrive(now) {
            let name = stream.name;
            let source = self.label(key);
            self.log_gap(source, name, gap);
        }
    }

    /// A set-point sent to vehicle `v` (the index [`Timing::add_vehicle`] gave).
    pub fn sent(&mut self, now: Duration, v: usize) {
        let dt = self.cfg.dt;
        let s = &mut self.sent[v];
        let prev = s.stream.last_arrival();
        if let Some(gap) = s.stream.arrive(now) {
            let src = format!("set-points to system {}", s.system_id);
            self.log_gap(src, "set-point", gap);
        }
        if let Some(p) = prev {
            let interval = now.saturating_sub(p);
            let jitter = interval.abs_diff(dt);
            self.sent[v].jitter.record(jitter);
        }
    }

    /// Telemetry-to-set-point latency of one set-point to vehicle `v` (wall time, us).
    pub fn latency(&mut self, v: usize, us: u64) {
        self.sent[v].latency.record_us(us);
    }

    /// Whether what follows is judged (a soak judges its formation flight, not the start-up).
    /// A window is judged only if it was judged all through: turned on at `now` = the start
    /// of the open window, it counts from there.
    pub fn set_checking(&mut self, now: Duration, on: bool) {
        if on != self.checking {
            self.checking = on;
            self.window_checked = on && now == self.window_start;
        }
    }

    /// When the open window ends.
    pub fn deadline(&self) -> Duration {
        self.window_start + self.cfg.window
    }

    /// Closes the open window at `now` (its deadline, or earlier at the end of a run).
    pub fn close_window(&mut self, now: Duration) -> WindowReport {
        let start = self.window_start;
        let full = now >= self.deadline();
        let names: Vec<String> = self.sources.iter().map(|s| self.label(s.key)).collect();
        let sources = self
            .sources
            .iter_mut()
            .zip(names)
            .map(|(s, name)| {
                let (m, frames0) = s.mark;
                let (lost, frames) = (s.seq.lost - m.lost.min(s.seq.lost), s.frames - frames0);
                let w = SourceWindow {
                    key: s.key,
                    name,
                    frames,
                    lost,
                    duplicates: s.seq.duplicates - m.duplicates,
                    late: s.seq.reordered - m.reordered,
                    loss: if frames + lost > 0 {
                        lost as f64 / (frames + lost) as f64
                    } else {
                        0.0
                    },
                    streams: s
                        .streams
                        .values_mut()
                        .map(|st| st.close_window(start, now))
                        .collect(),
                };
                s.mark = (s.seq, s.frames);
                w
            })
            .collect();
        let setpoints = self
            .sent
            .iter_mut()
            .map(|s| SentWindow {
                system_id: s.system_id,
                stream: s.stream.close_window(start, now),
                jitter_ms: s.jitter.close(),
                latency_ms: s.latency.close(),
            })
            .collect();
        let w = WindowReport {
            index: self.windows,
            start_s: start.as_secs_f64(),
            end_s: now.as_secs_f64(),
            checked: self.window_checked && self.checking && full,
            rss_kib: None,
            sources,
            setpoints,
        };
        self.windows += 1;
        self.window_start = now;
        self.window_checked = self.checking;
        w
    }

    /// The run up to `end`, including the open window.
    pub fn run(&self, end: Duration) -> RunTiming {
        let mut gaps = self.gaps.clone();
        let mut not_logged = self.gaps_not_logged;
        for s in &self.sources {
            for st in s.streams.values() {
                if let Some(g) = st.open_gap(end) {
                    if gaps.len() < GAP_LOG {
                        gaps.push(GapEvent {
                            source: self.label(s.key),
                            message: st.name.to_owned(),
                            gap: g,
                        });
                    } else {
                        not_logged += 1;
                    }
                }
            }
        }
        gaps.sort_by(|a, b| a.gap.start_s.total_cmp(&b.gap.start_s));
        RunTiming {
            window_s: self.cfg.window.as_secs_f64(),
            windows: self.windows,
            end_s: end.as_secs_f64(),
            sources: self
                .sources
                .iter()
                .map(|s| SourceRun {
                    key: s.key,
                    name: self.label(s.key),
                    frames: s.frames,
                    seq: s.seq.into(),
                    streams: s.streams.values().map(|st| st.run(end)).collect(),
                })
                .collect(),
            untracked_frames: self.untracked,
            setpoints: self
                .sent
                .iter()
                .map(|s| {
                    let latency = s.latency.run_with_window();
                    SentRun {
                        system_id: s.system_id,
                        stream: s.stream.run(end),
                        jitter_ms: s.jitter.run_figures(),
                        latency_ms: latency.figures(),
                        latency_buckets: latency.buckets(1.25),
                    }
                })
                .collect(),
            gaps,
            gaps_not_logged: not_logged,
        }
    }

    /// The stream of message `msg_id` from `key`, if heard.
    pub fn stream(&self, key: SourceKey, msg_id: u32) -> Option<&Stream> {
        let k = *self.index.get(&key)?;
        self.sources[k].streams.get(&msg_id)
    }

    /// Sequence counters of `key` over the run.
    pub fn seq(&self, key: SourceKey) -> Option<SeqTracker> {
        self.index.get(&key).map(|&k| self.sources[k].seq)
    }

    /// Our set-points to vehicle `v`: the stream, its jitter and latency over the run.
    pub fn sent_figures(&self, v: usize) -> (&Stream, Figures, Figures) {
        let s = &self.sent[v];
        (&s.stream, s.jitter.run_figures(), s.latency.run_figures())
    }

    pub fn config(&self) -> &TimingConfig {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timing() -> Timing {
        Timing::new(TimingConfig {
            window: Duration::from_secs(1),
            gap_factor: 5.0,
            max_gaps: BTreeMap::from([(32, Duration::from_millis(100))]),
            dt: Duration::from_millis(20),
            max_streams: 100,
        })
    }

    const KEY: SourceKey = SourceKey {
        link: 0,
        system_id: 1,
        component_id: 1,
    };

    #[test]
    fn windows_count_loss_per_sender_and_judge_only_what_they_wholly_cover() {
        let mut t = timing();
        let ms = Duration::from_millis;
        // 50 Hz of positions; every tenth sequence number lost in the second window.
        let mut seq = 0u8;
        for k in 0..100u64 {
            if k >= 50 && k % 10 == 0 {
                seq = seq.wrapping_add(1);
            }
            t.heard(ms(20 * k), KEY, seq, 32);
            seq = seq.wrapping_add(1);
            if k == 25 {
                t.set_checking(ms(20 * k), true);
            }
            if ms(20 * (k + 1)) >= t.deadline() {
                let w = t.close_window(t.deadline());
                let s = &w.sources[0];
                if w.index == 0 {
                    assert!(!w.checked, "checking began inside it");
                    assert_eq!((s.frames, s.lost), (50, 0));
                } else {
                    assert!(w.checked);
                    assert_eq!((s.frames, s.lost), (50, 5));
                    assert!((s.loss - 5.0 / 55.0).abs() < 1e-12);
                    assert_eq!(s.streams[0].name, "LOCAL_POSITION_NED");
                    assert!(s.streams[0].due);
                }
            }
        }
        let run = t.run(ms(2000));
        assert_eq!(run.sources[0].seq.lost, 5);
        assert_eq!(run.sources[0].name, "system 1");
    }

    #[test]
    fn forged_message_ids_and_senders_are_counted_not_kept() {
        let mut t = timing();
        for id in 0..1000u32 {
            t.heard(Duration::from_millis(u64::from(id)), KEY, id as u8, id);
        }
        assert_eq!(t.sources[0].streams.len(), MAX_STREAMS_PER_SOURCE);
        for sys in 0..=255u8 {
            let key = SourceKey {
                system_id: sys,
                ..KEY
            };
            t.heard(Duration::from_secs(2), key, 0, 0);
        }
        // The stream budget (100) is spent: the later senders are tracked without streams.
        assert_eq!(t.streams, 100);
        assert_eq!(t.untracked, 1000 - 48 + 256 - 53);
    }
}
