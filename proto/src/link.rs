//! One vehicle's MAVLink link as a ground-side client sees it: what the vehicle said last
//! (heartbeat, mode, arming, position), the command in flight with its retries, and link
//! statistics. A pure state machine: messages and `now` in, messages out, no clock, no IO.

use crate::autopilot::{AUTOPILOT_COMPONENT, Flavour, Mode};
use crate::vehicle_clock::{Dated, VehicleClock};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavLandedState, MavMessage, MavModeFlag, MavResult,
};
use std::collections::VecDeque;
use std::time::Duration;

/// A command without an answer is sent again after this long (MAVLink command protocol).
pub const COMMAND_RETRY: Duration = Duration::from_millis(500);
/// Attempts of one command before it counts as unanswered.
pub const COMMAND_ATTEMPTS: u8 = 5;
/// STATUSTEXTs kept for error messages.
const TEXTS_KEPT: usize = 8;
/// Heartbeats that must agree before a change of mode or arming is believed: one forged or
/// corrupt frame does not take a vehicle out of the formation.
pub const HEARTBEAT_CONFIRMATIONS: u8 = 2;
/// No position of a vehicle lies farther than this from its origin (m).
pub const REACH_M: f32 = 100_000.0;
/// No multirotor moves faster than this (m/s): a sample that says otherwise is dropped.
pub const SPEED_BOUND: f64 = 30.0;
/// Slack of the speed bound (m), for estimator steps.
const JUMP_SLACK_M: f64 = 1.0;
/// A sample's clock may run ahead of ours by this much between two samples (s).
const CLOCK_SLACK_S: f64 = 1.0;

/// A COMMAND_LONG for the autopilot of `target_system`.
pub fn command_long(
    target_system: u8,
    command: MavCmd,
    p: [f32; 7],
    confirmation: u8,
) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system,
        target_component: AUTOPILOT_COMPONENT,
        confirmation,
    })
}

/// The latest `LOCAL_POSITION_NED` of a vehicle, in its own local frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Telemetry {
    pub time_boot_ms: u32,
    pub ned: [f32; 3],
    pub vel: [f32; 3],
    /// When it was received (the caller's clock).
    pub received: Duration,
    /// When the vehicle took it, on the caller's clock (its `time_boot_ms` plus the estimated
    /// offset): what the sample's age is measured from.
    pub sampled: Duration,
    /// Counts the fresh samples of this link: a later sample has a larger serial, even across
    /// a vehicle reboot.
    pub serial: u64,
}

/// How a command ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CommandOutcome {
    Answered(MavResult),
    /// No COMMAND_ACK after [`COMMAND_ATTEMPTS`] attempts.
    Unanswered,
}

#[derive(Clone, Debug)]
struct InFlight {
    command: MavCmd,
    params: [f32; 7],
    last_sent: Duration,
    attempts: u8,
}

/// Counters for the timing report (the message timing itself is the caller's: sequence
/// numbers and inter-arrivals of every message id).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinkStats {
    pub frames: u64,
    /// Well-framed frames of message ids the dialect does not know (skipped whole).
    pub unknown_frames: u64,
    pub heartbeats: u64,
    pub telemetry: u64,
    /// Telemetry samples that arrived with an older `time_boot_ms` than the newest seen.
    pub reordered: u64,
    /// Telemetry samples dropped because a value was NaN or infinite.
    pub non_finite: u64,
    /// Telemetry samples dropped as implausible: beyond `REACH_M`, a clock that jumped ahead
    /// of ours, or a position that moved faster than `SPEED_BOUND`.
    pub out_of_reach: u64,
    pub time_jump: u64,
    pub position_jump: u64,
    /// Heartbeats whose mode or arming differed from what the link believes and were not (yet)
    /// confirmed by the next one.
    pub unconfirmed_heartbeats: u64,
}

/// What a message changed, for the caller's log and state machines.
#[derive(Clone, Debug, PartialEq)]
pub enum LinkEvent {
    FirstHeartbeat(Flavour),
    ModeChanged(Option<Mode>),
    ArmedChanged(bool),
    Telemetry,
    CommandDone(MavCmd, CommandOutcome),
    StatusText(String),
}

