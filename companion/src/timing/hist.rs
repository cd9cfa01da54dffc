//! Fixed-size latency and interval histograms (HDR): a soak of a day keeps the same few
//! kilobytes per stream that a flight of a minute does, and percentiles stay within 1 %.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::time::Duration;

/// Values above this are counted at it (us): a minute. Gaps longer than that are still
/// measured exactly, from the arrival times; only the percentiles saturate.
const HIGHEST_US: u64 = 60_000_000;
/// Two significant digits: 1 % resolution in about 2 300 counters (9 KiB) per histogram.
const SIGFIG: u8 = 2;

/// A histogram of durations in microseconds, 1 us to a minute. 32-bit counters: a week of
/// a 100 Hz stream is 6 x 10^7 counts.
#[derive(Clone, Debug)]
pub struct Hist {
    h: Histogram<u32>,
    /// The values counted (us, each as counted: at least 1, at most a minute), for an exact
    /// mean: the histogram's own walks every counter, and at a window's close, for every
    /// stream of a hundred vehicles each second, that walk was a few percent of the flight.
    sum_us: u64,
}

impl Default for Hist {
    fn default() -> Self {
        Self {
            h: Histogram::new_with_bounds(1, HIGHEST_US, SIGFIG)
                .expect("the bounds are constants that hdrhistogram accepts"),
            sum_us: 0,
        }
    }
}

/// Count and percentiles of a histogram, in milliseconds; zeros when empty.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    pub count: u64,
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub mean: f64,
}

impl Figures {
    /// The same figures in another unit (e.g. 1e3 for microseconds).
    pub fn scaled(self, k: f64) -> Self {
        Self {
            count: self.count,
            p50: self.p50 * k,
            p99: self.p99 * k,
            p999: self.p999 * k,
            max: self.max * k,
            mean: self.mean * k,
        }
    }
}

/// `d` in whole microseconds, saturated.
fn micros(d: Duration) -> u64 {
    d.as_micros().min(u128::from(u64::MAX)) as u64
}

fn ms(us: u64) -> f64 {
    us as f64 / 1e3
}

impl Hist {
    pub fn record(&mut self, d: Duration) {
        self.record_us(micros(d));
    }

    pub fn record_us(&mut self, us: u64) {
        let us = us.clamp(1, HIGHEST_US);
        self.h.saturating_record(us);
        self.sum_us = self.sum_us.saturating_add(us);
    }

    pub fn len(&self) -> u64 {
        self.h.len()
    }

    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }

    pub fn quantile(&self, q: f64) -> Duration {
        Duration::from_micros(self.h.value_at_quantile(q))
    }

    pub fn figures(&self) -> Figures {
        if self.h.is_empty() {
            return Figures::default();
        }
        let h = &self.h;
        // One walk of the counters for the three (each exactly `value_at_quantile`'s).
        let mut q = h.value_at_quantiles([0.5, 0.99, 0.999]);
        let mut next = || ms(q.next().unwrap_or_default());
        let (p50, p99, p999) = (next(), next(), next());
        Figures {
            count: h.len(),
            p50,
            p99,
            p999,
            max: ms(h.max()),
            mean: self.sum_us as f64 / h.len() as f64 / 1e3,
        }
    }

    /// Adds `other`'s counts (both have the same bounds, so this cannot fail).
    pub fn merge(&mut self, other: &Hist) {
        self.h
            .add(&other.h)
            .expect("histograms of one kind have the same bounds");
        self.sum_us = self.sum_us.saturating_add(other.sum_us);
    }

    pub fn reset(&mut self) {
        self.h.reset();
        self.sum_us = 0;
    }

    /// Counts in buckets whose upper edges (ms) grow by `ratio` from 0.01 ms: for figures.
    pub fn buckets(&self, ratio: f64) -> Vec<[f64; 2]> {
        if self.h.is_empty() {
            return Vec::new();
        }
        self.h
            .iter_log(10, ratio)
            .map(|v| {
                [
                    ms(v.value_iterated_to()),
                    v.count_since_last_iteration() as f64,
                ]
            })
            .collect()
    }
}

/// Values a [`Windowed`] holds before counting them. A flight of a hundred vehicles keeps
/// 800 histograms of 9 KiB, far more than the caches hold, and each frame's record touched its
/// histogram's header and a counter line, both cold: a tenth of the companion's CPU. Counted
/// 32 at a time, the values of one stream (which cluster in a few counters) pay those loads
/// once per batch; the figures are the same, since every reading counts the waiting values.
const PENDING: usize = 32;

