//! The sockets over real loopback sockets: demultiplexing, cut datagrams, kernel stamps
//! and reading that leaves nothing behind.

use super::*;

/// The inbox's next datagram, kept, waiting for one where none is read yet (a hang guard
/// only: every datagram a test waits for is already sent).
async fn next(inbox: &mut Inbox) -> Datagram {
    let until = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(d) = inbox.next() {
            return d.to_owned();
        }
        tokio::time::timeout_at(until, inbox.fill())
            .await
            .expect("a sent datagram reaches the inbox");
    }
}

/// A hundred `udpout` peers on one shared socket: every datagram each sends arrives once,
/// on the link of its sender, and a batch sent to all reaches each peer.
#[tokio::test]
async fn shared_socket_demultiplexes_by_source_and_loses_nothing() {
    let n = 100;
    let peers: Vec<std::net::UdpSocket> = (0..n)
        .map(|_| std::net::UdpSocket::bind("127.0.0.1:0").unwrap())
        .collect();
    let endpoints: Vec<Endpoint> = peers
        .iter()
        .map(|p| Endpoint::UdpOut(p.local_addr().unwrap()))
        .collect();
    let sockets = Sockets::bind(&endpoints, true).await.unwrap();
    assert_eq!(sockets.socks.len(), 1);
    let clock = Clock::Wall {
        start: Instant::now(),
    };
    let mut inbox = sockets.inbox(&clock);
    let ours: SocketAddr = sockets.local_addr(0).parse().unwrap();
    let rounds = 20;
    for r in 0..rounds {
        for (i, p) in peers.iter().enumerate() {
            p.send_to(&[i as u8, r as u8], ours).unwrap();
        }
    }
    let mut seen = vec![0usize; n];
    for _ in 0..n * rounds {
        let d = next(&mut inbox).await;
        assert_eq!(d.bytes[0] as usize, d.link, "{d:?}");
        seen[d.link] += 1;
    }
    assert!(seen.iter().all(|&c| c == rounds), "{seen:?}");
    // A datagram longer than a slot arrives cut, on its sender's link, and nothing stalls.
    peers[7].send_to(&[7u8; SLOT + 1000], ours).unwrap();
    peers[8].send_to(&[8u8; 3], ours).unwrap();
    let d = next(&mut inbox).await;
    assert_eq!((d.link, d.bytes.len()), (7, SLOT));
    let d = next(&mut inbox).await;
    assert_eq!((d.link, d.bytes.len()), (8, 3));
    let batch: Vec<Outgoing> = (0..n)
        .map(|i| Outgoing {
            link: i,
            to: peers[i].local_addr().unwrap(),
            bytes: vec![i as u8; 40],
        })
        .collect();
    assert_eq!(sockets.send(&batch).await, n as u64);
    let mut buf = [0u8; 64];
    for (i, p) in peers.iter().enumerate() {
        let (len, from) = p.recv_from(&mut buf).unwrap();
        assert_eq!((len, buf[0] as usize, from), (40, i, ours));
    }
}

/// A datagram's latency starts at its arrival, as the kernel stamped it, not when the
/// reader took it in: one that waited in the socket before any reader ran carries an
/// instant from before the readers started. Without stamps it carries its reading.
///
/// The kernel turns stamping on for the whole system with deferred work the first time a
/// socket asks, and stamps at reading until then; so the stamped case may take a few
/// attempts on a machine where no socket asked before.
#[cfg(target_os = "linux")]
#[tokio::test]
async fn a_datagram_carries_its_kernel_arrival_time() {
    /// (when the datagram says it arrived, an instant after it was sent and before the
    /// readers started)
    async fn one(stamp: bool) -> (Instant, Instant) {
        let peer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let sockets = Sockets::bind(&[Endpoint::UdpOut(peer.local_addr().unwrap())], stamp)
            .await
            .unwrap();
        let ours: SocketAddr = sockets.local_addr(0).parse().unwrap();
        peer.send_to(&[1, 2, 3], ours).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        let before_readers = Instant::now();
        let clock = Clock::Wall {
            start: Instant::now(),
        };
        let d = next(&mut sockets.inbox(&clock)).await;
        assert_eq!(d.bytes, [1, 2, 3]);
        (d.at, before_readers)
    }
    let (at, before) = one(false).await;
    assert!(at >= before, "unstamped, yet {at:?} before {before:?}");
    let mut attempts = 0;
    loop {
        attempts += 1;
        let (at, before) = one(true).await;
        if at < before {
            break;
        }
        assert!(
            attempts < 100,
            "never stamped at arrival: {at:?} after {before:?}"
        );
    }
}

