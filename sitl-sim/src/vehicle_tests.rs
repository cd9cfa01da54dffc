//! The state machine in virtual time: no sockets, no clock. Timings are sim seconds and
//! match what the real autopilots were seen to do (docs/sitl.md).

use super::*;
use mavlink::{MavHeader, Message};

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn s(x: f64) -> Duration {
    Duration::from_secs_f64(x)
}

struct Rig {
    v: Vehicle,
    t: Duration,
    out: Vec<(Duration, MavMessage)>,
}

impl Rig {
    fn new(f: Flavour) -> Self {
        Self::with(VehicleConfig::new(f, 1))
    }

    fn with(cfg: VehicleConfig) -> Self {
        Self {
            v: Vehicle::new(cfg),
            t: Duration::ZERO,
            out: vec![],
        }
    }

    fn drain(&mut self) {
        while let Some(m) = self.v.poll_transmit() {
            self.out.push((self.t, m));
        }
    }

    /// Runs the machine the way a driver does, deadline to deadline, up to `until`.
    fn run_to(&mut self, until: Duration) {
        loop {
            let next = self.v.poll_timeout().max(self.t);
            if next > until {
                break;
            }
            self.t = next;
            self.v.handle_timeout(self.t);
            self.drain();
        }
        self.t = until;
        self.v.handle_timeout(until);
        self.drain();
    }

    fn run_for(&mut self, d: f64) {
        let until = self.t + s(d);
        self.run_to(until);
    }

    fn send(&mut self, m: MavMessage) {
        self.v.handle_message(self.t, GCS, &m);
        self.drain();
    }

    fn gcs_heartbeat(&mut self) {
        self.send(proto::autopilot::gcs_heartbeat());
    }

    fn cmd(&mut self, command: MavCmd, p: [f32; 7]) -> MavResult {
        let before = self.out.len();
        self.send(proto::link::command_long(1, command, p, 0));
        self.out[before..]
            .iter()
            .find_map(|(_, m)| match m {
                MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
                _ => None,
            })
            .expect("every command is acknowledged")
    }

