//! Load benchmark (docs/sitl.md): `cargo bench -p sitl-sim --bench load`.
//!
//! 1. Real time: one `sitl-sim` process with 100 PX4 vehicles, LOCAL_POSITION_NED at 50 Hz,
//!    answered by 50 Hz velocity set-points from this process; reports the sitl-sim
//!    process's CPU (from /proc) as a share of one core. Target: under 25 %.
//! 2. Lock-step over UDP: the same fleet in `--lockstep`, every telemetry sample answered at
//!    once; reports sim seconds per wall second and vehicle-steps (physics steps of one
//!    vehicle) per second.
//! 3. Lock-step in-process: the pure fleet without sockets, the upper bound.
//!
//! Environment: `LOAD_VEHICLES` (100), `LOAD_SECONDS` (20, measured window of part 1).

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use sitl_sim::wire;
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const PHYSICS_DT_S: f64 = 0.0025;

fn env_or(name: &str, d: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

fn spawn_sim(n: usize, extra: &[&str]) -> (Child, Vec<SocketAddr>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_sitl-sim"))
        .args([
            "--vehicles",
            &n.to_string(),
            "--flavour",
            "px4",
            "--bind-base",
            "0",
            "--no-remote",
        ])
        .args(["--summary", "/tmp/sitl-bench-summary.json"])
        .args(extra)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start sitl-sim");
    let out = BufReader::new(child.stdout.take().unwrap());
    let mut addrs = vec![];
    for line in out.lines() {
        let line = line.unwrap();
        if let Some(rest) = line.split("listens ").nth(1) {
            addrs.push(rest.split_whitespace().next().unwrap().parse().unwrap());
            if addrs.len() == n {
                break;
            }
        }
    }
    (child, addrs)
}

fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("/proc/<pid>/stat");
    let after = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    let hz: f64 = Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(100.0);
    ticks / hz
}

fn frame(seq: &mut u8, msg: &MavMessage) -> Vec<u8> {
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    wire::frame(h, msg)
}

fn command(sys: u8, cmd: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command: cmd,
        target_system: sys,
        target_component: 1,
        ..Default::default()
    })
}

fn setpoint(sys: u8, echo: u32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: echo,
        vx: 0.5,
        type_mask: PositionTargetTypemask::from_bits_truncate(
            proto::autopilot::type_mask::VELOCITY,
        ),
        target_system: sys,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

/// Asks every vehicle for LOCAL_POSITION_NED at 50 Hz and turns off the 100 Hz ATTITUDE and
/// 50 Hz GLOBAL_POSITION_INT defaults, so "telemetry" is the 50 Hz position stream (plus
/// the 1-5 Hz housekeeping streams).
fn configure(sock: &UdpSocket, addrs: &[SocketAddr], seq: &mut u8) {
    for (i, a) in addrs.iter().enumerate() {
        let sys = i as u8 + 1;
        for (id, us) in [(32.0, 20_000.0), (30.0, -1.0), (33.0, -1.0)] {
            let m = command(sys, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, id, us);
            sock.send_to(&frame(seq, &m), a).unwrap();
        }
    }
}

fn realtime(n: usize, secs: u64) {
    let (mut child, addrs) = spawn_sim(n, &[]);
    let sock = Arc::new(UdpSocket::bind("127.0.0.1:0").unwrap());
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let mut seq = 0u8;
    configure(&sock, &addrs, &mut seq);
    let last: Arc<Mutex<HashMap<u8, u32>>> = Arc::default();
    let count = Arc::new(AtomicU64::new(0));
    let sys_count = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let reader = {
        let (sock, last, count, stop) = (sock.clone(), last.clone(), count.clone(), stop.clone());
        let sys_count = sys_count.clone();
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 65536];
            let mut st = wire::WireStats::default();
            while !stop.load(Ordering::Relaxed) {
                let Ok((len, _)) = sock.recv_from(&mut buf) else {
                    continue;
                };
                wire::parse_datagram(&buf[..len], &mut st, |h, m| match m {
                    MavMessage::LOCAL_POSITION_NED(l) => {
                        count.fetch_add(1, Ordering::Relaxed);
                        last.lock()
                            .unwrap()
                            .insert(h.system_id as u8, l.time_boot_ms);
                    }
                    MavMessage::SYS_STATUS(_) => {
                        sys_count.fetch_add(1, Ordering::Relaxed);
                    }
                    _ => {}
                });
            }
        })
    };
    // 50 Hz set-points to every vehicle, echoing its latest telemetry.
    let period = Duration::from_millis(20);
    let warmup = Duration::from_secs(5);
    let start = Instant::now();
    let mut next = start;
    let mut measured: Option<(Instant, f64, u64, u64)> = None;
    let mut sent = 0u64;
    loop {
        let now = Instant::now();
        if measured.is_none() && now >= start + warmup {
            measured = Some((
                now,
                cpu_seconds(child.id()),
                count.load(Ordering::Relaxed),
                sys_count.load(Ordering::Relaxed),
            ));
        }
        if now >= start + warmup + Duration::from_secs(secs) {
            break;
        }
        let echoes: Vec<u32> = {
            let l = last.lock().unwrap();
            (0..n)
                .map(|i| l.get(&(i as u8 + 1)).copied().unwrap_or(0))
                .collect()
        };
        for (i, a) in addrs.iter().enumerate() {
            let m = setpoint(i as u8 + 1, echoes[i]);
            let _ = sock.send_to(&frame(&mut seq, &m), a);
            sent += 1;
        }
        next += period;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    let (t0, cpu0, c0, s0) = measured.unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds(child.id()) - cpu0;
    let rx = count.load(Ordering::Relaxed) - c0;
    let sys_rx = sys_count.load(Ordering::Relaxed) - s0;
    stop.store(true, Ordering::Relaxed);
    reader.join().unwrap();
    let _ = child.kill();
    let _ = child.wait();
    println!(
        "realtime: {n} vehicles, received per vehicle: LOCAL_POSITION_NED {:.1} Hz (50 asked), SYS_STATUS {:.2} Hz (5); {:.0} set-points/s sent; sitl-sim CPU {:.1} % of one core over {wall:.1} s",
        rx as f64 / wall / n as f64,
        sys_rx as f64 / wall / n as f64,
        sent as f64 / (wall + warmup.as_secs_f64()),
        100.0 * cpu / wall
    );
}

