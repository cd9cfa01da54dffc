//! The CPU floor of the real-time load: what a client that does nothing but take in every
//! datagram the fleet sends and answer each LOCAL_POSITION_NED with one set-point costs, on
//! the same machine and against the same simulated fleet. One blocking `recv_from` per
//! datagram (the least a process that is woken by each can do), the message id read from the
//! frame header without a checksum, a set-point encoded once before the clock starts.

use mavlink::dialects::ardupilotmega::{
    LOCAL_POSITION_NED_DATA, MavCmd, MavFrame, MavMessage, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::{MavHeader, MessageData};
use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

const LOCAL_POSITION_NED: u32 = LOCAL_POSITION_NED_DATA::ID;
/// The companion's own system id.
const GCS_SYSTEM: u32 = 255;

/// What the floor client did and what it cost.
pub struct Floor {
    pub cpu: super::Cpu,
    pub wall: Duration,
    pub received: u64,
    pub answered: u64,
}

fn header(seq: u8) -> MavHeader {
    MavHeader {
        system_id: GCS_SYSTEM,
        component_id: 190,
        sequence: seq,
    }
}

/// The (system id, message id) of each MAVLink 2 frame packed in `datagram`, by their
/// headers alone (no checksum).
fn frame_ids(datagram: &[u8]) -> impl Iterator<Item = (u8, u32)> + '_ {
    let mut at = 0;
    std::iter::from_fn(move || {
        let f = datagram.get(at..)?;
        if f.len() < 12 || f[0] != mavlink::MAV_STX_V2 {
            return None;
        }
        let (len, id) = proto::wire::v2_shape(f);
        at += len;
        Some((f[5], id))
    })
}

/// Talks to the vehicles at `ports` (system ids from 1) as the companion would at connect
/// (a heartbeat, LOCAL_POSITION_NED at `interval_us`, and with `quiet` the same streams off),
/// then for `seconds` answers every LOCAL_POSITION_NED with a set-point to its sender, with a
/// heartbeat to every vehicle each second. The CPU is this thread's over that time.
pub fn respond(ports: &[SocketAddr], interval_us: f32, quiet: &[u32], seconds: f64) -> Floor {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let beat = proto::wire::frame(header(0), &proto::autopilot::gcs_heartbeat());
    // Vehicles behind one shared port hear one heartbeat.
    let mut distinct = ports.to_vec();
    distinct.sort();
    distinct.dedup();
    for (i, &to) in ports.iter().enumerate() {
        let sys = proto::autopilot::system_id(i);
        sock.send_to(&beat, to).unwrap();
        let ask = |id: u32, us: f32| {
            let m = proto::link::command_long(
                sys,
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0],
                0,
            );
            sock.send_to(&proto::wire::frame(header(0), &m), to)
                .unwrap();
        };
        ask(LOCAL_POSITION_NED, interval_us);
        for &id in quiet {
            ask(id, -1.0);
        }
    }
    // Each vehicle's set-point, by its system id (vehicles may share a port).
    let setpoint = |sys: u8| {
        proto::wire::frame(
            header(1),
            &MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: 0,
                x: 0.0,
                y: 0.0,
                z: -5.0,
                vx: 0.0,
                vy: 0.0,
                vz: 0.0,
                afx: 0.0,
                afy: 0.0,
                afz: 0.0,
                yaw: 0.0,
                yaw_rate: 0.0,
                type_mask: PositionTargetTypemask::from_bits_truncate(0x0DC7),
                target_system: sys,
                target_component: proto::autopilot::AUTOPILOT_COMPONENT,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            }),
        )
    };
    let setpoints: HashMap<u8, Vec<u8>> = (0..ports.len())
        .map(|i| {
            let sys = proto::autopilot::system_id(i);
            (sys, setpoint(sys))
        })
        .collect();
    // Let the streams settle at their requested rates before the clock starts.
    let settle = Instant::now() + Duration::from_secs(2);
    let mut buf = [0u8; 8192];
    while Instant::now() < settle {
        let _ = sock.recv_from(&mut buf);
    }
    let (mut received, mut answered) = (0, 0);
    let (cpu0, wall0) = (super::Cpu::now(), Instant::now());
    let end = wall0 + Duration::from_secs_f64(seconds);
    let mut next_beat = wall0;
    loop {
        let now = Instant::now();
        if now >= end {
            break;
        }
        if now >= next_beat {
            next_beat += Duration::from_secs(1);
            for &to in &distinct {
                let _ = sock.send_to(&beat, to);
            }
        }
        let Ok((n, from)) = sock.recv_from(&mut buf) else {
            continue;
        };
        received += 1;
        for (sys, id) in frame_ids(&buf[..n]) {
            if let (LOCAL_POSITION_NED, Some(sp)) = (id, setpoints.get(&sys)) {
                let _ = sock.send_to(sp, from);
                answered += 1;
            }
        }
    }
    Floor {
        cpu: super::Cpu::now().since(cpu0),
        wall: wall0.elapsed(),
        received,
        answered,
    }
}
