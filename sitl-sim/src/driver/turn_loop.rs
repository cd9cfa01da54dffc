//! The driver's turn-taking loop with an in-process client ([`crate::turns`]).

use super::{Ctrl, Datagram, Driver};
use crate::fleet::Route;
use crate::turns;
use std::time::Duration;
use tokio::sync::mpsc;

impl Driver {
    /// Turn-taking with the in-process client (see [`crate::turns`]): on each turn, the
    /// datagrams the client sent, then the fleet at the same instant (immediate answers),
    /// else the clock to the earlier of the fleet's next event and the client's deadline.
    pub(super) async fn run_turns(
        &mut self,
        data: &mut mpsc::Receiver<Datagram>,
        ctrl: &mut mpsc::UnboundedReceiver<Ctrl>,
    ) {
        let Some(mut turns) = self.turns.clone() else {
            return;
        };
        self.advance(Duration::ZERO);
        // Rounds in a row at one instant with nothing exchanged: a guard against a deadline
        // that never moves on.
        let mut idle = 0u32;
        loop {
            let h = tokio::select! {
                biased;
                c = ctrl.recv() => {
                    if !self.control(c) {
                        return;
                    }
                    continue;
                }
                h = turns.sim_turn() => match h {
                    Some(h) => h,
                    None => return,
                },
            };
            if !self.receive_batch(h.sent, data).await {
                return;
            }
            while let Ok(c) = ctrl.try_recv() {
                if !self.control(Some(c)) {
                    return;
                }
            }
            let now = self.fleet.now();
            self.advance(now);
            // What is still queued from this instant goes first, a turn's worth at a time.
            let mut sent = self.flush_at_most(turns::MAX_DATAGRAMS_PER_TURN);
            if sent == 0 && !self.fleet.has_transmit() {
                if self.finished() {
                    return;
                }
                let mut next = self.fleet.poll_timeout().min(h.deadline.max(now));
                if let Some(s) = self.stop_at {
                    next = next.min(s);
                }
                idle = if h.sent == 0 && next <= now {
                    idle + 1
                } else {
                    0
                };
                if idle > 3 {
                    tracing::debug!(t = ?now, "lock-step turns: no progress at one instant");
                    next = now + Duration::from_millis(1);
                }
                self.advance(next);
                self.fleet.count_lockstep_step();
                sent = self.flush_at_most(turns::MAX_DATAGRAMS_PER_TURN);
            }
            turns.give_client(sent);
        }
    }

    /// Ingests the `n` datagrams the client sent in its turn, in a fixed order. Returns
    /// false when the sockets are gone.
    async fn receive_batch(&mut self, n: u64, data: &mut mpsc::Receiver<Datagram>) -> bool {
        let key = |d: &Datagram| match d.route {
            Route::Shared(k) => k,
            Route::Vehicle(i) => i + 1 + self.shared.len(),
        };
        let batch = match turns::receive_batch(data, n, key).await {
            Ok(b) => b,
            Err(Some(b)) => {
                self.fleet.lockstep_timeout_missing();
                b
            }
            Err(None) => return false,
        };
        for d in batch {
            self.ingest(d);
        }
        true
    }
}
