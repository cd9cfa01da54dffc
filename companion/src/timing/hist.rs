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

/// A value as the histograms count it (us): at least 1, at most a minute.
fn clamp_us(us: u64) -> u64 {
    us.clamp(1, HIGHEST_US)
}

fn ms(us: u64) -> f64 {
    us as f64 / 1e3
}

impl Hist {
    pub fn record(&mut self, d: Duration) {
        self.record_us(micros(d));
    }

    pub fn record_us(&mut self, us: u64) {
        let us = clamp_us(us);
        self.h.saturating_record(us);
        self.sum_us = self.sum_us.saturating_add(us);
    }

    /// Counts every value of `values` (us, as [`Hist::record_us`]).
    fn record_all(&mut self, values: &[u32]) {
        for &us in values {
            self.record_us(u64::from(us));
        }
    }

    /// The figures a histogram of these values alone would give, bit for bit, without one:
    /// the values sorted stand for its counters (a quantile is the highest value equivalent
    /// to the value at its rank, as [`Histogram::value_at_quantiles`] finds it). `values` are
    /// clamped as counted, and left sorted. This histogram lends only its bucket layout.
    fn figures_of(&self, values: &mut [u32]) -> Figures {
        let n = values.len();
        if n == 0 {
            return Figures::default();
        }
        values.sort_unstable();
        let h = &self.h;
        let at = |q: f64| {
            let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
            ms(h.highest_equivalent(u64::from(values[rank - 1])))
        };
        let sum = values
            .iter()
            .fold(0u64, |s, &v| s.saturating_add(u64::from(v)));
        Figures {
            count: n as u64,
            p50: at(0.5),
            p99: at(0.99),
            p999: at(0.999),
            max: ms(h.highest_equivalent(u64::from(values[n - 1]))),
            mean: sum as f64 / n as f64 / 1e3,
        }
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

/// Values a [`Windowed`] keeps as they are before it counts them in a histogram of its own.
/// A window of a stream holds a few dozen values (a second of a 50 Hz stream); closing a
/// window histogram walked its 2 300 counters three times (the figures, the merge into the
/// run, the reset), for every stream of every vehicle each second: 4-8 % of a 250-vehicle
/// flight. A window this full (a flood, or a long soak window) is counted as before.
const WINDOW_VALUES: usize = 4096;

/// The values of a window and of the whole run: the window's figures when it closes, then its
/// values are counted into the run's histogram.
#[derive(Clone, Debug, Default)]
pub struct Windowed {
    /// The open window's values not yet in `spill` (us, clamped as a histogram counts them).
    values: Vec<u32>,
    /// The open window's histogram, once it has held [`WINDOW_VALUES`] values.
    spill: Option<Box<Hist>>,
    run: Hist,
}

impl Windowed {
    pub fn record(&mut self, d: Duration) {
        self.record_us(micros(d));
    }

    pub fn record_us(&mut self, us: u64) {
        if self.values.len() == WINDOW_VALUES {
            self.spill
                .get_or_insert_with(Box::default)
                .record_all(&self.values);
            self.values.clear();
        }
        self.values.push(clamp_us(us) as u32);
    }

    /// Values recorded in all, the open window's included.
    pub fn count(&self) -> u64 {
        self.run.len() + self.spill.as_ref().map_or(0, |h| h.len()) + self.values.len() as u64
    }

    /// The closed windows' histogram.
    pub fn run(&self) -> &Hist {
        &self.run
    }

    /// The window's figures; then the window is folded into the run.
    pub fn close(&mut self) -> Figures {
        let f = match &mut self.spill {
            Some(spill) => {
                spill.record_all(&self.values);
                let f = spill.figures();
                self.run.merge(spill);
                self.spill = None;
                f
            }
            None => {
                let f = self.run.figures_of(&mut self.values);
                self.run.record_all(&self.values);
                f
            }
        };
        self.values.clear();
        f
    }

    /// The run's figures including the open window.
    pub fn run_figures(&self) -> Figures {
        self.run_with_window().figures()
    }

    /// The run's histogram with the open window's values: the run's own when the window holds
    /// none (as after it closed), with no copy of its 9 KiB.
    pub fn run_with_window(&self) -> Cow<'_, Hist> {
        if self.spill.is_none() && self.values.is_empty() {
            return Cow::Borrowed(&self.run);
        }
        let mut all = self.run.clone();
        if let Some(spill) = &self.spill {
            all.merge(spill);
        }
        all.record_all(&self.values);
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

    /// Keeping a window's values changes no figure: windows of every length, up to past the
    /// point where a window is counted in a histogram of its own, give what one histogram fed
    /// every value directly gives, bit for bit, open window included. The values cover the
    /// whole range, with repeats, below 1 us and above a minute (both clamped).
    #[test]
    fn windows_kept_as_values_give_the_figures_of_a_histogram() {
        let mut w = Windowed::default();
        let (mut direct_run, mut k) = (Hist::default(), 0u64);
        let sizes = [0usize, 1, 2, 3, 31, 32, 33, 64, 95, 7, 1000];
        let edges = [
            WINDOW_VALUES - 1,
            WINDOW_VALUES,
            WINDOW_VALUES + 1,
            3 * WINDOW_VALUES,
        ];
        for window in sizes.into_iter().chain(edges) {
            let mut direct = Hist::default();
            for _ in 0..window {
                let us = match k % 97 {
                    0 => 0,
                    1 => 2 * HIGHEST_US,
                    // Over four decades, with repeats.
                    2..50 => 1 + (k * 7919) % 40_000,
                    // Log-spread across the whole range.
                    _ => (10f64.powf((k * 104_729 % 7_781) as f64 / 1_000.0)) as u64,
                };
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
