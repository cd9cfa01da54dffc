//! One stream of arrivals (one message id from one sender, or our set-points to one vehicle):
//! count, rate, inter-arrival histogram and gaps, per window and over the run.

use super::hist::{Figures, Windowed};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Longest gaps of a stream kept for the run report.
const LONGEST_KEPT: usize = 5;
/// Inter-arrivals seen before a stream without a fixed gap limit has a median to judge by.
const MEDIAN_AFTER: u64 = 20;

/// A time without arrivals: from the last arrival before it, on the flight clock.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gap {
    pub start_s: f64,
    pub ms: f64,
}

impl Gap {
    fn new(start: Duration, len: Duration) -> Self {
        Self {
            start_s: start.as_secs_f64(),
            ms: len.as_secs_f64() * 1e3,
        }
    }
}

/// One window of a stream, as timing.jsonl holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StreamWindow {
    pub id: u32,
    pub name: String,
    pub count: u64,
    pub rate_hz: f64,
    /// Whether the stream was heard before the window began: only then is its rate judged.
    pub due: bool,
    pub inter_ms: Figures,
    /// Longest time without an arrival in the window (one still open at its end included).
    pub max_gap_ms: f64,
    pub max_gap_at_s: f64,
    /// Gaps over the stream's threshold that ended in the window.
    pub gaps: u64,
}

/// A stream over the whole run, as timing.json holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StreamRun {
    pub id: u32,
    pub name: String,
    pub count: u64,
    /// Arrivals per second between the first and the last.
    pub rate_hz: f64,
    pub first_s: f64,
    pub last_s: f64,
    pub inter_ms: Figures,
    /// What counts as a gap (ms): the scenario's limit, or a multiple of the median.
    pub gap_threshold_ms: Option<f64>,
    pub gaps: u64,
    pub longest_gaps: Vec<Gap>,
    /// The inter-arrival histogram, `[upper edge ms, count]` in buckets 25 % apart.
    pub inter_buckets: Vec<[f64; 2]>,
}

#[derive(Clone, Debug)]
pub struct Stream {
    pub id: u32,
    pub name: &'static str,
    pub count: u64,
    window_count: u64,
    first: Option<Duration>,
    last: Option<Duration>,
    pub inter: Windowed,
    /// The scenario's gap limit for this message, if it has one.
    fixed: Option<Duration>,
    factor: f64,
    threshold: Option<Duration>,
    window_gap: Option<(Duration, Duration)>,
    window_gaps: u64,
    gaps: u64,
    longest: Vec<Gap>,
}

impl Stream {
    pub fn new(id: u32, name: &'static str, fixed: Option<Duration>, factor: f64) -> Self {
        Self {
            id,
            name,
            count: 0,
            window_count: 0,
            first: None,
            last: None,
            inter: Windowed::default(),
            fixed,
            factor,
            threshold: fixed,
            window_gap: None,
            window_gaps: 0,
            gaps: 0,
            longest: Vec::new(),
        }
    }

    pub fn first(&self) -> Option<Duration> {
        self.first
    }

    pub fn last_arrival(&self) -> Option<Duration> {
        self.last
    }

    /// One arrival at `now`; returns the gap it ends, if that was over the threshold.
    pub fn arrive(&mut self, now: Duration) -> Option<Gap> {
        self.count += 1;
        self.window_count += 1;
        let prev = self.last.replace(now.max(self.last.unwrap_or(now)));
        self.first.get_or_insert(now);
        let prev = prev?;
        let d = now.saturating_sub(prev);
        self.inter.record(d);
        if self.window_gap.is_none_or(|(_, g)| d > g) {
            self.window_gap = Some((prev, d));
        }
        if self.threshold.is_none() && self.inter.count() >= MEDIAN_AFTER {
            self.threshold = Some(
                self.inter
                    .run_with_window()
                    .quantile(0.5)
                    .mul_f64(self.factor),
            );
        }
        let over = self.threshold.is_some_and(|t| d > t);
        if !over {
            return None;
        }
        let gap = Gap::new(prev, d);
        self.gaps += 1;
        self.window_gaps += 1;
        self.keep_longest(gap);
        Some(gap)
    }

    fn keep_longest(&mut self, gap: Gap) {
        self.longest.push(gap);
        self.longest.sort_by(|a, b| b.ms.total_cmp(&a.ms));
        self.longest.truncate(LONGEST_KEPT);
    }