fn lockstep_udp(n: usize, sim_secs: u64) {
    let (mut child, addrs) = spawn_sim(n, &["--lockstep", "--duration", &sim_secs.to_string()]);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(2000)))
        .unwrap();
    let mut seq = 0u8;
    // The first datagram to each vehicle starts its clock and opts it into the gate.
    for (i, a) in addrs.iter().enumerate() {
        let sys = i as u8 + 1;
        let mut buf = vec![];
        for (id, us) in [(32.0, 20_000.0), (30.0, -1.0), (33.0, -1.0)] {
            buf.extend(frame(
                &mut seq,
                &command(sys, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, id, us),
            ));
        }
        buf.extend(frame(&mut seq, &setpoint(sys, 0)));
        sock.send_to(&buf, a).unwrap();
    }
    let start = Instant::now();
    let mut buf = vec![0u8; 65536];
    let mut st = wire::WireStats::default();
    let mut last_ms = 0u32;
    while let Ok((len, from)) = sock.recv_from(&mut buf) {
        let mut answers = vec![];
        wire::parse_datagram(&buf[..len], &mut st, |h, m| {
            if let MavMessage::LOCAL_POSITION_NED(l) = m {
                answers.push((h.system_id as u8, l.time_boot_ms));
            }
        });
        for (sys, t) in answers {
            last_ms = last_ms.max(t);
            let _ = sock.send_to(&frame(&mut seq, &setpoint(sys, t)), from);
        }
    }
    let wall = start.elapsed().as_secs_f64() - 2.0; // the read timeout that ended the loop
    let _ = child.wait();
    let sim = f64::from(last_ms) / 1000.0;
    println!(
        "lockstep/udp: {n} vehicles, {sim:.1} s of sim time in {wall:.2} s ({:.1}x real time), {:.0} vehicle-steps/s",
        sim / wall,
        sim / PHYSICS_DT_S * n as f64 / wall
    );
}

fn lockstep_inprocess(n: usize, sim_secs: u64) {
    use proto::autopilot::{Flavour, system_id};
    use sitl_sim::fleet::{Fleet, FleetConfig, Route};
    use sitl_sim::{FaultSpec, VehicleConfig};
    let mut fleet = Fleet::new(FleetConfig {
        vehicles: (0..n)
            .map(|i| VehicleConfig::new(Flavour::Px4, system_id(i)))
            .collect(),
        origins: (0..n).map(|i| proto::v2(0.0, 2.0 * i as f64)).collect(),
        faults: vec![FaultSpec::default(); n],
        world: proto::World::new(vec![]),
        r_a: 0.3,
        seed: 1,
        signing_key: None,
        epoch_us: 0,
    });
    let mut seq = 0u8;
    for i in 0..n {
        let sys = system_id(i);
        let mut buf = vec![];
        for (id, us) in [(32.0, 20_000.0), (30.0, -1.0), (33.0, -1.0)] {
            buf.extend(frame(
                &mut seq,
                &command(sys, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, id, us),
            ));
        }
        buf.extend(frame(&mut seq, &setpoint(sys, 0)));
        fleet.on_datagram(Route::Vehicle(i), &buf, |_| {});
    }
    let end = Duration::from_secs(sim_secs);
    let start = Instant::now();
    let mut st = wire::WireStats::default();
    while fleet.now() < end {
        let next = fleet.poll_timeout();
        fleet.advance(next);
        while let Some((i, bytes)) = fleet.poll_transmit() {
            let mut ans = None;
            wire::parse_datagram(&bytes, &mut st, |_, m| {
                if let MavMessage::LOCAL_POSITION_NED(l) = m {
                    ans = Some(l.time_boot_ms);
                }
            });
            if let Some(t) = ans {
                let f = frame(&mut seq, &setpoint(system_id(i), t));
                fleet.on_datagram(Route::Vehicle(i), &f, |_| {});
            }
        }
        assert!(
            !fleet.lockstep_waiting(),
            "every sample is answered at once"
        );
    }
    let wall = start.elapsed().as_secs_f64();
    let sim = fleet.now().as_secs_f64();
    println!(
        "lockstep/in-process: {n} vehicles, {sim:.1} s of sim time in {wall:.2} s ({:.1}x real time), {:.0} vehicle-steps/s",
        sim / wall,
        sim / PHYSICS_DT_S * n as f64 / wall
    );
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` passes nothing: run briefly then.
    let quick = !std::env::args().any(|a| a == "--bench");
    if quick {
        println!("quick smoke run (cargo test): not the benchmark figures; use cargo bench");
    }
    let n = env_or("LOAD_VEHICLES", 100) as usize;
    let secs = env_or("LOAD_SECONDS", if quick { 1 } else { 20 });
    realtime(n, secs);
    lockstep_udp(n, if quick { 2 } else { 30 });
    lockstep_inprocess(n, if quick { 2 } else { 60 });
}
