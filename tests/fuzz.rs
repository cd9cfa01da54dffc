//! Hostile datagrams for the fuzz tests and the fuzz rate example: random bytes, truncated
//! and bit-flipped frames, and frames whose CRC is right but whose contents are wild (random
//! payloads of real message ids, NaN and 1e30 floats, random signatures, MAVLink 1).

use companion::fly::{CoreOptions, FlightCore, VehicleSpec};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, Message};
use proto::endpoint::Endpoint;
use proto::wire;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::net::SocketAddr;

/// Message ids the companion and the simulated autopilots act on, and a few they skip.
const IDS: [u32; 14] = [0, 1, 30, 32, 33, 76, 77, 84, 86, 111, 148, 242, 253, 66];

/// Floats that break naive code.
const WILD: [f32; 6] = [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e30, -1e30, 0.0];

/// What kind of hostile frame to make.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Random,
    Truncated,
    BitFlipped,
    /// CRC-valid, random payload of a real message id (and sometimes a random signature).
    Wild,
    /// CRC-valid MAVLink 1.
    WildV1,
}

/// A seeded source of hostile datagrams.
pub struct Fuzzer {
    rng: ChaCha8Rng,
    /// System ids the frames claim to come from.
    pub systems: Vec<u8>,
}

impl Fuzzer {
    pub fn new(seed: u64, systems: Vec<u8>) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            systems,
        }
    }

    fn system(&mut self) -> u8 {
        if self.rng.random_bool(0.8) && !self.systems.is_empty() {
            self.systems[self.rng.random_range(0..self.systems.len())]
        } else {
            self.rng.random()
        }
    }

    fn header(&mut self) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.system()),
            component_id: if self.rng.random_bool(0.7) {
                1
            } else {
                self.rng.random()
            },
            sequence: self.rng.random(),
        }
    }

    fn float(&mut self) -> f32 {
        if self.rng.random_bool(0.5) {
            WILD[self.rng.random_range(0..WILD.len())]
        } else {
            self.rng.random_range(-1e4..1e4)
        }
    }

    /// A well-formed frame of a message the link layers act on.
    pub fn valid_frame(&mut self) -> Vec<u8> {
        let h = self.header();
        let msg = match self.rng.random_range(0..4) {
            0 => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: self.rng.random(),
                x: self.float(),
                y: self.float(),
                z: self.float(),
                vx: self.float(),
                vy: self.float(),
                vz: self.float(),
            }),
            1 => MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.rng.random(),
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: if self.rng.random_bool(0.5) {
                    MavAutopilot::MAV_AUTOPILOT_PX4
                } else {
                    MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
                },
                base_mode: MavModeFlag::from_bits_truncate(self.rng.random()),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }),
            2 => MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                result: MavResult::MAV_RESULT_DENIED,
            }),
            _ => MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: self.rng.random(),
                target_system: self.system(),
                target_component: 1,
                x: self.float(),
                y: self.float(),
                z: self.float(),
                vx: self.float(),
                vy: self.float(),
                vz: self.float(),
                ..Default::default()
            }),
        };
        wire::frame(h, &msg)
    }

    /// A MAVLink 2 frame with a right CRC around a random payload of a real message id.
    fn wild(&mut self) -> Vec<u8> {
        let id = if self.rng.random_bool(0.9) {
            IDS[self.rng.random_range(0..IDS.len())]
        } else {
            self.rng.random_range(0..1 << 24)
        };
        let len: u8 = self.rng.random();
        let signed = self.rng.random_bool(0.1);
        let h = self.header();
        let mut f = vec![
            0xFD,
            len,
            u8::from(signed),
            0,
            h.sequence,
            h.system_id as u8,
            h.component_id,
        ];
        f.extend_from_slice(&id.to_le_bytes()[..3]);
        for _ in 0..len / 4 {
            let x = self.float();
            f.extend_from_slice(&x.to_le_bytes());
        }
        while f.len() < 10 + usize::from(len) {
            f.push(self.rng.random());
        }
        let crc = proto::wire::crc(&f[1..], MavMessage::extra_crc(id));
        f.extend_from_slice(&crc.to_le_bytes());
        if signed {
            f.extend((0..13).map(|_| self.rng.random::<u8>()));
        }
        f
    }

    fn wild_v1(&mut self) -> Vec<u8> {
        let id: u8 = IDS[self.rng.random_range(0..IDS.len())].min(255) as u8;
        let len: u8 = self.rng.random();
        let h = self.header();
        let mut f = vec![0xFE, len, h.sequence, h.system_id as u8, h.component_id, id];
        f.extend((0..len).map(|_| self.rng.random::<u8>()));
        let crc = proto::wire::crc(&f[1..], MavMessage::extra_crc(u32::from(id)));
        f.extend_from_slice(&crc.to_le_bytes());
        f
    }

    /// One hostile frame of `kind`.
    pub fn piece(&mut self, kind: Kind) -> Vec<u8> {
        match kind {
            Kind::Random => {
                let n = self.rng.random_range(0..300);
                let mut v: Vec<u8> = (0..n).map(|_| self.rng.random()).collect();
                // Start bytes where parsers look for them.
                if !v.is_empty() && self.rng.random_bool(0.5) {
                    v[0] = if self.rng.random_bool(0.7) {
                        0xFD
                    } else {
                        0xFE
                    };
                }
                v
            }
            Kind::Truncated => {
                let mut f = self.valid_frame();
                let keep = self.rng.random_range(0..f.len());
                f.truncate(keep);
                f
            }
            Kind::BitFlipped => {
                let mut f = self.valid_frame();
                for _ in 0..self.rng.random_range(1..4) {
                    let i = self.rng.random_range(0..f.len());
                    f[i] ^= 1 << self.rng.random_range(0..8);
                }
                f
            }
            Kind::Wild => self.wild(),
            Kind::WildV1 => self.wild_v1(),
        }
    }

    /// A datagram of one to three pieces drawn from `kinds`, sometimes with garbage between.
    pub fn datagram(&mut self, kinds: &[Kind]) -> Vec<u8> {
        let mut d = Vec::new();
        for _ in 0..self.rng.random_range(1..=3) {
            let k = kinds[self.rng.random_range(0..kinds.len())];
            d.extend(self.piece(k));
            if self.rng.random_bool(0.2) {
                d.push(self.rng.random());
            }
        }
        d
    }
}