/// The ground-side view of one vehicle.
#[derive(Clone, Debug)]
pub struct VehicleLink {
    pub system_id: u8,
    pub flavour: Option<Flavour>,
    pub last_heartbeat: Option<Duration>,
    /// Last frame of any kind from the vehicle: what liveness is judged by, since a loaded host
    /// may delay one heartbeat while the telemetry keeps coming.
    pub last_heard: Option<Duration>,
    pub armed: bool,
    pub custom_mode: u32,
    pub mode: Option<Mode>,
    pub landed: Option<MavLandedState>,
    pub telemetry: Option<Telemetry>,
    pub clock: VehicleClock,
    in_flight: Option<InFlight>,
    pub texts: VecDeque<String>,
    pub stats: LinkStats,
    /// A changed (custom_mode, armed) seen in this many consecutive heartbeats.
    pending_state: Option<((u32, bool), u8)>,
}

impl VehicleLink {
    /// `flavour`: use this instead of the heartbeat's autopilot field.
    pub fn new(system_id: u8, flavour: Option<Flavour>) -> Self {
        Self {
            system_id,
            flavour,
            last_heartbeat: None,
            last_heard: None,
            armed: false,
            custom_mode: 0,
            mode: None,
            landed: None,
            telemetry: None,
            clock: VehicleClock::new(),
            in_flight: None,
            texts: VecDeque::new(),
            stats: LinkStats::default(),
            pending_state: None,
        }
    }

    /// Whether a frame with `header` comes from this vehicle's autopilot.
    pub fn is_ours(&self, header: &MavHeader) -> bool {
        header.system_id == u32::from(self.system_id) && header.component_id == AUTOPILOT_COMPONENT
    }

    fn note_frame(&mut self, now: Duration) {
        self.last_heard = Some(now);
    }

    /// A well-framed frame of a message id the dialect does not know: it still carries a
    /// sequence number and shows the vehicle is alive.
    pub fn handle_unknown(&mut self, now: Duration, header: &MavHeader) {
        if self.is_ours(header) {
            self.stats.unknown_frames += 1;
            self.note_frame(now);
        }
    }

