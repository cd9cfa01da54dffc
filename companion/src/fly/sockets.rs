//! The sockets under a flight or a monitor. Every `udpout` link shares one local socket (per
//! bind address): a burst of telemetry from a hundred vehicles is then one wake-up of the
//! flight's task and a few `recvmmsg` calls instead of a hundred tasks woken, and a step's
//! set-points leave in a few `sendmmsg` calls. A datagram's link is told by its source address, which for a
//! `udpout` link is the configured one; anything else goes to the socket's first link, whose
//! routing refuses it as it refused a stranger before. A `udpin` link keeps its own socket,
//! bound where the scenario says.

use super::driver::Clock;
use anyhow::{Context, Result};
use proto::endpoint::Endpoint;
use rustc_hash::FxHashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::task::Poll;
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;

/// Datagrams per `recvmmsg` / `sendmmsg` call. A send batch is also how many datagrams go
/// out before the first of them is counted as sent (latency), so it stays small.
const RECV_BATCH: usize = 32;
pub(crate) const SEND_BATCH: usize = 16;
/// Receive slot size: MAVLink over UDP packs frames up to an MTU; a larger datagram is cut
/// here and its tail parsed as garbage (and logged).
const SLOT: usize = 8192;
/// Kernel buffers asked for on a shared socket (the kernel caps them at its maximum): a
/// burst of every vehicle's telemetry must fit while the reader is busy.
const SHARED_BUFFER: usize = 4 << 20;

/// Which link a datagram on one socket belongs to.
#[derive(Debug, Default)]
struct Demux {
    by_peer: FxHashMap<SocketAddr, usize>,
    first: usize,
}

impl Demux {
    fn link(&self, from: SocketAddr) -> usize {
        self.by_peer.get(&from).copied().unwrap_or(self.first)
    }
}

/// One datagram to send from `link`'s socket to `to`.
#[derive(Debug)]
pub(crate) struct Outgoing {
    pub link: usize,
    pub to: SocketAddr,
    pub bytes: Vec<u8>,
}

pub(crate) struct Sockets {
    socks: Vec<Arc<UdpSocket>>,
    demux: Vec<Arc<Demux>>,
    of_link: Vec<usize>,
    /// The kernel stamps arrivals ([`stamp_arrivals`]), so readers take in the stamps.
    stamp: bool,
}

/// The local address a link's socket binds: `udpin` where it says; `udpout` an ephemeral
/// port on loopback for a loopback peer, on every interface otherwise.
fn bind_address(ep: Endpoint) -> SocketAddr {
    match ep {
        Endpoint::UdpIn(a) => a,
        Endpoint::UdpOut(a) => {
            let host = if a.ip().is_loopback() {
                IpAddr::V4(Ipv4Addr::LOCALHOST)
            } else {
                IpAddr::V4(Ipv4Addr::UNSPECIFIED)
            };
            SocketAddr::new(host, 0)
        }
    }
}

async fn bind(ep: Endpoint, addr: SocketAddr) -> Result<UdpSocket> {
    UdpSocket::bind(addr).await.with_context(|| {
        format!("cannot bind {ep} (local {addr}): is another program using the port?")
    })
}

impl Sockets {
    /// Opens the sockets for `endpoints` (one per link, in link order); with `stamp`, the
    /// kernel stamps each datagram's arrival ([`stamp_arrivals`]).
    pub async fn bind(endpoints: &[Endpoint], stamp: bool) -> Result<Self> {
        let mut s = Self {
            socks: Vec::new(),
            demux: Vec::new(),
            of_link: Vec::with_capacity(endpoints.len()),
            stamp,
        };
        let mut shared: FxHashMap<SocketAddr, usize> = FxHashMap::default();
        let mut demux: Vec<Demux> = Vec::new();
        for (link, &ep) in endpoints.iter().enumerate() {
            let addr = bind_address(ep);
            let k = match (ep, shared.get(&addr)) {
                (Endpoint::UdpOut(_), Some(&k)) => k,
                _ => {
                    let sock = bind(ep, addr).await?;
                    if stamp {
                        stamp_arrivals(&sock);
                    }
                    if let Endpoint::UdpOut(_) = ep {
                        shared.insert(addr, s.socks.len());
                        grow_buffers(&sock);
                    }
                    s.socks.push(Arc::new(sock));
                    demux.push(Demux {
                        by_peer: FxHashMap::default(),
                        first: link,
                    });
                    s.socks.len() - 1
                }
            };
            if let Endpoint::UdpOut(peer) = ep {
                demux[k].by_peer.insert(peer, link);
            }
            s.of_link.push(k);
        }
        s.demux = demux.into_iter().map(Arc::new).collect();
        Ok(s)
    }