/// A histogram per window and one for the whole run: the window's is merged into the run's
/// when the window closes.
#[derive(Clone, Debug)]
pub struct Windowed {
    window: Hist,
    run: Hist,
    /// Values of the open window not yet in `window` (us, saturated at `u32::MAX`, far above
    /// the histograms' minute).
    pending: [u32; PENDING],
    pending_len: usize,
}

impl Default for Windowed {
    fn default() -> Self {
        Self {
            window: Hist::default(),
            run: Hist::default(),
            pending: [0; PENDING],
            pending_len: 0,
        }
    }
}

impl Windowed {
    pub fn record(&mut self, d: Duration) {
        self.record_us(micros(d));
    }

    pub fn record_us(&mut self, us: u64) {
        self.pending[self.pending_len] = us.min(u64::from(u32::MAX)) as u32;
        self.pending_len += 1;
        if self.pending_len == PENDING {
            self.flush();
        }
    }

    fn flush(&mut self) {
        for &us in &self.pending[..self.pending_len] {
            self.window.record_us(u64::from(us));
        }
        self.pending_len = 0;
    }

    /// Values recorded in all, the open window's included.
    pub fn count(&self) -> u64 {
        self.run.len() + self.window.len() + self.pending_len as u64
    }

    /// The closed windows' histogram.
    pub fn run(&self) -> &Hist {
        &self.run
    }

    /// The window's figures; then the window is folded into the run.
    pub fn close(&mut self) -> Figures {
        self.flush();
        let f = self.window.figures();
        self.run.merge(&self.window);
        self.window.reset();
        f
    }

    /// The run's figures including the open window.
    pub fn run_figures(&self) -> Figures {
        self.run_with_window().figures()
    }

    /// The run's histogram with the open window's values: the run's own when the window holds
    /// none (as after it closed), with no copy of its 9 KiB.
    pub fn run_with_window(&self) -> Cow<'_, Hist> {
        if self.window.is_empty() && self.pending_len == 0 {
            return Cow::Borrowed(&self.run);
        }
        let mut all = self.run.clone();
        all.merge(&self.window);
        for &us in &self.pending[..self.pending_len] {
            all.record_us(u64::from(us));
        }
        Cow::Owned(all)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_within_one_percent() {
        let mut h = Hist::default();
        for us in 1..=100_000u64 {
            h.record_us(us);
        }
        let f = h.figures();
        assert_eq!(f.count, 100_000);
        assert!((f.p50 - 50.0).abs() / 50.0 < 0.01, "{f:?}");
        assert!((f.p99 - 99.0).abs() / 99.0 < 0.01, "{f:?}");
        assert!((f.max - 100.0).abs() / 100.0 < 0.01, "{f:?}");
        assert_eq!(Hist::default().figures(), Figures::default());
        // An hour saturates at a minute instead of failing.
        h.record(Duration::from_secs(3600));
        assert!((h.figures().max - 60_000.0).abs() / 60_000.0 < 0.01);
    }

    /// Counting in batches changes no figure: windows of lengths around the batch size give
    /// what one histogram fed every value directly gives, open window included.
    #[test]
    fn batched_counting_gives_the_figures_of_direct_counting() {
        let mut w = Windowed::default();
        let (mut direct_run, mut k) = (Hist::default(), 0u64);
        for window in [0usize, 1, 31, 32, 33, 64, 95, 7] {
            let mut direct = Hist::default();
            for _ in 0..window {
                // Spread over four decades, with repeats.
                let us = 1 + (k * 7919) % 40_000;
                k += 1;
                w.record_us(us);
                direct.record_us(us);
                direct_run.record_us(us);
                assert_eq!(w.count(), direct_run.len());
            }
            assert_eq!(
                w.run_figures(),
                direct_run.figures(),
                "open window of {window}"
            );
            assert_eq!(w.close(), direct.figures(), "window of {window}");
            assert_eq!(w.run().figures(), direct_run.figures());
        }
    }

    #[test]
    fn windows_fold_into_the_run() {
        let mut w = Windowed::default();
        w.record(Duration::from_millis(20));
        w.record(Duration::from_millis(20));
        assert_eq!(w.close().count, 2);
        w.record(Duration::from_millis(500));
        let f = w.run_figures();
        assert_eq!(f.count, 3);
        assert!((f.max - 500.0).abs() < 5.0);
        assert_eq!(w.close().count, 1);
        assert_eq!(w.count(), 3);
        assert_eq!(w.run().len(), 3);
        let b = w.run().buckets(2.0);
        assert_eq!(b.iter().map(|x| x[1]).sum::<f64>(), 3.0);
    }
}