    /// Takes in a message from this vehicle's autopilot (the caller routes by system id).
    pub fn handle(
        &mut self,
        now: Duration,
        header: &MavHeader,
        msg: &MavMessage,
        events: &mut Vec<LinkEvent>,
    ) {
        if !self.is_ours(header) {
            return;
        }
        self.stats.frames += 1;
        self.note_frame(now);
        match msg {
            MavMessage::HEARTBEAT(hb) => {
                self.stats.heartbeats += 1;
                if self.flavour.is_none() {
                    self.flavour = Flavour::from_mav_autopilot(hb.autopilot);
                }
                if self.last_heartbeat.is_none()
                    && let Some(f) = self.flavour
                {
                    events.push(LinkEvent::FirstHeartbeat(f));
                }
                self.last_heartbeat = Some(now);
                let armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                let first = self.stats.heartbeats == 1;
                let seen = (hb.custom_mode, armed);
                if !first && seen == (self.custom_mode, self.armed) {
                    self.pending_state = None;
                    return;
                }
                let votes = match self.pending_state {
                    Some((s, n)) if s == seen => n + 1,
                    _ => 1,
                };
                if !first && votes < HEARTBEAT_CONFIRMATIONS {
                    self.pending_state = Some((seen, votes));
                    self.stats.unconfirmed_heartbeats += 1;
                    return;
                }
                self.pending_state = None;
                if armed != self.armed {
                    self.armed = armed;
                    events.push(LinkEvent::ArmedChanged(armed));
                }
                let mode = self.flavour.and_then(|f| Mode::decode(f, hb.custom_mode));
                // Every change of custom_mode counts, also between modes outside `Mode`.
                if hb.custom_mode != self.custom_mode || first {
                    self.custom_mode = hb.custom_mode;
                    self.mode = mode;
                    events.push(LinkEvent::ModeChanged(mode));
                }
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                self.stats.telemetry += 1;
                let vals = [p.x, p.y, p.z, p.vx, p.vy, p.vz];
                if vals.iter().any(|v| !v.is_finite()) {
                    self.stats.non_finite += 1;
                    return;
                }
                if [p.x, p.y, p.z].iter().any(|v| v.abs() > REACH_M) {
                    self.stats.out_of_reach += 1;
                    return;
                }
                if let Some(prev) = &self.telemetry
                    && p.time_boot_ms > prev.time_boot_ms
                {
                    let ahead = f64::from(p.time_boot_ms - prev.time_boot_ms) / 1e3;
                    let ours = now.saturating_sub(prev.received).as_secs_f64();
                    if ahead > ours + CLOCK_SLACK_S {
                        self.stats.time_jump += 1;
                        return;
                    }
                }
                let sampled = match self.clock.date(p.time_boot_ms, now) {
                    Dated::Fresh(t) => t,
                    Dated::Late => {
                        self.stats.reordered += 1;
                        return;
                    }
                };
                if let Some(prev) = &self.telemetry {
                    let d = ((p.x - prev.ned[0]).powi(2)
                        + (p.y - prev.ned[1]).powi(2)
                        + (p.z - prev.ned[2]).powi(2))
                    .sqrt();
                    let dt = sampled.saturating_sub(prev.sampled).as_secs_f64();
                    if f64::from(d) > SPEED_BOUND * dt + JUMP_SLACK_M {
                        self.stats.position_jump += 1;
                        return;
                    }
                }
                let serial = self.telemetry.map_or(0, |t| t.serial + 1);
                self.telemetry = Some(Telemetry {
                    time_boot_ms: p.time_boot_ms,
                    ned: [p.x, p.y, p.z],
                    vel: [p.vx, p.vy, p.vz],
                    received: now,
                    sampled,
                    serial,
                });
                events.push(LinkEvent::Telemetry);
            }
            MavMessage::EXTENDED_SYS_STATE(s) => self.landed = Some(s.landed_state),
            MavMessage::COMMAND_ACK(ack) => {
                if let Some(f) = &self.in_flight
                    && f.command == ack.command
                {
                    if ack.result == MavResult::MAV_RESULT_IN_PROGRESS {
                        // Still working: wait without resending.
                        self.in_flight.as_mut().unwrap().last_sent = now;
                        return;
                    }
                    self.in_flight = None;
                    events.push(LinkEvent::CommandDone(
                        ack.command,
                        CommandOutcome::Answered(ack.result),
                    ));
                }
            }
            MavMessage::STATUSTEXT(t) => {
                let text = t
                    .text
                    .to_str()
                    .unwrap_or("")
                    .trim_end_matches('\0')
                    .to_owned();
                if self.texts.len() == TEXTS_KEPT {
                    self.texts.pop_front();
                }
                self.texts.push_back(text.clone());
                events.push(LinkEvent::StatusText(text));
            }
            _ => {}
        }
    }

    /// Whether anything arrived from the vehicle within `timeout`.
    pub fn alive(&self, now: Duration, timeout: Duration) -> bool {
        self.last_heard
            .is_some_and(|t| now.saturating_sub(t) <= timeout)
    }

    /// The latest telemetry if the vehicle took it no longer than `max_age` ago.
    pub fn fresh_telemetry(&self, now: Duration, max_age: Duration) -> Option<&Telemetry> {
        self.telemetry
            .as_ref()
            .filter(|t| now.saturating_sub(t.sampled) <= max_age)
    }

    pub fn command_pending(&self) -> bool {
        self.in_flight.is_some()
    }

    /// Starts a COMMAND_LONG (replacing any command in flight) and returns its first transmission.
    pub fn start_command(
        &mut self,
        now: Duration,
        command: MavCmd,
        params: [f32; 7],
    ) -> MavMessage {
        self.in_flight = Some(InFlight {
            command,
            params,
            last_sent: now,
            attempts: 1,
        });
        self.command_message(command, params, 0)
    }

