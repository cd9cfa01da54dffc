//! Everything the flight core hands out, in order: datagrams, events and the next deadline;
//! plus the flight's own record of its traffic (the .tlog bytes and the message timing),
//! kept in memory for the driver to write.

use super::event::Event;
use super::routing::Routing;
use crate::timing::Timing;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use proto::signing::Signing;
use proto::wire;
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::time::Duration;

/// Our MAVLink identity: a GCS-type companion both autopilots accept.
pub const OUR_SYSTEM_ID: u32 = 255;
pub const OUR_COMPONENT_ID: u8 = 190;
/// The link id our signatures carry: one stream per vehicle system id, whatever the socket.
pub const SIGNING_LINK_ID: u8 = 0;

/// One datagram to send.
#[derive(Clone, Debug, PartialEq)]
pub struct Transmit {
    /// The link (socket) to send it from: an index into `FlightCore::endpoints`.
    pub link: usize,
    pub to: SocketAddr,
    pub bytes: Vec<u8>,
    pub vehicle: usize,
    /// A formation set-point (for the telemetry-to-set-point latency).
    pub setpoint: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Output {
    Transmit(Transmit),
    Event(Event),
    /// Nothing more to hand out: call `handle_timeout` at this time (or on a datagram before).
    /// `Duration::MAX` when no timer is armed.
    Timeout(Duration),
}

/// A .tlog in memory: each frame after an 8-byte big-endian microsecond timestamp.
#[derive(Clone, Debug, Default)]
pub struct TlogBuffer {
    /// Unix time (us) of the flight clock's zero.
    epoch_us: u64,
    pub bytes: Vec<u8>,
    pub frames: u64,
}

impl TlogBuffer {
    pub fn new(epoch_us: u64) -> Self {
        Self {
            epoch_us,
            ..Self::default()
        }
    }

    /// Records one frame at flight time `t`: stamped on the flight's own clock, so a sped-up
    /// or lock-stepped flight replays at the pace it was flown.
    pub fn record(&mut self, t: Duration, frame: &[u8]) {
        let us = self.epoch_us.saturating_add(t.as_micros() as u64);
        self.bytes.extend_from_slice(&us.to_be_bytes());
        self.bytes.extend_from_slice(frame);
        self.frames += 1;
    }
}

/// The core's way out: routing, the output queue and the traffic record.
pub struct Outbox {
    pub routing: Routing,
    pub queue: VecDeque<Output>,
    pub tlog: Option<TlogBuffer>,
    /// Message timing: every frame heard, and each vehicle's formation set-points.
    pub timing: Timing,
    /// Signs what is sent and checks what is heard, when the flight has a key.
    pub signing: Option<Signing>,
}

impl Outbox {
    pub fn new(
        routing: Routing,
        timing: Timing,
        tlog: Option<TlogBuffer>,
        signing: Option<Signing>,
    ) -> Self {
        Self {
            routing,
            queue: VecDeque::new(),
            tlog,
            timing,
            signing,
        }
    }

    pub fn event(&mut self, e: Event) {
        self.queue.push_back(Output::Event(e));
    }

    /// Frames `msg` for vehicle `i` and queues it; `setpoint` marks a formation set-point.
    /// `msg` once to each destination among `vehicles`: vehicles behind one port share it
    /// (a GCS heartbeat is for a link, not a vehicle; 250 of them to one port would reach
    /// each of the 250 vehicles 250 times).
    pub fn send_once_per_destination(
        &mut self,
        now: Duration,
        vehicles: impl IntoIterator<Item = usize>,
        msg: &MavMessage,
    ) {
        let mut seen = rustc_hash::FxHashSet::default();
        for i in vehicles {
            match self.routing.destination(i) {
                Some(d) if !seen.insert(d) => {}
                _ => self.send(now, i, msg, false),
            }
        }
    }

    pub fn send(&mut self, now: Duration, i: usize, msg: &MavMessage, setpoint: bool) {
        let Some((link, to, sequence)) = self.routing.address(i) else {
            return;
        };
        let header = MavHeader {
            system_id: OUR_SYSTEM_ID,
            component_id: OUR_COMPONENT_ID,
            sequence,
        };
        let bytes = match &mut self.signing {
            Some(s) => s.frame(now, header, msg),
            None => wire::frame(header, msg),
        };
        if let Some(t) = &mut self.tlog {
            t.record(now, &bytes);
        }
        if setpoint {
            self.timing.sent(now, i);
        }
        self.queue.push_back(Output::Transmit(Transmit {
            link,
            to,
            bytes,
            vehicle: i,
            setpoint,
        }));
    }
}