    fn arm(&mut self) -> MavResult {
        self.cmd(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0., 0., 0., 0., 0., 0.],
        )
    }

    fn mode(&mut self, m: Mode) -> MavResult {
        let (a, b, c) = m.do_set_mode_params(self.v.cfg.flavour).unwrap();
        self.cmd(MavCmd::MAV_CMD_DO_SET_MODE, [a, b, c, 0., 0., 0., 0.])
    }

    fn interval(&mut self, id: u32, hz: f32) -> MavResult {
        self.cmd(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [id as f32, 1e6 / hz, 0., 0., 0., 0., 0.],
        )
    }

    fn sp(&mut self, mask: u16, frame: MavFrame, p: [f32; 3], v: [f32; 3], yaw: f32) {
        self.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: self.t.as_millis() as u32,
                x: p[0],
                y: p[1],
                z: p[2],
                vx: v[0],
                vy: v[1],
                vz: v[2],
                yaw,
                type_mask: PositionTargetTypemask::from_bits_truncate(mask),
                target_system: 1,
                target_component: 1,
                coordinate_frame: frame,
                ..Default::default()
            },
        ));
    }

    fn vel(&mut self, v: [f32; 3]) {
        self.sp(
            proto::autopilot::type_mask::VELOCITY,
            MavFrame::MAV_FRAME_LOCAL_NED,
            [0.0; 3],
            v,
            0.0,
        );
    }

    /// Streams velocity set-points at `hz` for `secs`.
    fn stream_vel(&mut self, v: [f32; 3], hz: f64, secs: f64) {
        let n = (secs * hz).round() as usize;
        for _ in 0..n {
            self.vel(v);
            self.run_for(1.0 / hz);
        }
    }

    fn texts(&self) -> Vec<String> {
        self.out
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::STATUSTEXT(t) => Some(
                    t.text
                        .to_str()
                        .unwrap_or("")
                        .trim_end_matches('\0')
                        .to_owned(),
                ),
                _ => None,
            })
            .collect()
    }

    fn count(&self, id: u32, from: Duration, to: Duration) -> usize {
        self.out
            .iter()
            .filter(|(t, m)| m.message_id() == id && *t >= from && *t < to)
            .count()
    }

    fn first_time(&self, pred: impl Fn(&MavMessage) -> bool) -> Option<Duration> {
        self.out.iter().find(|(_, m)| pred(m)).map(|(t, _)| *t)
    }

    fn alt(&self) -> f64 {
        -self.v.snapshot().pos_ned[2]
    }

    fn speed_h(&self) -> f64 {
        let v = self.v.snapshot().vel_ned;
        v[0].hypot(v[1])
    }

    /// Arms, takes off to `alt` and waits until hovering (ArduPilot in GUIDED; PX4 by takeoff).
    fn airborne(&mut self, alt: f32) {
        self.gcs_heartbeat();
        self.run_to(self.v.cfg.boot_delay + s(0.1));
        match self.v.cfg.flavour {
            Flavour::ArduPilot => {
                assert_eq!(self.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
                assert_eq!(self.arm(), MavResult::MAV_RESULT_ACCEPTED);
                assert_eq!(
                    self.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., alt]),
                    MavResult::MAV_RESULT_ACCEPTED
                );
            }
            Flavour::Px4 => {
                let amsl = self.v.cfg.home.alt_m as f32 + alt;
                assert_eq!(
                    self.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., amsl]),
                    MavResult::MAV_RESULT_ACCEPTED
                );
                assert_eq!(self.arm(), MavResult::MAV_RESULT_ACCEPTED);
            }
        }
        self.run_for(15.0);
        assert!(
            (self.alt() - f64::from(alt)).abs() < 0.2,
            "alt {}",
            self.alt()
        );
    }
}

fn is_lpn(m: &MavMessage) -> bool {
    matches!(m, MavMessage::LOCAL_POSITION_NED(_))
}

#[test]
fn px4_streams_at_default_rates_without_request() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(20.0));
    let lpn = r.count(32, s(10.0), s(20.0)) as f64 / 10.0;
    assert!((lpn - 30.0).abs() < 3.0, "LOCAL_POSITION_NED {lpn} Hz");
    let hb = r.count(0, s(10.0), s(20.0));
    assert_eq!(hb, 10);
    let first_lpn = r.first_time(is_lpn).unwrap();
    assert!(first_lpn >= s(0.4) && first_lpn <= s(0.6), "{first_lpn:?}");
    let first_hb = r
        .first_time(|m| matches!(m, MavMessage::HEARTBEAT(_)))
        .unwrap();
    assert!(first_hb >= s(1.3) && first_hb <= s(1.5), "{first_hb:?}");
    let Some((_, MavMessage::HEARTBEAT(h))) = r
        .out
        .iter()
        .find(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
    else {
        unreachable!()
    };
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
}

#[test]
fn ardupilot_sends_positions_only_when_asked_and_once_estimated() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(1.0));
    assert_eq!(r.interval(32, 50.0), MavResult::MAV_RESULT_ACCEPTED);
    r.run_to(s(20.0));
    assert_eq!(r.count(32, Duration::ZERO, r.v.cfg.boot_delay), 0);
    let hz = r.count(32, s(10.0), s(20.0)) as f64 / 10.0;
    assert!((hz - 50.0).abs() < 1.0, "{hz}");
    assert_eq!(r.count(0, s(10.0), s(20.0)), 10);
    // An unknown stream is denied; -1 turns a stream off.
    assert_eq!(r.interval(9999, 1.0), MavResult::MAV_RESULT_DENIED);
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [32.0, -1.0, 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.run_for(2.0);
    assert_eq!(r.count(32, r.t - s(1.5), r.t), 0);
}

