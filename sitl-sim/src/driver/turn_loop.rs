//! The driver's turn-taking loop with an in-process client ([`crate::turns`]).

use super::{Ctrl, Datagram, Driver};
use crate::fleet::Route;
use crate::turns;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

impl Driver {
    /// Turn-taking with the in-process client (see [`crate::turns`]): on each turn, the
    /// datagrams the client sent, then the fleet at the same instant (immediate answers),
    /// else the clock to the earlier of the fleet's next event and the client's deadline.
    pub(super) async fn run_turns(&mut self, ctrl: &mut mpsc::UnboundedReceiver<Ctrl>) {
        let Some(mut turns) = self.turns.clone() else {
            return;
        };
        // Read in this order; a datagram's route is its socket's place in it.
        let sockets: Vec<Arc<UdpSocket>> =
            self.shared.iter().chain(&self.sockets).cloned().collect();
        let mut buf = vec![0u8; 65_536];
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
            self.receive_batch(h.sent, &sockets, &mut buf).await;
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

    /// Ingests the `n` datagrams the client sent in its turn, read from `sockets` (the
    /// shared ports, then the vehicles' own) in a fixed order.
    async fn receive_batch(&mut self, n: u64, sockets: &[Arc<UdpSocket>], buf: &mut [u8]) {
        let shared = self.shared.len();
        let read = |k: usize, sock: &UdpSocket, batch: &mut Vec<(usize, Datagram)>| {
            let (len, from) = sock.try_recv_from(buf)?;
            let route = if k < shared {
                Route::Shared(k)
            } else {
                Route::Vehicle(k - shared)
            };
            let bytes = buf[..len].to_vec();
            batch.push((k, Datagram { route, from, bytes }));
            Ok(())
        };
        let batch = match turns::read_batch(sockets, n, read, |d| d.0).await {
            Ok(b) => b,
            Err(b) => {
                self.fleet.lockstep_timeout_missing();
                b
            }
        };
        for (_, d) in batch {
            self.ingest(d);
        }
    }
}
