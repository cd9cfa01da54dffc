//! Which vehicle a frame belongs to and where its answers go: one table for the whole core,
//! so routing by system id happens once.
//!
//! Each link is one local socket (one endpoint of the scenario). A vehicle is known by its
//! (link, system id). Its peer address is pinned: for `udpout` it is the configured address;
//! for `udpin` it is where the vehicle was first heard. Frames claiming the vehicle's system
//! id from any other address are dropped and counted, never routed to; a pinned `udpin` peer
//! may move only after it has been silent for the liveness timeout (a vehicle that rebooted
//! and bound a new port).

use proto::endpoint::Endpoint;
use rustc_hash::FxHashMap;
use std::net::SocketAddr;
use std::time::Duration;

/// What became of one received frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    Vehicle(usize),
    /// The vehicle spoke from a new address after its old one went silent.
    Repinned {
        vehicle: usize,
        from: SocketAddr,
    },
    /// No vehicle with this system id on this link.
    UnknownSystem,
    /// A known system id from an address other than the vehicle's pinned one.
    Foreign,
}

/// Counters of frames and sends the routing refused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RouteStats {
    /// Frames from system ids no vehicle of this link has.
    pub unknown_system: u64,
    /// Frames with a vehicle's system id from another address than its pinned one.
    pub foreign_source: u64,
    /// Messages for a `udpin` vehicle not heard yet (nowhere to send).
    pub unroutable_transmits: u64,
    pub repinned: u64,
}

#[derive(Clone, Copy, Debug)]
struct Peer {
    addr: SocketAddr,
    last: Duration,
}

#[derive(Clone, Debug)]
pub struct Routing {
    endpoints: Vec<Endpoint>,
    seq: Vec<u8>,
    vehicle_link: Vec<usize>,
    peers: Vec<Option<Peer>>,
    by_system: FxHashMap<(usize, u8), usize>,
    repin_after: Duration,
    pub stats: RouteStats,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("system id {system_id} is listed twice on {endpoint}")]
pub struct DuplicateSystem {
    pub system_id: u8,
    pub endpoint: Endpoint,
}

impl Routing {
    /// One link per distinct endpoint, in order of first use. `repin_after`: how long a pinned
    /// `udpin` peer must be silent before the vehicle may be heard from another address.
    pub fn new(
        vehicles: impl IntoIterator<Item = (u8, Endpoint)>,
        repin_after: Duration,
    ) -> Result<Self, DuplicateSystem> {
        let mut r = Self {
            endpoints: Vec::new(),
            seq: Vec::new(),
            vehicle_link: Vec::new(),
            peers: Vec::new(),
            by_system: FxHashMap::default(),
            repin_after,
            stats: RouteStats::default(),
        };
        for (i, (system_id, ep)) in vehicles.into_iter().enumerate() {
            let link = match r.endpoints.iter().position(|e| *e == ep) {
                Some(k) => k,
                None => {
                    r.endpoints.push(ep);
                    r.seq.push(0);
                    r.endpoints.len() - 1
                }
            };
            if r.by_system.insert((link, system_id), i).is_some() {
                return Err(DuplicateSystem {
                    system_id,
                    endpoint: ep,
                });
            }
            r.vehicle_link.push(link);
            r.peers.push(match ep {
                Endpoint::UdpOut(a) => Some(Peer {
                    addr: a,
                    last: Duration::ZERO,
                }),
                Endpoint::UdpIn(_) => None,
            });
        }
        Ok(r)
    }

    /// The endpoints, one per link: the driver opens one socket for each.
    pub fn endpoints(&self) -> &[Endpoint] {
        &self.endpoints
    }

    pub fn link_of(&self, vehicle: usize) -> usize {
        self.vehicle_link[vehicle]
    }

    /// Where vehicle `i` is answered, once known.
    pub fn peer(&self, vehicle: usize) -> Option<SocketAddr> {
        self.peers[vehicle].map(|p| p.addr)
    }