#[test]
fn arming_waits_for_the_position_estimate() {
    let mut r = Rig::new(Flavour::Px4);
    r.gcs_heartbeat();
    r.run_to(s(2.0));
    assert_eq!(r.arm(), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(
        r.texts()
            .iter()
            .any(|t| t.contains("Resolve system health failures"))
    );
    r.run_to(s(4.0));
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);

    let mut a = Rig::new(Flavour::ArduPilot);
    a.run_to(s(1.0));
    assert_eq!(a.arm(), MavResult::MAV_RESULT_FAILED);
    assert!(
        a.texts()
            .iter()
            .any(|t| t.contains("Need Position Estimate"))
    );
    a.run_to(s(5.5));
    assert_eq!(a.arm(), MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn px4_statustext_only_after_a_gcs_heartbeat() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(1.0));
    assert_eq!(r.arm(), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(r.texts().is_empty());
    r.gcs_heartbeat();
    assert_eq!(r.arm(), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(r.texts().len(), 1);
}

#[test]
fn px4_offboard_needs_a_setpoint_stream() {
    let mut r = Rig::new(Flavour::Px4);
    r.gcs_heartbeat();
    r.run_to(s(4.0));
    // Disarmed: the switch is accepted, arming is then refused.
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    // Armed in Hold without set-points: the switch is refused with a STATUSTEXT.
    assert_eq!(r.mode(Mode::Loiter), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        r.mode(Mode::Offboard),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert!(
        r.texts()
            .iter()
            .any(|t| t == "Switching to Offboard is currently not available")
    );
    // After about a second of 10 Hz set-points: accepted.
    r.stream_vel([0.0, 0.0, -1.0], 10.0, 0.5);
    assert_eq!(
        r.mode(Mode::Offboard),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    r.stream_vel([0.0, 0.0, -1.0], 10.0, 0.6);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    r.stream_vel([0.0, 0.0, -1.0], 10.0, 3.0);
    assert!(r.alt() > 1.5, "offboard climb: alt {}", r.alt());
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
}

#[test]
fn px4_offboard_loss_fails_safe_to_rtl_after_com_of_loss_t() {
    let mut r = Rig::new(Flavour::Px4);
    r.gcs_heartbeat();
    r.run_to(s(4.0));
    r.stream_vel([0.0, 0.0, 0.0], 10.0, 1.2);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    r.stream_vel([0.0, 0.0, -1.0], 20.0, 3.0);
    r.stream_vel([1.0, 0.0, 0.0], 20.0, 2.0);
    let last = r.t - s(0.05);
    r.run_for(0.9);
    assert_eq!(r.v.snapshot().mode, Mode::Offboard, "too early");
    r.run_for(0.2);
    assert_eq!(r.v.snapshot().mode, Mode::Rtl);
    let fs = r
        .out
        .iter()
        .find(|(_, m)| matches!(m, MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap_or("").contains("Failsafe")))
        .map(|(t, _)| *t)
        .expect("failsafe announced");
    let dt = (fs - last).as_secs_f64();
    assert!(
        (0.9..=1.1).contains(&dt),
        "failsafe {dt} s after the last set-point"
    );
    // It returns, lands and disarms.
    r.run_for(60.0);
    let snap = r.v.snapshot();
    assert!(snap.on_ground && !snap.armed, "{snap:?}");
    assert!(snap.pos_ned[0].hypot(snap.pos_ned[1]) < 0.5, "{snap:?}");
}

#[test]
fn px4_stopping_setpoints_while_disarmed_changes_nothing() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(4.0));
    r.stream_vel([0.0; 3], 10.0, 1.2);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    r.run_for(5.0);
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
}

#[test]
fn px4_takeoff_disarmed_waits_then_climbs_to_loiter() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(4.0));
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0., 0., 0., 0., 0., 0., f32::NAN]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(r.v.snapshot().mode, Mode::Takeoff);
    r.run_for(3.0);
    assert!(r.v.snapshot().on_ground);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    let armed = r.t;
    let mut loiter_at = None;
    for _ in 0..1200 {
        r.run_for(0.01);
        if r.v.snapshot().mode == Mode::Loiter {
            loiter_at = Some(r.t - armed);
            break;
        }
    }
    let dt = loiter_at.expect("reaches AUTO.LOITER").as_secs_f64();
    assert!((5.0..=9.0).contains(&dt), "loiter {dt} s after arming");
    assert!((r.alt() - 2.5).abs() < 0.15, "{}", r.alt());
    let mut peak: f64 = 0.0;
    for _ in 0..500 {
        r.run_for(0.01);
        peak = peak.max(r.alt());
    }
    assert!(peak < 2.6, "overshoot to {peak} m");
    // NAV_LAND is accepted even disarmed, and here lands and disarms.
    assert_eq!(
        r.cmd(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    r.run_for(10.0);
    assert!(!r.v.snapshot().armed);
}

#[test]
fn ardupilot_takeoff_rules_and_timing() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(6.0));
    let takeoff = |r: &mut Rig| r.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 5.0]);
    assert_eq!(takeoff(&mut r), MavResult::MAV_RESULT_FAILED, "disarmed");
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    let t0 = r.t;
    assert_eq!(takeoff(&mut r), MavResult::MAV_RESULT_ACCEPTED);
    let mut lift = None;
    let mut above = None;
    for _ in 0..1500 {
        r.run_for(0.01);
        if lift.is_none() && r.alt() > 0.05 {
            lift = Some((r.t - t0).as_secs_f64());
        }
        if above.is_none() && r.alt() > 4.5 {
            above = Some((r.t - t0).as_secs_f64());
        }
    }
    let (lift, above) = (lift.unwrap(), above.unwrap());
    assert!((3.0..=4.0).contains(&lift), "lift-off after {lift} s");
    assert!((6.0..=7.5).contains(&above), "above 4.5 m after {above} s");
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
    // Taking off again while flying fails.
    assert_eq!(takeoff(&mut r), MavResult::MAV_RESULT_FAILED);
}

