//! Seeded link faults, in sim time.
//!
//! One [`FaultPipe`] per vehicle and direction decides, for each item put in, whether and
//! when it comes out: loss, latency with jitter, duplication, reordering, a link-down
//! interval. Decisions come from a ChaCha8 stream seeded per vehicle and direction, and
//! delays are measured on the sim clock, so a lock-stepped run with faults repeats exactly.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};
use std::time::Duration;

/// Faults of one vehicle's link (both directions), or of all links.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultSpec {
    /// Probability that a datagram is lost.
    pub loss: f64,
    /// Added one-way delay.
    #[serde(with = "secs")]
    pub latency: Duration,
    /// Uniform extra delay in `[0, jitter]` on top of `latency`.
    #[serde(with = "secs")]
    pub jitter: Duration,
    /// Probability that a datagram is delivered twice.
    pub duplicate: f64,
    /// Probability that a datagram is held back so that later ones overtake it.
    pub reorder: f64,
    /// Sim-time interval `[from, to)` during which nothing passes.
    #[serde(with = "opt_interval")]
    pub link_down: Option<(Duration, Duration)>,
    /// Sim time at which the vehicle dies: all its traffic stops for good.
    #[serde(with = "opt_secs")]
    pub die_at: Option<Duration>,
}

/// How long a reordered datagram is held beyond its normal delay.
pub const REORDER_HOLD: Duration = Duration::from_millis(30);

impl FaultSpec {
    /// No faults at all: the pipe then passes items straight through.
    pub fn is_clean(&self) -> bool {
        self.loss <= 0.0
            && self.latency.is_zero()
            && self.jitter.is_zero()
            && self.duplicate <= 0.0
            && self.reorder <= 0.0
            && self.link_down.is_none()
    }

    /// Checks the probabilities; returns a message naming the bad field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in [
            ("loss", self.loss),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!(
                    "fault `{name}` must be a probability in [0, 1] (got {p})"
                ));
            }
        }
        if let Some((a, b)) = self.link_down
            && b <= a
        {
            return Err("fault `link_down` must end after it starts".into());
        }
        Ok(())
    }
}

mod secs {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;
    pub fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        let v = f64::deserialize(d)?;
        Duration::try_from_secs_f64(v).map_err(serde::de::Error::custom)
    }
}

mod opt_secs {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;
    pub fn serialize<S: Serializer>(d: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
        match d {
            Some(d) => s.serialize_some(&d.as_secs_f64()),
            None => s.serialize_none(),
        }
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
        let v = Option::<f64>::deserialize(d)?;
        v.map(|v| Duration::try_from_secs_f64(v).map_err(serde::de::Error::custom))
            .transpose()
    }
}

mod opt_interval {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::time::Duration;
    pub fn serialize<S: Serializer>(
        d: &Option<(Duration, Duration)>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        match d {
            Some((a, b)) => s.serialize_some(&[a.as_secs_f64(), b.as_secs_f64()]),
            None => s.serialize_none(),
        }
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Option<(Duration, Duration)>, D::Error> {
        let v = Option::<[f64; 2]>::deserialize(d)?;
        v.map(|[a, b]| {
            Ok((
                Duration::try_from_secs_f64(a).map_err(serde::de::Error::custom)?,
                Duration::try_from_secs_f64(b).map_err(serde::de::Error::custom)?,
            ))
        })
        .transpose()
    }
}

/// What a pipe did, for the summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct FaultStats {
    pub passed: u64,
    pub lost: u64,
    pub link_down: u64,
    pub duplicated: u64,
    pub reordered: u64,
}

/// One direction of one link.
#[derive(Debug)]
pub struct FaultPipe<T> {
    spec: FaultSpec,
    rng: ChaCha8Rng,
    /// Items with no delay, in order.
    now_queue: VecDeque<T>,
    /// Delayed items by (release time, arrival order).
    delayed: BinaryHeap<Reverse<(Duration, u64, Slot<T>)>>,
    order: u64,
    stats: FaultStats,
}

/// Heap payload that takes no part in the ordering (time and arrival order decide).
#[derive(Debug)]
struct Slot<T>(T);
impl<T> PartialEq for Slot<T> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}
impl<T> Eq for Slot<T> {}
impl<T> PartialOrd for Slot<T> {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl<T> Ord for Slot<T> {
    fn cmp(&self, _: &Self) -> std::cmp::Ordering {
        std::cmp::Ordering::Equal
    }
}

impl<T: Clone> FaultPipe<T> {
    /// `stream` tells apart the pipes that share a run seed (vehicle index and direction).
    pub fn new(spec: FaultSpec, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Self {
            spec,
            rng,
            now_queue: VecDeque::new(),
            delayed: BinaryHeap::new(),
            order: 0,
            stats: FaultStats::default(),
        }
    }

    pub fn spec(&self) -> &FaultSpec {
        &self.spec
    }

    /// Changes the faults from now on; items already in flight keep their fate.
    pub fn set_spec(&mut self, spec: FaultSpec) {
        self.spec = spec;
    }