    fn command_message(&self, command: MavCmd, p: [f32; 7], confirmation: u8) -> MavMessage {
        command_long(self.system_id, command, p, confirmation)
    }

    /// Resends the command in flight when its answer is overdue, or gives up on it.
    pub fn poll_command(
        &mut self,
        now: Duration,
        events: &mut Vec<LinkEvent>,
    ) -> Option<MavMessage> {
        let f = self.in_flight.as_mut()?;
        if now < f.last_sent + COMMAND_RETRY {
            return None;
        }
        if f.attempts >= COMMAND_ATTEMPTS {
            let command = f.command;
            self.in_flight = None;
            events.push(LinkEvent::CommandDone(command, CommandOutcome::Unanswered));
            return None;
        }
        f.attempts += 1;
        f.last_sent = now;
        let (command, params, confirmation) = (f.command, f.params, f.attempts - 1);
        Some(self.command_message(command, params, confirmation))
    }

    /// When [`VehicleLink::poll_command`] next has something to do.
    pub fn next_deadline(&self) -> Option<Duration> {
        self.in_flight.as_ref().map(|f| f.last_sent + COMMAND_RETRY)
    }

    /// The last STATUSTEXTs, joined, for error messages.
    pub fn recent_texts(&self) -> String {
        self.texts.iter().cloned().collect::<Vec<_>>().join(" | ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        COMMAND_ACK_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot, MavState, MavType,
    };

    fn hdr(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 3,
            component_id: 1,
            sequence: seq,
        }
    }

    fn heartbeat(custom_mode: u32, armed: bool) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: if armed {
                MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                    | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            } else {
                MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            },
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    #[test]
    fn heartbeat_detects_flavour_mode_and_arming() {
        let mut l = VehicleLink::new(3, None);
        let mut ev = Vec::new();
        l.handle(Duration::ZERO, &hdr(0), &heartbeat(6 << 16, false), &mut ev);
        assert_eq!(l.flavour, Some(Flavour::Px4));
        assert_eq!(l.mode, Some(Mode::Offboard));
        assert!(ev.contains(&LinkEvent::FirstHeartbeat(Flavour::Px4)));
        ev.clear();
        // A change is believed on the second heartbeat that shows it.
        l.handle(
            Duration::from_millis(500),
            &hdr(1),
            &heartbeat(6 << 16, true),
            &mut ev,
        );
        assert!(ev.is_empty() && !l.armed);
        l.handle(
            Duration::from_secs(1),
            &hdr(2),
            &heartbeat(6 << 16, true),
            &mut ev,
        );
        assert_eq!(ev, vec![LinkEvent::ArmedChanged(true)]);
        assert!(l.alive(Duration::from_secs(3), Duration::from_secs(3)));
        assert_eq!(l.last_heartbeat, Some(Duration::from_secs(1)));
        assert!(!l.alive(Duration::from_millis(4001), Duration::from_secs(3)));
        // One forged heartbeat (AUTO.LOITER) between two true ones changes nothing.
        ev.clear();
        let loiter = (4 << 16) | (3 << 24);
        for (k, cm) in [(3u8, loiter), (4, 6 << 16), (5, 6 << 16)] {
            l.handle(
                Duration::from_secs(1),
                &hdr(k),
                &heartbeat(cm, true),
                &mut ev,
            );
        }
        assert!(ev.is_empty(), "{ev:?}");
        assert_eq!(l.mode, Some(Mode::Offboard));
        assert_eq!(l.stats.unconfirmed_heartbeats, 2);
        // Another system's heartbeat is not ours.
        let other = MavHeader {
            system_id: 4,
            ..hdr(2)
        };
        l.handle(
            Duration::from_secs(2),
            &other,
            &heartbeat(0, false),
            &mut ev,
        );
        l.handle(
            Duration::from_secs(2),
            &other,
            &heartbeat(0, false),
            &mut ev,
        );
        assert_eq!(l.mode, Some(Mode::Offboard));
    }

