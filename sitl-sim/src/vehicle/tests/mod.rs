//! The state machine in virtual time: no sockets, no clock. Timings are sim seconds and
//! match what the real autopilots were seen to do (docs/sitl.md).

mod ardupilot;
mod common;
mod px4;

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