#[test]
fn ardupilot_takeoff_refused_outside_takeoff_modes() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(6.0));
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED); // STABILIZE
    assert_eq!(
        r.cmd(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 5.0]),
        MavResult::MAV_RESULT_FAILED
    );
}

#[test]
fn ardupilot_velocity_response_and_guid_timeout() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.airborne(5.0);
    r.vel([1.0, 0.5, 0.0]);
    let cmd = 1.0f64.hypot(0.5);
    r.run_for(1.2);
    let frac = r.speed_h() / cmd;
    assert!(
        (0.85..=0.95).contains(&frac),
        "{frac} of the command after 1.2 s"
    );
    r.run_for(1.6); // 2.8 s after the set-point
    assert!((r.speed_h() / cmd - 1.0).abs() < 0.02);
    assert!((r.alt() - 5.0).abs() < 0.05);
    r.run_for(0.4); // 3.2 s
    r.run_for(0.8); // 4.0 s
    assert!(r.speed_h() < 0.2, "still {} m/s at 4.0 s", r.speed_h());
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
    r.run_for(5.0);
    assert!(r.speed_h() < 0.01);
}

#[test]
fn ardupilot_ignores_setpoints_unless_guided_armed_airborne() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(6.0));
    r.vel([1.0, 0.0, -1.0]);
    assert_eq!(r.v.stats().setpoints_ignored, 1);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    r.vel([1.0, 0.0, -1.0]);
    r.run_for(2.0);
    assert!(r.v.snapshot().on_ground, "velocity targets do not lift off");
    assert_eq!(r.v.stats().setpoints_accepted, 0);
}