    /// The local address of `link`'s socket, for the port map.
    pub fn local_addr(&self, link: usize) -> String {
        self.socks[self.of_link[link]]
            .local_addr()
            .map(|a| a.to_string())
            .unwrap_or_default()
    }

    /// Every socket's reader, for the task that handles the datagrams ([`Inbox`]).
    pub fn inbox(&self, clock: &Clock) -> Inbox {
        Inbox {
            socks: self.socks.clone(),
            readers: self
                .demux
                .iter()
                .map(|d| Reader::new(d.clone(), self.stamp))
                .collect(),
            clock: clock.clone(),
            current: 0,
        }
    }

    /// Sends `batch` in order, consecutive datagrams of one socket a system call at a time
    /// (waiting while a socket is full); returns how many left.
    pub async fn send(&self, batch: &[Outgoing]) -> u64 {
        let mut sent = 0;
        let mut rest = batch;
        while let Some(first) = rest.first() {
            let k = self.of_link[first.link];
            let run = rest
                .iter()
                .take_while(|o| self.of_link[o.link] == k)
                .count();
            sent += send_run(&self.socks[k], &rest[..run]).await;
            rest = &rest[run..];
        }
        sent
    }
}

/// Bigger kernel buffers for a socket many vehicles share; the defaults hold about two
/// hundred small datagrams.
fn grow_buffers(sock: &UdpSocket) {
    use nix::sys::socket::{setsockopt, sockopt};
    for r in [
        setsockopt(sock, sockopt::RcvBuf, &SHARED_BUFFER),
        setsockopt(sock, sockopt::SndBuf, &SHARED_BUFFER),
    ] {
        if let Err(e) = r {
            tracing::debug!(error = %e, "cannot grow a socket buffer");
        }
    }
}

/// Asks the kernel to stamp each datagram's arrival (`SO_TIMESTAMPNS`): a latency then
/// starts when the datagram reached the host, time queued in the socket included, not when
/// the reader got to it.
fn stamp_arrivals(sock: &UdpSocket) {
    #[cfg(target_os = "linux")]
    if let Err(e) =
        nix::sys::socket::setsockopt(sock, nix::sys::socket::sockopt::ReceiveTimestampns, &true)
    {
        tracing::debug!(error = %e, "no kernel receive timestamps");
    }
    #[cfg(not(target_os = "linux"))]
    let _ = sock;
}

/// A kernel arrival stamp older than this is not believed (the wall clock was stepped), and
/// the datagram counts as arriving when it was read.
const MAX_STAMP_AGE: Duration = Duration::from_secs(1);

/// The instant a datagram arrived, from its kernel stamp (`arrived`, wall-clock time since
/// the Unix epoch) and the instant and wall-clock time of its reading.
fn arrival(read_at: Instant, read_wall: Option<Duration>, arrived: Option<Duration>) -> Instant {
    arrived
        .zip(read_wall)
        .and_then(|(a, now)| now.checked_sub(a))
        .filter(|age| *age <= MAX_STAMP_AGE)
        .and_then(|age| read_at.checked_sub(age))
        .unwrap_or(read_at)
}

/// Sends datagrams all from one socket; counts those that left.
async fn send_run(sock: &UdpSocket, run: &[Outgoing]) -> u64 {
    let (mut done, mut sent) = (0, 0);
    while done < run.len() {
        let chunk = &run[done..run.len().min(done + SEND_BATCH)];
        match sock.try_io(tokio::io::Interest::WRITABLE, || mmsg::send(sock, chunk)) {
            Ok(n) => {
                let n = n.clamp(1, chunk.len());
                done += n;
                sent += n;
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if sock.writable().await.is_err() {
                    break;
                }
            }
            Err(e) => {
                // One datagram refused (e.g. no route to its destination): skip it.
                tracing::debug!(error = %e, to = %chunk[0].to, "send failed");
                done += 1;
            }
        }
    }
    sent as u64
}

