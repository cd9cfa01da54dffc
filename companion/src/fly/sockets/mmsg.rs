//! Many datagrams per system call where the kernel has it (`recvmmsg`, `sendmmsg`), one
//! elsewhere.

#[cfg(target_os = "linux")]
pub(super) use linux::{recv, send};
#[cfg(not(target_os = "linux"))]
pub(super) use other::{recv, send};

#[cfg(target_os = "linux")]
mod linux {
    use crate::fly::sockets::{Drained, Outgoing, Received, truncated};
    use nix::sys::socket::{
        ControlMessageOwned, MsgFlags, MultiHeaders, SockaddrStorage, recvmmsg, sendmmsg,
    };
    use std::io::{IoSlice, IoSliceMut};
    use std::net::SocketAddr;
    use std::os::fd::AsRawFd;
    use std::time::Duration;

    fn storage(a: SocketAddr) -> SockaddrStorage {
        match a {
            SocketAddr::V4(a) => SockaddrStorage::from(a),
            SocketAddr::V6(a) => SockaddrStorage::from(a),
        }
    }

    fn std_addr(a: &SockaddrStorage) -> Option<SocketAddr> {
        if let Some(v4) = a.as_sockaddr_in() {
            return Some(SocketAddr::V4((*v4).into()));
        }
        a.as_sockaddr_in6().map(|v6| SocketAddr::V6((*v6).into()))
    }

    /// Sends a prefix of `chunk`; how many datagrams left (at least one, or an error).
    pub fn send(sock: &impl AsRawFd, chunk: &[Outgoing]) -> std::io::Result<usize> {
        let iovs: Vec<[IoSlice<'_>; 1]> = chunk.iter().map(|o| [IoSlice::new(&o.bytes)]).collect();
        let addrs: Vec<Option<SockaddrStorage>> =
            chunk.iter().map(|o| Some(storage(o.to))).collect();
        let mut headers = MultiHeaders::<SockaddrStorage>::preallocate(chunk.len(), None);
        let r = sendmmsg(
            sock.as_raw_fd(),
            &mut headers,
            &iovs,
            &addrs,
            [],
            MsgFlags::MSG_DONTWAIT,
        )?;
        Ok(r.count())
    }

    /// Receives what is queued, up to a datagram per slot, into `got` (which the caller has
    /// emptied); with `stamps`, room for each datagram's arrival stamp.
    pub fn recv(
        sock: &impl AsRawFd,
        slots: &mut [Vec<u8>],
        got: &mut Vec<Received>,
        stamps: bool,
    ) -> std::io::Result<Drained> {
        let mut iovs: Vec<[IoSliceMut<'_>; 1]> =
            slots.iter_mut().map(|s| [IoSliceMut::new(s)]).collect();
        let mut headers = MultiHeaders::<SockaddrStorage>::preallocate(
            iovs.len(),
            stamps.then(|| nix::cmsg_space!(nix::sys::time::TimeSpec)),
        );
        let r = recvmmsg(
            sock.as_raw_fd(),
            &mut headers,
            iovs.iter_mut(),
            MsgFlags::MSG_DONTWAIT,
            None,
        )?;
        for m in r {
            if m.flags.contains(MsgFlags::MSG_TRUNC) {
                truncated();
            }
            let arrived = m.cmsgs().ok().and_then(|mut c| {
                c.find_map(|c| match c {
                    ControlMessageOwned::ScmTimestampns(ts) => Some(Duration::new(
                        ts.tv_sec().try_into().ok()?,
                        ts.tv_nsec() as u32,
                    )),
                    _ => None,
                })
            });
            // A slot whose source cannot be read still took its datagram: keep the slots and
            // the datagrams in step.
            let from = m
                .address
                .as_ref()
                .and_then(std_addr)
                .unwrap_or(SocketAddr::from(([0, 0, 0, 0], 0)));
            got.push(Received {
                len: m.bytes,
                from,
                arrived,
            });
        }
        Ok(if got.len() < slots.len() {
            Drained::Yes
        } else {
            Drained::Unknown
        })
    }
}

/// A datagram per system call elsewhere.
#[cfg(not(target_os = "linux"))]
mod other {
    use crate::fly::sockets::{Drained, Outgoing, Received};

    pub fn send(sock: &tokio::net::UdpSocket, chunk: &[Outgoing]) -> std::io::Result<usize> {
        sock.try_send_to(&chunk[0].bytes, chunk[0].to).map(|_| 1)
    }

    pub fn recv(
        sock: &tokio::net::UdpSocket,
        slots: &mut [Vec<u8>],
        got: &mut Vec<Received>,
        _stamps: bool,
    ) -> std::io::Result<Drained> {
        let (len, from) = sock.try_recv_from(&mut slots[0])?;
        got.push(Received {
            len,
            from,
            arrived: None,
        });
        Ok(Drained::Unknown)
    }
}