/// Every kind: what a forger anywhere on the network can send.
pub const ALL: [Kind; 5] = [
    Kind::Random,
    Kind::Truncated,
    Kind::BitFlipped,
    Kind::Wild,
    Kind::WildV1,
];

/// What a broken link delivers: nothing with a right CRC.
pub const CORRUPT: [Kind; 3] = [Kind::Random, Kind::Truncated, Kind::BitFlipped];

/// Resident set size of this process (bytes), from /proc; `None` where there is none.
pub fn rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// Datagram `k` of the mix: on vehicle `k % 5`'s link, one in three from the vehicle's own
/// address `base + 1 + v` (a broken link: nothing there has a right CRC), the rest from a
/// forger elsewhere (anything, CRC-valid wild frames for every system id included).
pub fn hostile(fz: &mut Fuzzer, k: usize, base: u16) -> (SocketAddr, usize, Vec<u8>) {
    let v = k % 5;
    if k.is_multiple_of(3) {
        let own = SocketAddr::from(([127, 0, 0, 1], base + 1 + v as u16));
        (own, v, fz.datagram(&CORRUPT))
    } else {
        let elsewhere = SocketAddr::from(([10, 0, 0, 66], 5555));
        (elsewhere, v, fz.datagram(&ALL))
    }
}

/// A flight core for the narrow passage's five vehicles, as yet unconnected, at
/// 127.0.0.1:41001 and up (no tlog: the driver would write it away).
pub fn flight_core() -> FlightCore {
    let sc = crate::flights::narrow_passage();
    let specs = (0..5)
        .map(|i| VehicleSpec {
            system_id: (i + 1) as u8,
            origin: proto::v2(-20.0, i as f64),
            flavour: None,
            endpoint: Endpoint::UdpOut(format!("127.0.0.1:{}", 41_001 + i).parse().unwrap()),
        })
        .collect();
    let opts = CoreOptions {
        land: false,
        epoch_us: 0,
        tlog: false,
        signing_key: None,
        quiet_streams: false,
        soak: None,
    };
    FlightCore::new(&sc, specs, opts).unwrap()
}
