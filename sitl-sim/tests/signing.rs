//! The `sitl-sim` binary with a signing key, over real UDP: it answers correctly signed
//! frames with signed ones, and ignores (and counts) unsigned and wrongly signed frames.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use proto::signing::{Key, Signer, Stamp, Verdict, Verifier};
use proto::wire::{self, Frame, WireStats};
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

/// A command each kind of sender asks with, so its answer tells who was heard.
fn request(command: MavCmd) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command,
        // For SET_MESSAGE_INTERVAL: LOCAL_POSITION_NED at 10 Hz.
        param1: 32.0,
        param2: 100_000.0,
        ..Default::default()
    })
}

fn now() -> Stamp {
    Stamp::of_unix_us(proto::clock::unix_us())
}

#[test]
fn only_correctly_signed_frames_are_acted_on() {
    let tmp = tempfile::Builder::new()
        .prefix("sitl-signing-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let key_file = dir.join("fleet.key");
    std::fs::write(&key_file, format!("{}\n", "a5".repeat(32))).unwrap();
    let key = Key::load(&key_file).unwrap();
    let summary = dir.join("summary.json");
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut sim = Command::new(env!("CARGO_BIN_EXE_sitl-sim"))
        .args(["--bind-base", &port.to_string(), "--no-remote"])
        .args(["--signing-key", key_file.to_str().unwrap()])
        .args(["--summary", summary.to_str().unwrap(), "--duration", "300"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let to = format!("127.0.0.1:{port}");
    let mut ours = Signer::new(key.clone(), 0);
    let mut verifier = Verifier::new(key);
    let mut acks: Vec<MavCmd> = vec![];
    let mut heard = 0u64;
    let mut buf = [0u8; 2048];
    let mut receive = |acks: &mut Vec<MavCmd>, heard: &mut u64, v: &mut Verifier| {
        // Streams never pause for long: read for a bounded while, not until silence.
        let until = Instant::now() + Duration::from_millis(200);
        while Instant::now() < until {
            let Ok(n) = sock.recv(&mut buf) else { break };
            let mut st = WireStats::default();
            wire::parse_frames(&buf[..n], &mut st, |f| {
                if let Frame::Message(_, m, raw) = f {
                    assert_eq!(v.check(now(), raw), Verdict::Accepted, "{m:?}");
                    *heard += 1;
                    if let MavMessage::COMMAND_ACK(a) = m {
                        acks.push(a.command);
                    }
                }
            });
        }
    };
    // Signed heartbeats until the vehicle answers (it talks to whoever it heard).
    let start = Instant::now();
    while heard == 0 {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no answer from sitl-sim"
        );
        sock.send_to(
            &ours.frame(now(), GCS, &proto::autopilot::gcs_heartbeat()),
            &to,
        )
        .unwrap();
        receive(&mut acks, &mut heard, &mut verifier);
    }
    // Forgers: 20 unsigned requests, 20 signed with another key.
    let mut wrong = Signer::new(Key::new([0x11; 32]), 0);
    for _ in 0..20 {
        let unsigned = wire::frame(GCS, &request(MavCmd::MAV_CMD_DO_SET_HOME));
        sock.send_to(&unsigned, &to).unwrap();
        let forged = wrong.frame(now(), GCS, &request(MavCmd::MAV_CMD_DO_SET_SERVO));
        sock.send_to(&forged, &to).unwrap();
    }
    // The key holder asks too, until answered: its answer comes after the forgers' frames.
    let start = Instant::now();
    while !acks.contains(&MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL) {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no signed answer: {acks:?}"
        );
        let f = ours.frame(now(), GCS, &request(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL));
        sock.send_to(&f, &to).unwrap();
        receive(&mut acks, &mut heard, &mut verifier);
    }
    Command::new("kill")
        .args(["-INT", &sim.id().to_string()])
        .status()
        .unwrap();
    assert!(sim.wait().unwrap().success());
    assert!(
        !acks.contains(&MavCmd::MAV_CMD_DO_SET_HOME)
            && !acks.contains(&MavCmd::MAV_CMD_DO_SET_SERVO),
        "a forger was answered: {acks:?}"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let signing = &s["vehicles"][0]["signing"];
    assert_eq!(signing["unsigned"], 20, "{signing}");
    assert_eq!(signing["bad_signature"], 20, "{signing}");
    assert_eq!(signing["replayed"], 0, "{signing}");
    assert!(signing["accepted"].as_u64().unwrap() >= 2, "{signing}");
    assert!(heard > 0);
}