    /// Closes the window `[start, now)`, whose length is `len`.
    pub fn close_window(&mut self, start: Duration, now: Duration) -> StreamWindow {
        let len = now.saturating_sub(start).as_secs_f64();
        // Silence since the last arrival counts toward the window's longest gap.
        let open = self.last.map(|l| (l, now.saturating_sub(l.max(start))));
        let gap = match (self.window_gap, open) {
            (Some(a), Some(b)) => Some(if b.1 > a.1 { b } else { a }),
            (a, b) => a.or(b),
        };
        let w = StreamWindow {
            id: self.id,
            name: self.name.to_owned(),
            count: self.window_count,
            rate_hz: if len > 0.0 {
                self.window_count as f64 / len
            } else {
                0.0
            },
            due: self.first.is_some_and(|f| f < start),
            inter_ms: self.inter.close(),
            max_gap_ms: gap.map_or(0.0, |g| g.1.as_secs_f64() * 1e3),
            max_gap_at_s: gap.map_or(0.0, |g| g.0.as_secs_f64()),
            gaps: self.window_gaps,
        };
        if self.fixed.is_none() && self.inter.run().len() >= MEDIAN_AFTER {
            self.threshold = Some(self.inter.run().quantile(0.5).mul_f64(self.factor));
        }
        self.window_count = 0;
        self.window_gap = None;
        self.window_gaps = 0;
        w
    }

    /// The silence from the last arrival to `end`, if it is over the threshold: a stream that
    /// stopped for good still shows its gap at the end of the run. Only for streams with a
    /// limit of their own: others may have stopped because they were asked to (the streams a
    /// flight turns off), or only come now and then (command answers, texts).
    pub fn open_gap(&self, end: Duration) -> Option<Gap> {
        self.fixed?;
        let last = self.last?;
        let d = end.saturating_sub(last);
        self.threshold.filter(|&t| d > t).map(|_| Gap::new(last, d))
    }

    pub fn run(&self, end: Duration) -> StreamRun {
        let mut longest = self.longest.clone();
        let mut gaps = self.gaps;
        if let Some(g) = self.open_gap(end) {
            gaps += 1;
            longest.push(g);
            longest.sort_by(|a, b| b.ms.total_cmp(&a.ms));
            longest.truncate(LONGEST_KEPT);
        }
        let (first, last) = (
            self.first.unwrap_or_default(),
            self.last.unwrap_or_default(),
        );
        let span = last.saturating_sub(first).as_secs_f64();
        let inter = self.inter.run_with_window();
        StreamRun {
            id: self.id,
            name: self.name.to_owned(),
            count: self.count,
            rate_hz: if span > 0.0 {
                (self.count - 1) as f64 / span
            } else {
                0.0
            },
            first_s: first.as_secs_f64(),
            last_s: last.as_secs_f64(),
            inter_ms: inter.figures(),
            gap_threshold_ms: self.threshold.map(|t| t.as_secs_f64() * 1e3),
            gaps,
            longest_gaps: longest,
            inter_buckets: inter.buckets(1.25),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    #[test]
    fn a_stream_at_50_hz_with_one_stall() {
        let mut s = Stream::new(32, "LOCAL_POSITION_NED", Some(MS(100)), 5.0);
        let mut t = 0;
        let mut gaps = Vec::new();
        while t < 10_000 {
            gaps.extend(s.arrive(MS(t)));
            t += if t == 4_000 { 700 } else { 20 };
        }
        assert_eq!(
            gaps,
            vec![Gap {
                start_s: 4.0,
                ms: 700.0
            }]
        );
        let w = s.close_window(MS(0), MS(10_000));
        assert!((w.rate_hz - 47.0).abs() < 0.5, "{w:?}");
        assert!(!w.due, "first heard in this window");
        assert_eq!((w.max_gap_ms, w.max_gap_at_s, w.gaps), (700.0, 4.0, 1));
        // A window in which it stopped: the open silence is its longest gap.
        s.arrive(MS(10_000));
        let w = s.close_window(MS(10_000), MS(20_000));
        assert!(w.due && w.count == 1);
        assert_eq!((w.max_gap_ms, w.max_gap_at_s), (10_000.0, 10.0));
        let r = s.run(MS(20_000));
        assert_eq!(r.gaps, 2);
        assert_eq!(
            r.longest_gaps[0],
            Gap {
                start_s: 10.0,
                ms: 10_000.0
            }
        );
    }

    #[test]
    fn without_a_limit_a_gap_is_a_multiple_of_the_median() {
        let mut s = Stream::new(0, "HEARTBEAT", None, 5.0);
        let mut found = Vec::new();
        for k in 0..30u64 {
            found.extend(s.arrive(Duration::from_secs(k)));
        }
        assert!(found.is_empty());
        // 4 s is under 5 x 1 s; 6 s is over.
        found.extend(s.arrive(Duration::from_secs(33)));
        found.extend(s.arrive(Duration::from_secs(39)));
        assert_eq!(
            found,
            vec![Gap {
                start_s: 33.0,
                ms: 6000.0
            }]
        );
    }
}
