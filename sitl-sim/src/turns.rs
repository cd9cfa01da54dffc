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

use std::io;
use std::sync::Arc;
use std::sync::Mutex;
use std::task::Poll;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::sync::Notify;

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

/// Every one of the `n` datagrams the other side sent in its turn, in a fixed order, read
/// straight from the sockets on this side's own task: no reader task, no hop through a
/// channel and no wake-up per socket.
///
/// `read(k, socket, batch)` takes what socket `k` holds (one datagram or a batch of them)
/// into `batch` without waiting, and fails with `WouldBlock` when it holds nothing; it must
/// read through tokio (`try_recv_from`, `try_io`) so that an empty socket clears its
/// readiness. The sockets are read in turn, a read each, until `n` have come: when the other
/// side sent one datagram to each socket, `n` reads take them all and no read finds its
/// socket empty. Only when a pass brings nothing does the side wait, for any socket to become
/// readable. The batch is sorted by `key` (stable, so each socket's datagrams stay in arrival
/// order), so the order does not depend on when each datagram reached its socket. `Err` with what did come when some
/// are still missing after [`MISSING_DATAGRAM_TIMEOUT`].
pub async fn read_batch<T>(
    sockets: &[Arc<UdpSocket>],
    n: u64,
    mut read: impl FnMut(usize, &UdpSocket, &mut Vec<T>) -> io::Result<()>,
    key: impl Fn(&T) -> usize,
) -> Result<Vec<T>, Vec<T>> {
    let mut batch = Vec::with_capacity(n.min(4096) as usize);
    let mut give_up = None;
    while (batch.len() as u64) < n {
        let before = batch.len();
        for (k, sock) in sockets.iter().enumerate() {
            if batch.len() as u64 >= n {
                break;
            }
            match read(k, sock, &mut batch) {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                // An ICMP "port unreachable" for an earlier send: it says nothing of what
                // this socket holds, and the next read goes on.
                Err(e) => tracing::debug!(error = %e, socket = k, "receive failed"),
            }
        }
        if batch.len() > before {
            continue;
        }
        let at =
            *give_up.get_or_insert_with(|| tokio::time::Instant::now() + MISSING_DATAGRAM_TIMEOUT);
        let any_readable = std::future::poll_fn(|cx| {
            // Every socket registers the waker, so whichever becomes readable wakes us.
            let ready = sockets
                .iter()
                .fold(false, |r, s| s.poll_recv_ready(cx).is_ready() | r);
            if ready {
                Poll::Ready(())
            } else {
                Poll::Pending
            }
        });
        if tokio::time::timeout_at(at, any_readable).await.is_err() {
            tracing::warn!(
                missing = n - batch.len() as u64,
                "lock-step turns: datagrams the other side sent did not arrive; going on"
            );
            batch.sort_by_key(&key);
            return Err(batch);
        }
    }
    batch.sort_by_key(&key);
    Ok(batch)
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

    async fn sockets(n: usize) -> Vec<Arc<UdpSocket>> {
        let mut v = Vec::new();
        for _ in 0..n {
            v.push(Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap()));
        }
        v
    }

    fn read_one(k: usize, s: &UdpSocket, batch: &mut Vec<(usize, u8)>) -> io::Result<()> {
        let mut buf = [0u8; 8];
        let (len, _) = s.try_recv_from(&mut buf)?;
        assert_eq!(len, 1);
        batch.push((k, buf[0]));
        Ok(())
    }

    #[tokio::test]
    async fn a_batch_is_ordered_by_socket_and_stable_within_one() {
        let socks = sockets(3).await;
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        for (k, c) in [
            (2, b'a'),
            (0, b'b'),
            (2, b'c'),
            (1, b'd'),
            (0, b'e'),
            (2, b'x'),
        ] {
            tx.send_to(&[c], socks[k].local_addr().unwrap()).unwrap();
        }
        let b = read_batch(&socks, 5, read_one, |d| d.0).await.unwrap();
        let order: String = b.iter().map(|d| d.1 as char).collect();
        assert_eq!(order, "bedac");
        let rest = read_batch(&socks, 1, read_one, |d| d.0).await.unwrap();
        assert_eq!(rest, vec![(2, b'x')], "the next turn's stays queued");
    }

    /// A datagram that reaches its socket after the reading began is waited for.
    #[tokio::test]
    async fn a_late_datagram_is_waited_for() {
        let socks = sockets(2).await;
        let to = socks[1].local_addr().unwrap();
        let late = tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(10)).await;
            let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            tx.send_to(b"z", to).unwrap();
        });
        let b = read_batch(&socks, 1, read_one, |d| d.0).await.unwrap();
        assert_eq!(b, vec![(1, b'z')]);
        late.await.unwrap();
    }

    /// A datagram that never comes: after the timeout (on tokio's paused clock here) the turn
    /// goes on with what did come.
    #[tokio::test(start_paused = true)]
    async fn a_missing_datagram_times_out_with_what_came() {
        let socks = sockets(2).await;
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(b"q", socks[0].local_addr().unwrap()).unwrap();
        // Delivered before the clock may jump.
        socks[0].readable().await.unwrap();
        let t0 = tokio::time::Instant::now();
        let b = read_batch(&socks, 2, read_one, |d| d.0).await.unwrap_err();
        assert_eq!(b, vec![(0, b'q')]);
        assert!(t0.elapsed() >= MISSING_DATAGRAM_TIMEOUT);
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