/// A datagram taken in, lent from its reader's slot until the reader reads again.
#[derive(Debug)]
pub(crate) struct Incoming<'a> {
    pub link: usize,
    pub from: SocketAddr,
    pub bytes: &'a [u8],
    /// Wall instant of arrival, for latency: the kernel's stamp where the sockets ask for
    /// one ([`stamp_arrivals`]), else when it was read.
    pub at: Instant,
    /// Flight-clock time when it was read (what the core sees).
    pub t: Duration,
}

/// A datagram taken in and kept: what a flight taking turns reads in its turn.
#[cfg(any(test, feature = "sitl"))]
#[derive(Debug)]
pub(crate) struct Datagram {
    pub link: usize,
    pub from: SocketAddr,
    pub bytes: Vec<u8>,
    /// See [`Incoming::at`].
    pub at: Instant,
}

#[cfg(any(test, feature = "sitl"))]
impl Incoming<'_> {
    fn to_owned(&self) -> Datagram {
        Datagram {
            link: self.link,
            from: self.from,
            bytes: self.bytes.to_vec(),
            at: self.at,
        }
    }
}

/// What one socket's reading needs: its slots, the batch last read into them, its
/// demultiplexer and whether it takes in arrival stamps. The flight's [`Inbox`] and a flight
/// taking turns both read through it.
pub(crate) struct Reader {
    slots: Vec<Vec<u8>>,
    got: Vec<Received>,
    /// How many of `got` have been lent out.
    lent: usize,
    /// When `got` was read: the instant, wall-clock time since the Unix epoch (where stamps
    /// are taken in) and flight time.
    read: (Instant, Option<Duration>, Duration),
    demux: Arc<Demux>,
    stamp: bool,
}

impl Reader {
    fn new(demux: Arc<Demux>, stamp: bool) -> Self {
        Self {
            slots: vec![vec![0u8; SLOT]; RECV_BATCH],
            got: Vec::with_capacity(RECV_BATCH),
            lent: 0,
            read: (Instant::now(), None, Duration::ZERO),
            demux,
            stamp,
        }
    }

    /// Whether datagrams of the last read are still to be lent out.
    fn pending(&self) -> bool {
        self.lent < self.got.len()
    }

    /// Reads what `sock` holds, up to a batch, into the slots without waiting; `WouldBlock`
    /// when it holds nothing. The socket's readiness is cleared whenever the read showed it
    /// empty, whether or not it brought datagrams. The last batch must have been lent out.
    fn fill(&mut self, sock: &UdpSocket, clock: &Clock) -> std::io::Result<()> {
        debug_assert!(
            !self.pending(),
            "a read would overwrite datagrams not yet lent"
        );
        let (slots, got, stamp) = (&mut self.slots, &mut self.got, self.stamp);
        // Emptied here, not in `mmsg::recv`: a socket that is not ready never reaches the read,
        // and the last batch must not be taken again.
        got.clear();
        self.lent = 0;
        let r = sock.try_io(tokio::io::Interest::READABLE, || {
            // A read that proved the socket empty clears its readiness at once, its datagrams
            // kept, instead of after one more read that would fail: that read was a second
            // system call per wake-up where vehicles send on their own phases. Tokio keeps
            // any readiness that came after it looked, so a datagram arriving meanwhile wakes.
            match mmsg::recv(sock, slots, got, stamp)? {
                Drained::Yes => Err(std::io::ErrorKind::WouldBlock.into()),
                Drained::Unknown => Ok(()),
            }
        });
        match r {
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock && !self.got.is_empty() => {}
            r => r?,
        }
        let read_wall = stamp
            .then(|| std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH))
            .and_then(Result::ok);
        self.read = (Instant::now(), read_wall, clock.now());
        Ok(())
    }

    /// The next datagram of the last read.
    fn lend(&mut self) -> Option<Incoming<'_>> {
        let r = *self.got.get(self.lent)?;
        let slot = &self.slots[self.lent];
        self.lent += 1;
        let (read_at, read_wall, t) = self.read;
        Some(Incoming {
            link: self.demux.link(r.from),
            from: r.from,
            bytes: &slot[..r.len.min(SLOT)],
            at: arrival(read_at, read_wall, r.arrived),
            t,
        })
    }

    /// Takes what `sock` holds, up to a batch, into `out` without waiting; `WouldBlock` when
    /// it holds nothing (as [`Reader::fill`]).
    #[cfg(any(test, feature = "sitl"))]
    fn take(
        &mut self,
        sock: &UdpSocket,
        clock: &Clock,
        out: &mut Vec<Datagram>,
    ) -> std::io::Result<()> {
        self.fill(sock, clock)?;
        while let Some(d) = self.lend() {
            out.push(d.to_owned());
        }
        Ok(())
    }
}

