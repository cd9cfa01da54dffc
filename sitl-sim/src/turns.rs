//! Turn-taking between the simulation and one in-process client: exact lock-step over real
//! sockets.
//!
//! The echo gate of [`crate::TimeMode::Lockstep`] works with any client, but it has to guess
//! with a wall-clock timeout when an answer will not come (a sample lost to an injected
//! fault, a vehicle that died), and a client reading sim time while the clock moves sees
//! receive times that depend on the scheduler. A client in the same process can do better:
//! the two sides take turns. On its turn a side handles every datagram the other sent in the
//! other's turn, then acts, and hands over with the count of datagrams it sent. The sim moves
//! its clock only on its own turn, to the earlier of its next event and the client's next
//! deadline. Every input of either side is then a function of the seed alone: the run is
//! deterministic bit for bit, under any fault, and no wait is ever timed on the wall.
//!
//! Datagrams are still real UDP on loopback; only the hand-over goes through memory.

use std::sync::Arc;
use std::sync::Mutex;
use std::time::Duration;
use tokio::sync::{Notify, mpsc};

/// Wall time after which a side that still misses datagrams the other said it sent goes on
/// without them (a datagram lost in the kernel; never seen on loopback). It only guards
/// against a hang and is logged: determinism holds as long as it never fires.
pub const MISSING_DATAGRAM_TIMEOUT: Duration = Duration::from_secs(5);

/// Datagrams a side sends in one turn at most; the rest wait for its next turn at the same
/// instant. Within a turn nobody reads, so a burst must fit the receiving socket's buffer:
/// 250 vehicles behind one port overflowed Linux's default 208 KiB. 64 small frames fit it
/// with room to spare.
pub const MAX_DATAGRAMS_PER_TURN: usize = 64;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Holder {
    Client,
    Sim,
    Closed,
}

#[derive(Clone, Copy, Debug)]
struct State {
    holder: Holder,
    /// Datagrams the side that handed over sent during its turn.
    sent: u64,
    /// The client's next deadline (sim time), as of its last hand-over.
    client_deadline: Duration,
    /// Hand-overs so far.
    turns: u64,
}

/// One side's end of the turn-taking; clone it for the other side.
#[derive(Clone, Debug)]
pub struct Turns {
    shared: Arc<Shared>,
}

/// The state behind a lock held for a few instructions (never across an await), and one
/// `Notify` per side: a hand-over wakes exactly the side it is for (or leaves it a permit),
/// which costs a fraction of a `watch` channel's broadcast, twice per control period.
#[derive(Debug)]
struct Shared {
    state: Mutex<State>,
    sim: Notify,
    client: Notify,
}

impl Shared {
    fn notify(&self, who: Holder) -> &Notify {
        match who {
            Holder::Sim => &self.sim,
            Holder::Client | Holder::Closed => &self.client,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state
            .lock()
            .expect("the turn state's lock is never held across a panic")
    }

    fn state(&self) -> State {
        *self.lock()
    }
}

/// What the client said when it handed the turn to the sim.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClientHandover {
    pub sent: u64,
    pub deadline: Duration,
}

impl Default for Turns {
    fn default() -> Self {
        Self::new()
    }
}

impl Turns {
    /// The client holds the first turn: it speaks first, as a companion connecting does.
    pub fn new() -> Self {
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(State {
                    holder: Holder::Client,
                    sent: 0,
                    client_deadline: Duration::ZERO,
                    turns: 0,
                }),
                sim: Notify::new(),
                client: Notify::new(),
            }),
        }
    }

    fn hand_over(&self, to: Holder, sent: u64, deadline: Option<Duration>) {
        {
            let mut s = self.shared.lock();
            if s.holder == Holder::Closed {
                return;
            }
            s.holder = to;
            s.sent = sent;
            if let Some(d) = deadline {
                s.client_deadline = d;
            }
            s.turns += 1;
        }
        self.shared.notify(to).notify_one();
    }

    /// The client ends its turn: it sent `sent` datagrams and next needs the clock at
    /// `deadline`.
    pub fn give_sim(&self, sent: u64, deadline: Duration) {
        self.hand_over(Holder::Sim, sent, Some(deadline));
    }

    /// The sim ends its turn, having sent `sent` datagrams to the client.
    pub fn give_client(&self, sent: u64) {
        self.hand_over(Holder::Client, sent, None);
    }

    /// Waits for the sim's turn; `None` once closed.
    pub async fn sim_turn(&mut self) -> Option<ClientHandover> {
        let s = self.wait_for(Holder::Sim).await?;
        Some(ClientHandover {
            sent: s.sent,
            deadline: s.client_deadline,
        })
    }

    /// Waits for the client's turn and returns how many datagrams the sim sent; `None` once
    /// closed.
    pub async fn client_turn(&mut self) -> Option<u64> {
        Some(self.wait_for(Holder::Client).await?.sent)
    }

    async fn wait_for(&mut self, who: Holder) -> Option<State> {
        loop {
            // A hand-over between the look and the wait leaves a permit: nothing is missed.
            let woken = self.shared.notify(who).notified();
            let s = self.shared.state();
            if s.holder == Holder::Closed {
                return None;
            }
            if s.holder == who {
                return Some(s);
            }
            woken.await;
        }
    }

    /// Whether the client holds the turn now.
    pub fn is_client_turn(&self) -> bool {
        self.shared.state().holder == Holder::Client
    }

    /// Hand-overs so far (both directions).
    pub fn count(&self) -> u64 {
        self.shared.state().turns
    }

    /// Ends the turn-taking: whoever waits is woken with `None`.
    pub fn close(&self) {
        self.shared.lock().holder = Holder::Closed;
        self.shared.sim.notify_one();
        self.shared.client.notify_one();
    }
}

