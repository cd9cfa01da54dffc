//! A table of named deadlines, so a state machine's `poll_timeout` is derived from the timers
//! it armed and cannot forget one.
//!
//! Each key holds at most one deadline: `set` replaces it, `clear` removes it. Deadlines live in
//! a binary heap with lazy deletion (a popped entry whose deadline is no longer the key's
//! current one is skipped), so setting, clearing and expiring are O(log n) for any number of
//! vehicles.

use rustc_hash::FxHashMap;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::hash::Hash;
use std::time::Duration;

#[derive(Clone, Debug)]
pub struct Timers<K: Copy + Eq + Hash + Ord> {
    /// FxHash: a flight core arms a timer on almost every frame it takes in, and SipHash's
    /// resistance to crafted keys buys nothing for keys the core makes itself.
    current: FxHashMap<K, Duration>,
    heap: BinaryHeap<Reverse<(Duration, K)>>,
}

impl<K: Copy + Eq + Hash + Ord> Default for Timers<K> {
    fn default() -> Self {
        Self {
            current: FxHashMap::default(),
            heap: BinaryHeap::new(),
        }
    }
}

impl<K: Copy + Eq + Hash + Ord> Timers<K> {
    pub fn new() -> Self {
        Self::default()
    }

    /// Arms `key` to fire at `at`, replacing any deadline it had.
    pub fn set(&mut self, key: K, at: Duration) {
        if self.current.insert(key, at) != Some(at) {
            self.heap.push(Reverse((at, key)));
        }
        // Stale entries are only dropped when they surface; keep the heap from growing without
        // bound when one key is re-armed far more often than anything expires.
        if self.heap.len() > 64 + 4 * self.current.len() {
            self.compact();
        }
    }

    /// Arms `key` at `at` unless it already fires earlier.
    pub fn set_earliest(&mut self, key: K, at: Duration) {
        match self.current.get(&key) {
            Some(&t) if t <= at => {}
            _ => self.set(key, at),
        }
    }

    pub fn clear(&mut self, key: K) {
        self.current.remove(&key);
    }

    pub fn get(&self, key: K) -> Option<Duration> {
        self.current.get(&key).copied()
    }

    /// The earliest armed deadline.
    pub fn next_deadline(&mut self) -> Option<Duration> {
        while let Some(Reverse((at, key))) = self.heap.peek().copied() {
            if self.current.get(&key) == Some(&at) {
                return Some(at);
            }
            self.heap.pop();
        }
        None
    }

    /// Removes and returns one key whose deadline is at or before `now`, earliest first.
    pub fn pop_expired(&mut self, now: Duration) -> Option<K> {
        while let Some(Reverse((at, key))) = self.heap.peek().copied() {
            if self.current.get(&key) != Some(&at) {
                self.heap.pop();
                continue;
            }
            if at > now {
                return None;
            }
            self.heap.pop();
            self.current.remove(&key);
            return Some(key);
        }
        None
    }

    fn compact(&mut self) {
        self.heap = self
            .current
            .iter()
            .map(|(&k, &at)| Reverse((at, k)))
            .collect();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const fn ms(x: u64) -> Duration {
        Duration::from_millis(x)
    }

    #[test]
    fn earliest_first_and_replaced_deadlines_do_not_fire() {
        let mut t = Timers::new();
        t.set(1, ms(30));
        t.set(2, ms(10));
        t.set(3, ms(20));
        t.set(2, ms(40));
        assert_eq!(t.next_deadline(), Some(ms(20)));
        assert_eq!(t.pop_expired(ms(25)), Some(3));
        assert_eq!(t.pop_expired(ms(25)), None);
        t.clear(1);
        assert_eq!(t.next_deadline(), Some(ms(40)));
        assert_eq!(t.pop_expired(ms(100)), Some(2));
        assert_eq!(t.next_deadline(), None);
    }

    #[test]
    fn set_earliest_keeps_the_sooner_deadline() {
        let mut t = Timers::new();
        t.set_earliest('a', ms(50));
        t.set_earliest('a', ms(70));
        assert_eq!(t.get('a'), Some(ms(50)));
        t.set_earliest('a', ms(20));
        assert_eq!(t.get('a'), Some(ms(20)));
    }

    #[test]
    fn rearming_often_keeps_the_heap_small() {
        let mut t = Timers::new();
        for k in 0..100_000u64 {
            t.set(7u8, ms(k));
        }
        assert!(t.heap.len() <= 70);
        assert_eq!(t.next_deadline(), Some(ms(99_999)));
    }
}
