//! Three kinds of request and every tick touch the stream schedule, so it is kept in one place.

use super::Vehicle;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::Flavour;
use std::time::Duration;

/// Streams the simulator can send periodically, with their message ids.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    Heartbeat,
    SysStatus,
    Attitude,
    LocalPositionNed,
    GlobalPositionInt,
    ExtendedSysState,
    HomePosition,
}

impl Stream {
    pub const ALL: [Stream; 7] = [
        Stream::Heartbeat,
        Stream::SysStatus,
        Stream::Attitude,
        Stream::LocalPositionNed,
        Stream::GlobalPositionInt,
        Stream::ExtendedSysState,
        Stream::HomePosition,
    ];

    pub fn msg_id(self) -> u32 {
        match self {
            Stream::Heartbeat => HEARTBEAT_DATA::ID,
            Stream::SysStatus => SYS_STATUS_DATA::ID,
            Stream::Attitude => ATTITUDE_DATA::ID,
            Stream::LocalPositionNed => LOCAL_POSITION_NED_DATA::ID,
            Stream::GlobalPositionInt => GLOBAL_POSITION_INT_DATA::ID,
            Stream::ExtendedSysState => EXTENDED_SYS_STATE_DATA::ID,
            Stream::HomePosition => HOME_POSITION_DATA::ID,
        }
    }

    pub fn from_msg_id(id: u32) -> Option<Stream> {
        Stream::ALL.into_iter().find(|s| s.msg_id() == id)
    }

    /// The rate a stream runs at without a request: PX4's onboard-link defaults; ArduPilot
    /// sends only its heartbeat until asked.
    pub(super) fn default_interval(self, f: Flavour) -> Option<Duration> {
        let hz = |r: f64| Some(Duration::from_secs_f64(1.0 / r));
        match (f, self) {
            (_, Stream::Heartbeat) => hz(1.0),
            (Flavour::ArduPilot, _) => None,
            (Flavour::Px4, Stream::LocalPositionNed) => hz(30.0),
            (Flavour::Px4, Stream::Attitude) => hz(100.0),
            (Flavour::Px4, Stream::GlobalPositionInt) => hz(50.0),
            (Flavour::Px4, Stream::SysStatus) => hz(5.0),
            (Flavour::Px4, Stream::ExtendedSysState) => hz(5.0),
            (Flavour::Px4, Stream::HomePosition) => hz(0.5),
        }
    }

    /// The rate `interval_us = 0` ("default rate") selects: PX4's default for the stream;
    /// for streams off by default, 4 Hz (the rate MAVProxy asks stream groups for).
    fn requested_default(self, f: Flavour) -> Duration {
        self.default_interval(f)
            .unwrap_or(Duration::from_millis(250))
    }
}

impl Vehicle {
    /// The current stream interval of `s`, `None` when off.
    pub fn stream_interval(&self, s: Stream) -> Option<Duration> {
        self.streams[s as usize].0
    }

    pub(super) fn stream_allowed(&self, s: Stream, at: Duration) -> bool {
        match s {
            Stream::LocalPositionNed => self.local_position_valid(at),
            Stream::GlobalPositionInt | Stream::HomePosition => self.ready(at),
            _ => true,
        }
    }

    /// The earliest time a stream is due (a stream that waits for its data resumes then).
    pub(super) fn next_stream_due(&self) -> Duration {
        let mut next = Duration::MAX;
        for (k, s) in Stream::ALL.into_iter().enumerate() {
            if self.streams[k].0.is_some() && self.stream_allowed(s, self.streams[k].1) {
                next = next.min(self.streams[k].1);
            } else if self.streams[k].0.is_some() {
                // A stream that waits for its data (positions before the estimate) resumes then.
                next = next.min(self.streams[k].1.max(self.cfg.boot_delay));
            }
        }
        next
    }