/// Every one of the `n` datagrams the other side sent in its turn, in a fixed order: sorted
/// by `socket` (stable, so each socket's datagrams stay in arrival order), whatever order
/// the socket readers delivered them in. `Err` with what did arrive when some are still
/// missing after [`MISSING_DATAGRAM_TIMEOUT`] (`None` when the channel closed).
pub async fn receive_batch<T>(
    rx: &mut mpsc::Receiver<T>,
    n: u64,
    socket: impl Fn(&T) -> usize,
) -> Result<Vec<T>, Option<Vec<T>>> {
    let mut batch = Vec::with_capacity(n.min(4096) as usize);
    let mut complete = true;
    while (batch.len() as u64) < n {
        match tokio::time::timeout(MISSING_DATAGRAM_TIMEOUT, rx.recv()).await {
            Ok(Some(d)) => batch.push(d),
            Ok(None) => return Err(None),
            Err(_) => {
                tracing::warn!(
                    missing = n - batch.len() as u64,
                    "lock-step turns: datagrams the other side sent did not arrive; going on"
                );
                complete = false;
                break;
            }
        }
    }
    batch.sort_by_key(|d| socket(d));
    if complete {
        Ok(batch)
    } else {
        Err(Some(batch))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn turns_alternate_and_carry_counts_and_the_deadline() {
        let mut client = Turns::new();
        let mut sim = client.clone();
        assert!(client.is_client_turn());
        let s = tokio::spawn(async move {
            let h = sim.sim_turn().await.unwrap();
            assert_eq!(h.sent, 3);
            assert_eq!(h.deadline, Duration::from_millis(20));
            sim.give_client(7);
            let h = sim.sim_turn().await.unwrap();
            assert_eq!(h.sent, 0);
            sim.close();
        });
        assert_eq!(client.client_turn().await, Some(0), "the client starts");
        client.give_sim(3, Duration::from_millis(20));
        assert_eq!(client.client_turn().await, Some(7));
        client.give_sim(0, Duration::from_millis(40));
        s.await.unwrap();
        assert_eq!(client.client_turn().await, None, "closed");
        assert_eq!(client.count(), 3);
    }

    #[tokio::test]
    async fn a_batch_is_ordered_by_socket_and_stable_within_one() {
        let (tx, mut rx) = mpsc::channel(16);
        for d in [(2, 'a'), (0, 'b'), (2, 'c'), (1, 'd'), (0, 'e'), (9, 'x')] {
            tx.send(d).await.unwrap();
        }
        let b = receive_batch(&mut rx, 5, |d| d.0).await.unwrap();
        let order: String = b.iter().map(|d| d.1).collect();
        assert_eq!(order, "bedac");
        assert_eq!(
            rx.recv().await,
            Some((9, 'x')),
            "the next turn's stays queued"
        );
        drop(tx);
        assert_eq!(receive_batch(&mut rx, 1, |d| d.0).await.err(), Some(None));
    }

    #[tokio::test]
    async fn closing_wakes_a_waiting_side() {
        let mut sim = Turns::new();
        let client = sim.clone();
        let w = tokio::spawn(async move { sim.sim_turn().await });
        tokio::task::yield_now().await;
        client.close();
        assert_eq!(w.await.unwrap(), None);
    }
}