/// A read that finds fewer datagrams than a batch clears the socket's readiness with them
/// taken; a datagram sent after it still wakes the reader, and none is lost or read twice,
/// whether datagrams come one at a time or in bursts that fill a batch.
#[tokio::test]
async fn reading_until_a_short_batch_loses_nothing() {
    let peer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let sockets = Sockets::bind(&[Endpoint::UdpOut(peer.local_addr().unwrap())], false)
        .await
        .unwrap();
    let ours: SocketAddr = sockets.local_addr(0).parse().unwrap();
    let sock = sockets.socks[0].clone();
    let mut reader = Reader::new(sockets.demux[0].clone(), false);
    let clock = Clock::Wall {
        start: Instant::now(),
    };
    let mut got = Vec::new();
    let mut next = 0u16;
    // Hang guard only: every datagram is already queued or on its way when we wait.
    let guard = Duration::from_secs(30);
    for burst in [1, 1, 3, RECV_BATCH, RECV_BATCH + 5, 1, 2 * RECV_BATCH] {
        for _ in 0..burst {
            peer.send_to(&next.to_le_bytes(), ours).unwrap();
            next += 1;
        }
        let want = got.len() + burst;
        while got.len() < want {
            tokio::time::timeout(guard, sock.readable())
                .await
                .expect("a queued datagram wakes the reader")
                .unwrap();
            match reader.take(&sock, &clock, &mut got) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => panic!("{e}"),
            }
        }
        // The short batch that ended the burst left the socket empty and said so.
        let e = reader.take(&sock, &clock, &mut got).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::WouldBlock);
    }
    let seq: Vec<u16> = got
        .iter()
        .map(|d| u16::from_le_bytes([d.bytes[0], d.bytes[1]]))
        .collect();
    assert_eq!(seq, (0..next).collect::<Vec<_>>());
}

/// Two sockets, a shared `udpout` one and a `udpin` one, each sent more than a batch at a
/// time: the inbox hands out every datagram once, each socket's in the order sent, and takes
/// turns between the sockets rather than emptying one first.
#[tokio::test]
async fn the_inbox_reads_every_socket_in_turn_and_loses_nothing() {
    let peer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let inbound = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let listen = inbound.local_addr().unwrap();
    drop(inbound);
    let endpoints = [
        Endpoint::UdpOut(peer.local_addr().unwrap()),
        Endpoint::UdpIn(listen),
    ];
    let sockets = Sockets::bind(&endpoints, false).await.unwrap();
    assert_eq!(sockets.socks.len(), 2);
    let ours: SocketAddr = sockets.local_addr(0).parse().unwrap();
    let other = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let n = 3 * RECV_BATCH as u16;
    for k in 0..n {
        peer.send_to(&k.to_le_bytes(), ours).unwrap();
        other.send_to(&k.to_le_bytes(), listen).unwrap();
    }
    let clock = Clock::Wall {
        start: Instant::now(),
    };
    let mut inbox = sockets.inbox(&clock);
    let mut got: [Vec<u16>; 2] = [Vec::new(), Vec::new()];
    let mut first_switch = None;
    for k in 0..2 * n as usize {
        let d = next(&mut inbox).await;
        if d.link == 1 && first_switch.is_none() {
            first_switch = Some(k);
        }
        got[d.link].push(u16::from_le_bytes([d.bytes[0], d.bytes[1]]));
    }
    assert_eq!(got[0], (0..n).collect::<Vec<_>>());
    assert_eq!(got[1], (0..n).collect::<Vec<_>>());
    // The second socket's first datagram came after at most one batch of the first's.
    assert!(
        first_switch.is_some_and(|k| k <= RECV_BATCH),
        "{first_switch:?}"
    );
}