#[test]
fn ardupilot_land_descends_and_disarms() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.airborne(3.0);
    assert_eq!(r.mode(Mode::Land), MavResult::MAV_RESULT_ACCEPTED);
    r.run_for(2.0);
    let a0 = r.alt();
    r.run_for(1.0);
    let rate = a0 - r.alt();
    assert!((rate - 0.5).abs() < 0.03, "descent {rate} m/s");
    let mut touchdown = None;
    let mut disarm = None;
    for _ in 0..2000 {
        r.run_for(0.01);
        let sn = r.v.snapshot();
        if touchdown.is_none() && sn.on_ground {
            touchdown = Some(r.t);
        }
        if disarm.is_none() && !sn.armed {
            disarm = Some(r.t);
            break;
        }
    }
    let d = (disarm.unwrap() - touchdown.unwrap()).as_secs_f64();
    assert!((2.5..=3.5).contains(&d), "disarm {d} s after touchdown");
}

#[test]
fn ardupilot_mode_change_sends_a_heartbeat_at_once_and_set_mode_has_no_ack() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(0.3));
    let before = r.out.len();
    r.send(MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 4,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    }));
    let new: Vec<_> = r.out[before..].iter().map(|(_, m)| m.clone()).collect();
    assert!(new.iter().all(|m| !matches!(m, MavMessage::COMMAND_ACK(_))));
    assert!(
        new.iter()
            .any(|m| matches!(m, MavMessage::HEARTBEAT(h) if h.custom_mode == 4))
    );

    let mut p = Rig::new(Flavour::Px4);
    p.run_to(s(1.0));
    let before = p.out.len();
    p.send(MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: Mode::Offboard.encode(Flavour::Px4).unwrap(),
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    }));
    assert!(p.out[before..].iter().any(|(_, m)| matches!(m, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_ACCEPTED)));
}

#[test]
fn setpoint_frames_masks_nan_and_targets() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.airborne(5.0);
    let before = r.v.stats();
    // Global frames are not local set-points.
    r.sp(
        proto::autopilot::type_mask::VELOCITY,
        MavFrame::MAV_FRAME_GLOBAL_INT,
        [0.0; 3],
        [1.0, 0.0, 0.0],
        0.0,
    );
    // NaN in a used field.
    r.vel([f32::NAN, 0.0, 0.0]);
    assert_eq!(r.v.stats().setpoints_ignored, before.setpoints_ignored + 2);
    assert_eq!(r.v.stats().non_finite, before.non_finite + 1);
    // Another system's target.
    r.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx: 1.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(
                proto::autopilot::type_mask::VELOCITY,
            ),
            target_system: 7,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        },
    ));
    r.run_for(2.0);
    assert!(r.speed_h() < 1e-6);
    // Body frame: turn to face east, then "forward" is east.
    r.sp(
        proto::autopilot::type_mask::POSITION_YAW,
        MavFrame::MAV_FRAME_LOCAL_NED,
        [0.0, 0.0, -5.0],
        [0.0; 3],
        std::f32::consts::FRAC_PI_2,
    );
    r.run_for(5.0);
    assert!((r.v.snapshot().yaw - std::f64::consts::FRAC_PI_2).abs() < 0.01);
    r.sp(
        proto::autopilot::type_mask::VELOCITY,
        MavFrame::MAV_FRAME_BODY_NED,
        [0.0; 3],
        [1.0, 0.0, 0.0],
        0.0,
    );
    r.run_for(2.0);
    let v = r.v.snapshot().vel_ned;
    assert!(v[1] > 0.9 && v[0].abs() < 0.05, "{v:?}");
    // Position + velocity.
    r.sp(
        proto::autopilot::type_mask::POSITION,
        MavFrame::MAV_FRAME_LOCAL_NED,
        [3.0, 4.0, -6.0],
        [0.0; 3],
        0.0,
    );
    r.run_for(15.0);
    let p = r.v.snapshot().pos_ned;
    assert!(
        (p[0] - 3.0).abs() < 0.05 && (p[1] - 4.0).abs() < 0.05 && (p[2] + 6.0).abs() < 0.05,
        "{p:?}"
    );
}

