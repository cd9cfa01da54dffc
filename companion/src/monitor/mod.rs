//! `companion monitor`: listens to MAVLink links without commanding anything and keeps the
//! same message timing as a flight (every message id of every sender, per window and over the
//! run), for soak-testing a vehicle's link or another program's traffic.
//!
//! [`MonitorCore`] is the whole logic, a state machine with no IO and no clock in the style of
//! the flight core: datagrams and `now` in; datagrams (a GCS heartbeat, only when asked for),
//! closed windows and the next deadline out. [`driver`] moves it over UDP on the wall clock.

pub mod driver;

use crate::fly::outbox::{OUR_COMPONENT_ID, OUR_SYSTEM_ID, TlogBuffer};
use crate::timing::{SourceKey, Timing, TimingConfig, WindowReport};
use mavlink::MavHeader;
use proto::autopilot::gcs_heartbeat;
use proto::endpoint::Endpoint;
use proto::scenario::Soak;
use proto::wire::{self, Frame, WireStats};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::time::Duration;

/// A GCS heartbeat, when asked for, goes to every peer this often.
const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);

/// What the monitor hands out.
#[derive(Clone, Debug, PartialEq)]
pub enum Output {
    Transmit {
        link: usize,
        to: SocketAddr,
        bytes: Vec<u8>,
    },
    Window(Box<WindowReport>),
    /// Call `handle_timeout` then (or on a datagram before).
    Timeout(Duration),
}

pub struct MonitorCore {
    timing: Timing,
    wire: WireStats,
    /// Where each link's peer is: a `udpout` address, or the first sender a `udpin` link heard.
    peers: Vec<Option<SocketAddr>>,
    endpoints: Vec<Endpoint>,
    heartbeat: bool,
    next_heartbeat: Duration,
    sequence: u8,
    tlog: Option<TlogBuffer>,
    out: VecDeque<Output>,
    now: Duration,
}

impl MonitorCore {
    /// `heartbeat`: send a GCS heartbeat to every peer each second (some autopilots stream
    /// only to a ground station they hear); `tlog`: keep a .tlog of what is heard, stamped
    /// `epoch_us` + the monitor's clock.
    pub fn new(endpoints: Vec<Endpoint>, soak: &Soak, heartbeat: bool, tlog: Option<u64>) -> Self {
        // No set-points are sent, so the control period the set-point jitter is measured
        // against does not matter.
        let mut timing = Timing::new(TimingConfig::from_soak(soak, 0.02));
        // Everything heard is judged, from the start (a stream's rate only from the first
        // window after it was first heard).
        timing.set_checking(Duration::ZERO, true);
        Self {
            peers: endpoints
                .iter()
                .map(|e| match e {
                    Endpoint::UdpOut(a) => Some(*a),
                    Endpoint::UdpIn(_) => None,
                })
                .collect(),
            endpoints,
            timing,
            wire: WireStats::default(),
            heartbeat,
            next_heartbeat: Duration::ZERO,
            sequence: 0,
            tlog: tlog.map(TlogBuffer::new),
            out: VecDeque::new(),
            now: Duration::ZERO,
        }
    }

    pub fn endpoints(&self) -> &[Endpoint] {
        &self.endpoints
    }

    pub fn timing(&self) -> &Timing {
        &self.timing
    }

    pub fn wire_stats(&self) -> WireStats {
        self.wire
    }

    pub fn tlog_bytes(&mut self) -> Option<&mut Vec<u8>> {
        self.tlog.as_mut().map(|t| &mut t.bytes)
    }

    pub fn tlog_frames(&self) -> u64 {
        self.tlog.as_ref().map_or(0, |t| t.frames)
    }

    pub fn now(&self) -> Duration {
        self.now
    }

    /// One datagram heard on `link` from `from` at `now`.
    pub fn handle_datagram(&mut self, now: Duration, link: usize, from: SocketAddr, bytes: &[u8]) {
        self.now = self.now.max(now);
        let now = self.now;
        if self.peers[link].is_none() {
            self.peers[link] = Some(from);
        }
        let (timing, tlog) = (&mut self.timing, &mut self.tlog);
        wire::parse_frames(bytes, &mut self.wire, |f| {
            let (h, id, raw) = match f {
                Frame::Message(h, m, raw) => (h, mavlink::Message::message_id(&m), raw),
                Frame::Unknown(h, id, raw) => (h, id, raw),
            };
            if let Some(t) = tlog.as_mut() {
                t.record(now, raw);
            }
            let Ok(system_id) = u8::try_from(h.system_id) else {
                return;
            };
            let key = SourceKey {
                link,
                system_id,
                component_id: h.component_id,
            };
            timing.heard(now, key, h.sequence, id);
        });
    }

    /// Runs what is due at `now`: the heartbeat and the window's end.
    pub fn handle_timeout(&mut self, now: Duration) {
        self.now = self.now.max(now);
        let now = self.now;
        if self.heartbeat && now >= self.next_heartbeat {
            self.next_heartbeat = now + HEARTBEAT_PERIOD;
            let header = MavHeader {
                system_id: OUR_SYSTEM_ID,
                component_id: OUR_COMPONENT_ID,
                sequence: self.sequence,
            };
            self.sequence = self.sequence.wrapping_add(1);
            let bytes = wire::frame(header, &gcs_heartbeat());
            for (link, peer) in self.peers.iter().enumerate() {
                if let Some(to) = *peer {
                    self.out.push_back(Output::Transmit {
                        link,
                        to,
                        bytes: bytes.clone(),
                    });
                }
            }
        }
        if now >= self.timing.deadline() {
            let w = self.timing.close_window(now);
            self.out.push_back(Output::Window(Box::new(w)));
        }
    }

    /// Closes the last, partial window (at the end of the run).
    pub fn close_window(&mut self) -> WindowReport {
        self.timing.close_window(self.now)
    }

    pub fn poll_output(&mut self) -> Output {
        if let Some(o) = self.out.pop_front() {
            return o;
        }
        let mut next = self.timing.deadline();
        if self.heartbeat {
            next = next.min(self.next_heartbeat);
        }
        Output::Timeout(next)
    }
}