    #[test]
    fn implausible_samples_are_dropped_with_their_reason() {
        let mut l = VehicleLink::new(3, Some(Flavour::Px4));
        let mut ev = Vec::new();
        let pos = |t: u32, x: f32| {
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t,
                x,
                ..Default::default()
            })
        };
        let ms = Duration::from_millis;
        l.handle(ms(0), &hdr(0), &pos(100_000, 1.0), &mut ev);
        // 20 ms later: 1e30 m, NaN, a 10 m jump, and a clock 4e6 s ahead.
        l.handle(ms(20), &hdr(1), &pos(100_020, 1e30), &mut ev);
        l.handle(ms(20), &hdr(2), &pos(100_020, f32::NAN), &mut ev);
        l.handle(ms(20), &hdr(3), &pos(100_020, 11.0), &mut ev);
        l.handle(ms(20), &hdr(4), &pos(4_000_000_000, 1.0), &mut ev);
        let st = &l.stats;
        assert_eq!(
            (
                st.out_of_reach,
                st.non_finite,
                st.position_jump,
                st.time_jump
            ),
            (1, 1, 1, 1)
        );
        // The true stream goes on.
        l.handle(ms(40), &hdr(5), &pos(100_040, 1.04), &mut ev);
        assert_eq!(l.telemetry.unwrap().time_boot_ms, 100_040);
        // A reboot: time_boot_ms starts again; accepted.
        l.handle(ms(5000), &hdr(6), &pos(300, 1.0), &mut ev);
        assert_eq!(l.telemetry.unwrap().time_boot_ms, 300);
        assert_eq!(l.clock.reboots, 1);
    }

    #[test]
    fn late_samples_are_dropped_and_fresh_ones_age() {
        let mut l = VehicleLink::new(3, Some(Flavour::ArduPilot));
        let mut ev = Vec::new();
        let pos = |t| {
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t,
                x: 1.0,
                ..Default::default()
            })
        };
        l.handle(Duration::ZERO, &hdr(250), &pos(100), &mut ev);
        l.handle(Duration::from_millis(20), &hdr(253), &pos(120), &mut ev);
        l.handle(Duration::from_millis(40), &hdr(2), &pos(110), &mut ev);
        assert_eq!(l.stats.reordered, 1);
        assert_eq!(l.telemetry.unwrap().time_boot_ms, 120);
        assert!(
            l.fresh_telemetry(Duration::from_millis(100), Duration::from_millis(100))
                .is_some()
        );
        assert!(
            l.fresh_telemetry(Duration::from_millis(200), Duration::from_millis(100))
                .is_none()
        );
    }

    #[test]
    fn commands_retry_then_give_up_or_complete() {
        let mut l = VehicleLink::new(3, Some(Flavour::Px4));
        let mut ev = Vec::new();
        let ms = Duration::from_millis;
        let first = l.start_command(
            ms(0),
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        assert!(
            matches!(first, MavMessage::COMMAND_LONG(ref c) if c.target_system == 3 && c.confirmation == 0)
        );
        assert!(l.poll_command(ms(100), &mut ev).is_none());
        let again = l.poll_command(ms(500), &mut ev).unwrap();
        assert!(matches!(again, MavMessage::COMMAND_LONG(ref c) if c.confirmation == 1));
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        });
        l.handle(ms(600), &hdr(0), &ack, &mut ev);
        assert_eq!(
            ev,
            vec![LinkEvent::CommandDone(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                CommandOutcome::Answered(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
            )]
        );
        assert!(!l.command_pending());
        ev.clear();
        l.start_command(ms(1000), MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]);
        let mut t = 1000;
        while l.command_pending() {
            t += 500;
            l.poll_command(ms(t), &mut ev);
        }
        assert_eq!(
            ev,
            vec![LinkEvent::CommandDone(
                MavCmd::MAV_CMD_NAV_LAND,
                CommandOutcome::Unanswered
            )]
        );
    }
}