#[test]
fn px4_mixes_axes_ardupilot_does_not() {
    // Velocity in x, y and a z position: PX4 flies it.
    let mask = 0x0DC7 & !0x4 | 0x20; // use z position, ignore vz
    let mut p = Rig::new(Flavour::Px4);
    p.airborne(3.0);
    p.stream_vel([0.0; 3], 10.0, 1.2);
    assert_eq!(p.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    for _ in 0..40 {
        p.sp(
            mask,
            MavFrame::MAV_FRAME_LOCAL_NED,
            [0.0, 0.0, -4.0],
            [0.5, 0.0, 0.0],
            0.0,
        );
        p.run_for(0.1);
    }
    let s = p.v.snapshot();
    assert!(
        (s.vel_ned[0] - 0.5).abs() < 0.05 && (s.pos_ned[2] + 4.0).abs() < 0.2,
        "{s:?}"
    );
    // ArduPilot: a partial position is no position; velocity on all axes is still used.
    let mut a = Rig::new(Flavour::ArduPilot);
    a.airborne(3.0);
    let mask_a = 0x0DC7 & !0x4; // z position and all velocities
    a.sp(
        mask_a,
        MavFrame::MAV_FRAME_LOCAL_NED,
        [0.0, 0.0, -4.0],
        [0.5, 0.0, 0.0],
        0.0,
    );
    a.run_for(2.0);
    assert!(
        (a.alt() - 3.0).abs() < 0.05,
        "z position ignored: {}",
        a.alt()
    );
}

#[test]
fn requests_answer_with_the_message_after_the_ack() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(1.0));
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [242.0, 0., 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_FAILED,
        "no home before the estimate"
    );
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [148.0, 0., 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(matches!(
        r.out.last().unwrap().1,
        MavMessage::AUTOPILOT_VERSION(_)
    ));
    r.run_to(s(4.0));
    assert_eq!(
        r.cmd(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [242.0, 0., 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let MavMessage::HOME_POSITION(h) = &r.out.last().unwrap().1 else {
        panic!("HOME_POSITION follows its ACK")
    };
    assert_eq!(
        h.latitude,
        (GeoPoint::PX4_DEFAULT.lat_deg * 1e7).round() as i32
    );
    assert_eq!(
        r.cmd(MavCmd::MAV_CMD_DO_FENCE_ENABLE, [1.0; 7]),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    assert_eq!(
        r.cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [f32::NAN; 7]),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(r.v.stats().non_finite, 1);
}

#[test]
fn zero_tau_is_an_ideal_integrator() {
    let mut cfg = VehicleConfig::new(Flavour::ArduPilot, 1);
    cfg.model.tau = 0.0;
    cfg.model.a_max = f64::INFINITY;
    let mut r = Rig::with(cfg);
    r.airborne(2.0);
    r.vel([1.0, 0.0, 0.0]);
    r.run_for(0.01);
    assert!((r.speed_h() - 1.0).abs() < 1e-9);
    let x0 = r.v.snapshot().pos_ned[0];
    r.run_for(1.0);
    assert!((r.v.snapshot().pos_ned[0] - x0 - 1.0).abs() < 1e-6);
}

#[test]
fn same_inputs_same_outputs() {
    let run = || {
        let mut r = Rig::new(Flavour::Px4);
        r.gcs_heartbeat();
        r.run_to(s(4.0));
        r.stream_vel([0.0, 0.0, -0.5], 20.0, 1.5);
        r.mode(Mode::Offboard);
        r.arm();
        r.stream_vel([0.3, 0.1, -0.5], 20.0, 4.0);
        r.run_for(3.0);
        r.out
            .iter()
            .map(|(t, m)| format!("{t:?} {m:?}"))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn every_stream_message_survives_the_wire() {
    let mut r = Rig::new(Flavour::Px4);
    r.run_to(s(5.0));
    let mut seen = std::collections::HashSet::new();
    for (_, m) in &r.out {
        let f = proto::wire::frame(GCS, m);
        let mut st = proto::wire::WireStats::default();
        let mut n = 0;
        proto::wire::parse_datagram(&f, &mut st, |_, back| {
            assert_eq!(&back, m);
            n += 1;
        });
        assert_eq!(n, 1, "{m:?} did not parse back: {st:?}");
        seen.insert(m.message_id());
    }
    for s in Stream::ALL {
        assert!(seen.contains(&s.msg_id()), "{s:?} never sent");
    }
}

fn param_set(r: &mut Rig, name: &str, v: f32) -> Option<f32> {
    let before = r.out.len();
    r.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: v,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    r.out[before..].iter().find_map(|(_, m)| match m {
        MavMessage::PARAM_VALUE(p) => Some(p.param_value),
        _ => None,
    })
}

#[test]
fn parameters_read_set_and_take_effect() {
    let mut r = Rig::new(Flavour::Px4);
    r.gcs_heartbeat();
    let before = r.out.len();
    r.send(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let listed: Vec<_> = r.out[before..]
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::PARAM_VALUE(p) => Some(p.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(listed.len(), usize::from(listed[0].param_count));
    let sysid = listed
        .iter()
        .find(|p| p.param_id.to_str().unwrap().starts_with("MAV_SYS_ID"))
        .unwrap();
    assert_eq!(sysid.param_value.to_bits(), 1, "PX4 integers are bytewise");
    assert_eq!(param_set(&mut r, "MIS_TAKEOFF_ALT", 4.0), Some(4.0));
    assert_eq!(param_set(&mut r, "COM_OF_LOSS_T", 2.0), Some(2.0));
    assert_eq!(param_set(&mut r, "COM_OF_LOSS_T", f32::NAN), Some(2.0));
    assert_eq!(param_set(&mut r, "NO_SUCH_PARAM", 1.0), None);
    // The new loss timeout is the one the failsafe uses.
    r.run_to(s(4.0));
    r.stream_vel([0.0, 0.0, 0.0], 10.0, 1.2);
    assert_eq!(r.mode(Mode::Offboard), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(r.arm(), MavResult::MAV_RESULT_ACCEPTED);
    r.stream_vel([0.0, 0.0, -1.0], 20.0, 2.0);
    r.run_for(1.5);
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
    r.run_for(0.6);
    assert_eq!(r.v.snapshot().mode, Mode::Rtl);
    // ArduPilot: cm/s and GUID_TIMEOUT.
    let mut a = Rig::new(Flavour::ArduPilot);
    assert_eq!(param_set(&mut a, "LAND_SPEED", 80.0), Some(80.0));
    assert_eq!(param_set(&mut a, "GUID_TIMEOUT", 1.0), Some(1.0));
    a.airborne(3.0);
    a.vel([1.0, 0.0, 0.0]);
    a.run_for(1.5);
    a.run_for(1.0);
    assert!(
        a.speed_h() < 0.2,
        "GUID_TIMEOUT 1 s not applied: {}",
        a.speed_h()
    );
}

#[test]
fn command_int_is_handled_like_command_long() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.run_to(s(6.0));
    let before = r.out.len();
    r.send(MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: 1.0,
        param2: 4.0,
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        ..Default::default()
    }));
    assert!(r.out[before..].iter().any(|(_, m)| matches!(m,
        MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_DO_SET_MODE
            && a.result == MavResult::MAV_RESULT_ACCEPTED)));
    assert_eq!(r.v.snapshot().mode, Mode::Offboard);
}

#[test]
fn power_off_in_flight_falls_to_the_ground() {
    let mut r = Rig::new(Flavour::ArduPilot);
    r.airborne(5.0);
    let t = r.t;
    r.v.power_off(t);
    r.run_for(3.0);
    let sn = r.v.snapshot();
    assert!(sn.on_ground && !sn.armed, "{sn:?}");
}