    /// Routes one frame from `system_id`, received on `link` from `from` at `now`.
    pub fn route(&mut self, now: Duration, link: usize, from: SocketAddr, system_id: u8) -> Route {
        let Some(&v) = self.by_system.get(&(link, system_id)) else {
            self.stats.unknown_system += 1;
            return Route::UnknownSystem;
        };
        let udpin = matches!(self.endpoints[link], Endpoint::UdpIn(_));
        match &mut self.peers[v] {
            Some(p) if p.addr == from => {
                p.last = now;
                Route::Vehicle(v)
            }
            Some(p) if udpin && now.saturating_sub(p.last) > self.repin_after => {
                let old = p.addr;
                *p = Peer {
                    addr: from,
                    last: now,
                };
                self.stats.repinned += 1;
                Route::Repinned {
                    vehicle: v,
                    from: old,
                }
            }
            Some(_) => {
                self.stats.foreign_source += 1;
                Route::Foreign
            }
            slot @ None => {
                *slot = Some(Peer {
                    addr: from,
                    last: now,
                });
                Route::Vehicle(v)
            }
        }
    }

    /// Where a message for vehicle `i` goes: (link, address); `None` before a `udpin`
    /// vehicle is heard.
    pub fn destination(&self, vehicle: usize) -> Option<(usize, SocketAddr)> {
        Some((self.vehicle_link[vehicle], self.peers[vehicle]?.addr))
    }

    /// The link, destination and next sequence number of a message for vehicle `i`; `None`
    /// (counted) when a `udpin` vehicle has not been heard yet.
    pub fn address(&mut self, vehicle: usize) -> Option<(usize, SocketAddr, u8)> {
        let link = self.vehicle_link[vehicle];
        let Some(p) = self.peers[vehicle] else {
            self.stats.unroutable_transmits += 1;
            return None;
        };
        let seq = self.seq[link];
        self.seq[link] = seq.wrapping_add(1);
        Some((link, p.addr, seq))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn udpin_pins_the_first_address_and_refuses_others() {
        let ep: Endpoint = "udpin:127.0.0.1:14550".parse().unwrap();
        let mut r = Routing::new([(1, ep), (2, ep)], Duration::from_secs(3)).unwrap();
        assert_eq!(r.endpoints().len(), 1);
        assert_eq!(r.address(0), None);
        assert_eq!(r.stats.unroutable_transmits, 1);
        let s = Duration::from_secs;
        assert_eq!(
            r.route(s(0), 0, addr("127.0.0.1:5000"), 1),
            Route::Vehicle(0)
        );
        assert_eq!(r.route(s(1), 0, addr("127.0.0.1:6666"), 1), Route::Foreign);
        assert_eq!(
            r.route(s(1), 0, addr("127.0.0.1:5001"), 2),
            Route::Vehicle(1)
        );
        assert_eq!(
            r.route(s(1), 0, addr("127.0.0.1:5000"), 9),
            Route::UnknownSystem
        );
        assert_eq!(r.address(0), Some((0, addr("127.0.0.1:5000"), 0)));
        assert_eq!(r.address(1), Some((0, addr("127.0.0.1:5001"), 1)));
        // Silent for longer than the timeout: a new address takes over.
        assert_eq!(
            r.route(s(5), 0, addr("127.0.0.1:7000"), 1),
            Route::Repinned {
                vehicle: 0,
                from: addr("127.0.0.1:5000")
            }
        );
        assert_eq!(r.route(s(5), 0, addr("127.0.0.1:5000"), 1), Route::Foreign);
        assert_eq!((r.stats.foreign_source, r.stats.unknown_system), (2, 1));
    }

    #[test]
    fn udpout_accepts_only_the_configured_address() {
        let a: Endpoint = "udpout:127.0.0.1:14580".parse().unwrap();
        let b: Endpoint = "udpout:127.0.0.1:14581".parse().unwrap();
        let mut r = Routing::new([(1, a), (2, b)], Duration::from_secs(3)).unwrap();
        let t = Duration::from_secs(100);
        assert_eq!(r.route(t, 0, addr("127.0.0.1:14580"), 1), Route::Vehicle(0));
        assert_eq!(r.route(t, 0, addr("127.0.0.1:14999"), 1), Route::Foreign);
        // System 2 is known on the other link only.
        assert_eq!(
            r.route(t, 0, addr("127.0.0.1:14580"), 2),
            Route::UnknownSystem
        );
        assert_eq!(r.address(1).map(|a| a.1), Some(addr("127.0.0.1:14581")));
    }

    #[test]
    fn a_system_id_twice_on_one_link_is_refused() {
        let ep: Endpoint = "udpin:0.0.0.0:14550".parse().unwrap();
        let e = Routing::new([(3, ep), (3, ep)], Duration::from_secs(3)).unwrap_err();
        assert_eq!(e.system_id, 3);
    }
}