    /// Sends every stream due by `now` and moves its slot on.
    pub(super) fn send_due_streams(&mut self, now: Duration) {
        for k in 0..Stream::ALL.len() {
            let s = Stream::ALL[k];
            let Some(iv) = self.streams[k].0 else {
                continue;
            };
            if self.streams[k].1 > now {
                continue;
            }
            if self.stream_allowed(s, now) {
                let m = self.make(s, now);
                self.outbox.push_back(m);
            }
            // Keep the schedule on its grid; skip missed slots rather than bursting.
            let mut due = self.streams[k].1 + iv;
            if due <= now {
                let behind = (now - due).as_nanos() / iv.as_nanos().max(1) + 1;
                due += iv * behind as u32;
            }
            self.streams[k].1 = due;
        }
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL.
    pub(super) fn set_message_interval(
        &mut self,
        now: Duration,
        c: &COMMAND_LONG_DATA,
    ) -> MavResult {
        use MavResult::*;
        if !(c.param1.is_finite() && c.param2.is_finite()) {
            self.stats.non_finite += 1;
            return MAV_RESULT_DENIED;
        }
        let Some(s) = Stream::from_msg_id(c.param1 as u32) else {
            return MAV_RESULT_DENIED;
        };
        let us = c.param2;
        let iv = if us < -0.5 {
            None
        } else if us < 0.5 {
            Some(s.requested_default(self.cfg.flavour))
        } else {
            // Nothing can go out faster than the physics loop runs.
            Some(Duration::from_micros(us as u64).max(self.cfg.physics_dt))
        };
        let k = s as usize;
        self.streams[k] = self.restarted(now, iv);
        MAV_RESULT_ACCEPTED
    }

    /// MAV_CMD_GET_MESSAGE_INTERVAL: answers with MESSAGE_INTERVAL for a known stream.
    pub(super) fn get_message_interval(&mut self, c: &COMMAND_LONG_DATA) -> MavResult {
        use MavResult::*;
        if !c.param1.is_finite() {
            self.stats.non_finite += 1;
            return MAV_RESULT_DENIED;
        }
        match Stream::from_msg_id(c.param1 as u32) {
            Some(s) => {
                let iv = self.streams[s as usize].0;
                self.outbox
                    .push_back(MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us: iv.map(|d| d.as_micros() as i32).unwrap_or(-1),
                        message_id: s.msg_id() as u16,
                    }));
                MAV_RESULT_ACCEPTED
            }
            None => MAV_RESULT_DENIED,
        }
    }

    pub(super) fn request_data_stream(&mut self, now: Duration, r: &REQUEST_DATA_STREAM_DATA) {
        let on = r.start_stop != 0 && r.req_message_rate > 0;
        let iv = on.then(|| Duration::from_secs_f64(1.0 / f64::from(r.req_message_rate)));
        let group: &[Stream] = match r.req_stream_id {
            MavDataStream::MAV_DATA_STREAM_ALL => &[
                Stream::SysStatus,
                Stream::Attitude,
                Stream::LocalPositionNed,
                Stream::GlobalPositionInt,
                Stream::ExtendedSysState,
            ],
            MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS => {
                &[Stream::SysStatus, Stream::ExtendedSysState]
            }
            MavDataStream::MAV_DATA_STREAM_POSITION => {
                &[Stream::LocalPositionNed, Stream::GlobalPositionInt]
            }
            MavDataStream::MAV_DATA_STREAM_EXTRA1 => &[Stream::Attitude],
            _ => &[],
        };
        for s in group {
            let iv = iv.map(|d| d.max(self.cfg.physics_dt));
            self.streams[*s as usize] = self.restarted(now, iv);
        }
    }

    /// A stream's slot restarted at `now` with interval `iv` (`None`: off): its next send on
    /// the vehicle's own grid.
    fn restarted(&self, now: Duration, iv: Option<Duration>) -> (Option<Duration>, Duration) {
        (
            iv,
            iv.map_or(now, |iv| on_grid(now, iv, self.cfg.stream_phase)),
        )
    }
}

/// `phase` within one period of `iv`: where in each period the vehicle's slots fall.
pub(super) fn phase_within(phase: Duration, iv: Duration) -> Duration {
    Duration::from_nanos((phase.as_nanos() % iv.as_nanos().max(1)) as u64)
}

/// The first instant at or after `now` on the grid of `iv` shifted by `phase`. Streams
/// restarted by a request keep the vehicle's phase, as an autopilot keeps its own schedule:
/// with phase zero every vehicle of the fleet shares one grid, so in lock-step all vehicles
/// sample at the same instants and a client sees the whole formation at once.
fn on_grid(now: Duration, iv: Duration, phase: Duration) -> Duration {
    let iv_ns = iv.as_nanos().max(1);
    let phase_ns = phase_within(phase, iv).as_nanos();
    // The grid point k iv + phase at or after now (k = 0 when now is before the phase).
    let k = now.as_nanos().saturating_sub(phase_ns).div_ceil(iv_ns);
    Duration::from_nanos(u64::try_from(k * iv_ns + phase_ns).unwrap_or(u64::MAX))
}