/// Every socket of a flight or a monitor, read on the task that handles the datagrams: a
/// wake-up reads a batch and lends its datagrams out of the slots they were read into, with
/// no reader task, channel or copy between the kernel and the core.
pub(crate) struct Inbox {
    socks: Vec<Arc<UdpSocket>>,
    readers: Vec<Reader>,
    clock: Clock,
    /// The reader read last; the next wait looks at the one after it first, so that a socket
    /// that never empties cannot starve the others.
    current: usize,
}

impl Inbox {
    /// The next datagram already read, without waiting.
    pub fn next(&mut self) -> Option<Incoming<'_>> {
        let k = (0..self.readers.len())
            .map(|k| (self.current + k) % self.readers.len())
            .find(|&k| self.readers[k].pending())?;
        self.current = k;
        self.readers[k].lend()
    }

    /// The `n` datagrams the bundled SITL sent in its turn ([`sitl_sim::turns::read_batch`]),
    /// ordered by link; what did come when some are missing after the turns' timeout.
    #[cfg(feature = "sitl")]
    pub async fn read_turn(&mut self, n: u64) -> Vec<Datagram> {
        let (readers, clock) = (&mut self.readers, &self.clock);
        let read = |k: usize, sock: &UdpSocket, batch: &mut Vec<Datagram>| {
            readers[k].take(sock, clock, batch)
        };
        match sitl_sim::turns::read_batch(&self.socks, n, read, |d| d.link).await {
            Ok(b) | Err(b) => b,
        }
    }

    /// Whether datagrams already read are still to be handed out.
    pub fn pending(&self) -> bool {
        self.readers.iter().any(Reader::pending)
    }

    /// Waits until a socket holds datagrams, then reads a batch of them for [`Inbox::next`];
    /// a failed read is logged and brings nothing. Nothing is lost when the wait is dropped.
    /// Call it only when nothing is pending.
    pub async fn fill(&mut self) {
        let n = self.socks.len();
        let start = (self.current + 1) % n.max(1);
        let (socks, readers, clock) = (&self.socks, &mut self.readers, &self.clock);
        let r = std::future::poll_fn(|cx| {
            for k in (0..n).map(|k| (start + k) % n) {
                // Every socket that is not ready registers the waker, so whichever becomes
                // readable wakes us; one that proves empty clears its readiness and is
                // asked again, to register.
                loop {
                    match socks[k].poll_recv_ready(cx) {
                        Poll::Ready(Ok(())) => match readers[k].fill(&socks[k], clock) {
                            Ok(()) => return Poll::Ready(Ok(k)),
                            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                            Err(e) => return Poll::Ready(Err(e)),
                        },
                        Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                        Poll::Pending => break,
                    }
                }
            }
            Poll::Pending
        })
        .await;
        match r {
            Ok(k) => self.current = k,
            Err(e) => {
                // An ICMP "port unreachable" for an earlier send: not fatal, but do not spin.
                tracing::debug!(error = %e, "receive failed");
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
        }
    }
}

/// Whether a read left its socket empty.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Drained {
    /// Fewer datagrams came than were asked for: the queue was empty when the kernel looked.
    Yes,
    /// The batch came back full (or the read takes one datagram by design): more may wait.
    Unknown,
}

/// One datagram taken in: its length, its source and, where the kernel stamps arrivals, when
/// it arrived (wall-clock time since the Unix epoch).
#[derive(Clone, Copy, Debug)]
struct Received {
    len: usize,
    from: SocketAddr,
    arrived: Option<Duration>,
}

/// A datagram longer than a slot was cut: said once as a warning (a flood of them must not
/// flood the log), then at debug level.
#[cfg_attr(not(target_os = "linux"), allow(dead_code))]
fn truncated() {
    static SAID: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if SAID.swap(true, std::sync::atomic::Ordering::Relaxed) {
        tracing::debug!(slot = SLOT, "a datagram longer than a slot was cut");
    } else {
        tracing::warn!(
            slot = SLOT,
            "a datagram longer than a slot was cut (said once)"
        );
    }
}

mod mmsg;

#[cfg(test)]
mod tests;