    pub fn stats(&self) -> FaultStats {
        self.stats
    }

    /// Puts one item in at sim time `now`.
    pub fn push(&mut self, now: Duration, item: T) {
        if self.spec.is_clean() {
            self.stats.passed += 1;
            self.now_queue.push_back(item);
            return;
        }
        if let Some((a, b)) = self.spec.link_down
            && now >= a
            && now < b
        {
            self.stats.link_down += 1;
            return;
        }
        // Draw every decision for every item, so that one fault's probability does not
        // shift the random stream of the others.
        let lose = self.rng.random::<f64>() < self.spec.loss;
        let dup = self.rng.random::<f64>() < self.spec.duplicate;
        let reorder = self.rng.random::<f64>() < self.spec.reorder;
        let j1 = self.rng.random::<f64>();
        let j2 = self.rng.random::<f64>();
        if lose {
            self.stats.lost += 1;
            return;
        }
        self.stats.passed += 1;
        let delay = |j: f64| self.spec.latency + self.spec.jitter.mul_f64(j);
        let mut first = delay(j1);
        if reorder {
            self.stats.reordered += 1;
            first += REORDER_HOLD;
        }
        if dup {
            self.stats.duplicated += 1;
            let second = delay(j2);
            self.schedule(now + second, item.clone());
        }
        self.schedule(now + first, item);
    }

    fn schedule(&mut self, at: Duration, item: T) {
        self.order += 1;
        self.delayed.push(Reverse((at, self.order, Slot(item))));
    }

    /// The next item due at or before `now`.
    pub fn pop_due(&mut self, now: Duration) -> Option<T> {
        if let Some(i) = self.now_queue.pop_front() {
            return Some(i);
        }
        match self.delayed.peek() {
            Some(Reverse((at, _, _))) if *at <= now => {
                self.delayed.pop().map(|Reverse((_, _, Slot(i)))| i)
            }
            _ => None,
        }
    }

    /// When the next held item is due (`None` when nothing is held).
    pub fn next_due(&self) -> Option<Duration> {
        if !self.now_queue.is_empty() {
            return Some(Duration::ZERO);
        }
        self.delayed.peek().map(|Reverse((at, _, _))| *at)
    }

    /// Drops everything in flight (the vehicle died).
    pub fn clear(&mut self) {
        self.now_queue.clear();
        self.delayed.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drain(p: &mut FaultPipe<u32>, until: Duration) -> Vec<u32> {
        let mut out = vec![];
        let mut t = Duration::ZERO;
        while t <= until {
            while let Some(i) = p.pop_due(t) {
                out.push(i);
            }
            t += Duration::from_millis(1);
        }
        out
    }

    #[test]
    fn clean_pipe_passes_in_order() {
        let mut p = FaultPipe::new(FaultSpec::default(), 1, 0);
        for i in 0..5 {
            p.push(Duration::ZERO, i);
        }
        assert_eq!(drain(&mut p, Duration::ZERO), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn loss_rate_is_near_its_probability_and_seeded() {
        let spec = FaultSpec {
            loss: 0.2,
            ..Default::default()
        };
        let run = |seed| {
            let mut p = FaultPipe::new(spec.clone(), seed, 3);
            for i in 0..10_000 {
                p.push(Duration::ZERO, i);
            }
            drain(&mut p, Duration::ZERO)
        };
        let a = run(7);
        assert_eq!(a, run(7));
        assert_ne!(a, run(8));
        let lost = 10_000 - a.len();
        assert!((1800..2200).contains(&lost), "lost {lost}");
    }

    #[test]
    fn latency_delays_and_reorder_overtakes() {
        let spec = FaultSpec {
            latency: Duration::from_millis(20),
            reorder: 1.0,
            ..Default::default()
        };
        let mut p = FaultPipe::new(spec, 1, 0);
        p.push(Duration::ZERO, 1);
        assert_eq!(p.pop_due(Duration::from_millis(19)), None);
        assert_eq!(p.next_due(), Some(Duration::from_millis(50)));
        let mut p = FaultPipe::new(
            FaultSpec {
                reorder: 0.5,
                ..Default::default()
            },
            2,
            0,
        );
        for i in 0..100 {
            p.push(Duration::from_millis(i as u64), i);
        }
        let out = drain(&mut p, Duration::from_millis(300));
        assert_eq!(out.len(), 100);
        assert!(out.windows(2).any(|w| w[0] > w[1]), "nothing reordered");
    }

    #[test]
    fn duplicates_and_link_down() {
        let spec = FaultSpec {
            duplicate: 1.0,
            link_down: Some((Duration::from_millis(10), Duration::from_millis(20))),
            ..Default::default()
        };
        let mut p = FaultPipe::new(spec, 1, 0);
        p.push(Duration::ZERO, 1);
        p.push(Duration::from_millis(15), 2);
        p.push(Duration::from_millis(20), 3);
        assert_eq!(drain(&mut p, Duration::from_millis(30)), vec![1, 1, 3, 3]);
        assert_eq!(p.stats().link_down, 1);
    }
}
