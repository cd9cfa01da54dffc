//! Features of the bundled SITL that a real autopilot does not have: lock-step, seeded link
//! faults, vehicle death, the shared port, collision reports, port errors. Over real UDP
//! sockets on loopback.

use integration_tests::sitl_client::{Client, Target, ids};
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::{Flavour, Mode};
use proto::{World, v2};
use sitl_sim::{CollisionKind, FaultSpec, Sim, SimConfig, SimHandle, Summary, TimeMode};
use std::net::SocketAddr;
use std::time::{Duration, Instant};

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap()
}

fn client_for(sim: &SimHandle, i: usize, flavour: Flavour, speed: f64) -> Client {
    let v = &sim.ports().vehicles[i];
    let c = Client::connect(Target {
        flavour,
        listen: "127.0.0.1:0".parse().unwrap(),
        send: Some(v.local),
        system_id: v.system_id,
        speed,
        external: false,
    });
    c.heartbeat();
    c
}

fn stop(rt: &tokio::runtime::Runtime, sim: SimHandle) -> Summary {
    rt.block_on(sim.stop())
}

#[test]
fn a_taken_port_is_a_clear_error() {
    let rt = runtime();
    let held = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = held.local_addr().unwrap().port();
    let mut cfg = SimConfig::new(Flavour::Px4, 2);
    cfg.bind_base = Some(port);
    cfg.remote = None;
    let err = rt.block_on(Sim::spawn(cfg)).err().expect("bind must fail");
    let msg = err.to_string();
    assert!(
        msg.contains(&port.to_string()) && msg.contains("vehicle 0"),
        "{msg}"
    );
}

#[test]
fn default_port_map_follows_the_autopilot_conventions() {
    // Checked on the plan, not by binding the well-known ports (other runs may use them).
    let px4 = SimConfig::new(Flavour::Px4, 12);
    assert_eq!(px4.bind_base, Some(14580));
    let r = px4.remote.unwrap();
    assert_eq!((r.base, r.stride, r.cap), (14540, 1, Some(14549)));
    let ap = SimConfig::new(Flavour::ArduPilot, 3);
    let r = ap.remote.unwrap();
    assert_eq!((r.base, r.stride), (14550, 10));
}

#[test]
fn shared_port_routes_by_system_id() {
    let rt = runtime();
    let mut cfg = SimConfig::loopback(Flavour::Px4, 3);
    cfg.shared_port = Some(0);
    cfg.time = TimeMode::RealTime { speedup: 4.0 };
    let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
    let shared = sim.ports().shared[0];
    assert!(sim.ports().vehicles.iter().all(|v| v.local == shared));
    // One client socket per system id, all talking to the one port.
    let clients: Vec<Client> = (0..3)
        .map(|i| client_for(&sim, i, Flavour::Px4, 4.0))
        .collect();
    for c in &clients {
        assert!(c.wait_ready(20.0));
    }
    assert_eq!(
        clients[1].set_mode(Mode::Loiter),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(clients[1].arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    clients[0].sleep(1.5);
    assert!(clients[1].armed());
    assert!(
        !clients[0].armed() && !clients[2].armed(),
        "the arm reached another vehicle"
    );
    let s = stop(&rt, sim);
    assert_eq!(s.vehicles[1].vehicle.commands_rejected, 0);
}

#[test]
fn kill_stops_all_traffic_of_one_vehicle() {
    let rt = runtime();
    let mut cfg = SimConfig::loopback(Flavour::Px4, 2);
    cfg.time = TimeMode::RealTime { speedup: 4.0 };
    let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
    let a = client_for(&sim, 0, Flavour::Px4, 4.0);
    let b = client_for(&sim, 1, Flavour::Px4, 4.0);
    a.sleep(1.0);
    sim.kill(0);
    a.sleep(0.2);
    let (ma, mb) = (a.mark(), b.mark());
    a.heartbeat();
    assert_eq!(a.arm(true), None, "a dead vehicle answered");
    a.sleep(2.0);
    assert!(a.since(ma).is_empty(), "traffic after death");
    assert!(b.rate(mb, ids::LOCAL_POSITION_NED) > 25.0);
    let s = stop(&rt, sim);
    assert!(s.vehicles[0].dead && !s.vehicles[1].dead);
}

#[test]
fn seeded_loss_thins_the_stream_and_die_at_ends_it() {
    let rt = runtime();
    let mut cfg = SimConfig::loopback(Flavour::Px4, 2);
    cfg.time = TimeMode::RealTime { speedup: 4.0 };
    cfg.vehicle_faults = vec![
        (
            0,
            FaultSpec {
                loss: 0.3,
                latency: Duration::from_millis(20),
                jitter: Duration::from_millis(10),
                ..Default::default()
            },
        ),
        (
            1,
            FaultSpec {
                die_at: Some(Duration::from_secs(4)),
                ..Default::default()
            },
        ),
    ];
    let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
    let a = client_for(&sim, 0, Flavour::Px4, 4.0);
    let b = client_for(&sim, 1, Flavour::Px4, 4.0);
    // The client's first heartbeat may itself be lost: keep knocking.
    for _ in 0..10 {
        a.heartbeat();
        a.sleep(0.1);
    }
    a.sleep(1.0);
    let m = a.mark();
    a.sleep(2.0);
    let n = a
        .since(m)
        .iter()
        .filter(|r| matches!(r.msg, MavMessage::LOCAL_POSITION_NED(_)))
        .count() as f64;
    // 30 Hz for 2 s with 30 % loss: 42 expected.
    assert!(
        (30.0..=54.0).contains(&n),
        "{n} positions through a 30 % lossy link"
    );
    b.sleep(2.0);
    let mb = b.mark();
    b.sleep(1.0);
    assert!(b.since(mb).is_empty(), "vehicle 1 still talks after die_at");
    let s = stop(&rt, sim);
    let f = s.vehicles[0].outbound_faults;
    let frac = f.lost as f64 / (f.lost + f.passed) as f64;
    assert!((0.25..=0.35).contains(&frac), "lost {frac}");
    assert!(s.vehicles[1].dead);
}

/// A telemetry-driven client in lock-step: answers every LOCAL_POSITION_NED with an echoing
/// set-point, arms and switches mode at fixed telemetry times. Returns everything it
/// received (as text) and the summary.
fn lockstep_run(seed: u64) -> (Vec<String>, Summary, f64) {
    let rt = runtime();
    let mut cfg = SimConfig::loopback(Flavour::Px4, 2);
    cfg.time = TimeMode::Lockstep {
        timeout: Duration::from_millis(500),
        pace: None,
    };
    cfg.faults = FaultSpec {
        loss: 0.02,
        duplicate: 0.02,
        ..Default::default()
    };
    cfg.seed = seed;
    cfg.stop_at = Some(Duration::from_secs(12));
    let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
    let addrs: Vec<SocketAddr> = sim.ports().vehicles.iter().map(|v| v.local).collect();
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut seq = 0u8;
    let mut send = |to: SocketAddr, msgs: &[MavMessage]| {
        // One datagram per answer: commands first, the releasing set-point last.
        let mut buf = vec![];
        for m in msgs {
            let h = mavlink::MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: seq,
            };
            seq = seq.wrapping_add(1);
            sitl_sim::wire::serialize(&mut buf, h, m);
        }
        sock.send_to(&buf, to).unwrap();
    };
    let sp = |sys: u8, echo: u32, vz: f32| {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: echo,
            vz,
            vx: 0.2 * f32::from(sys),
            type_mask: PositionTargetTypemask::from_bits_truncate(
                proto::autopilot::type_mask::VELOCITY,
            ),
            target_system: sys,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        })
    };
    let cmd = |sys: u8, command: MavCmd, p1: f32, p2: f32| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            command,
            target_system: sys,
            target_component: 1,
            ..Default::default()
        })
    };
    // Opt in at t = 0: the first datagram of each vehicle carries an echoing set-point.
    for (i, a) in addrs.iter().enumerate() {
        send(*a, &[sp(i as u8 + 1, 0, 0.0)]);
    }
    let wall = Instant::now();
    let mut log = vec![];
    let mut buf = vec![0u8; 65536];
    let mut stats = sitl_sim::wire::WireStats::default();
    let mut done = [false; 2];
    while let Ok((n, from)) = sock.recv_from(&mut buf) {
        let i = addrs.iter().position(|a| *a == from).unwrap();
        let sys = i as u8 + 1;
        let mut frames = vec![];
        sitl_sim::wire::parse_datagram(&buf[..n], &mut stats, |h, m| frames.push((h, m)));
        for (h, m) in frames {
            log.push(format!("{i} {} {m:?}", h.sequence));
            if let MavMessage::LOCAL_POSITION_NED(l) = m {
                let t = l.time_boot_ms;
                let mut out = vec![];
                if t >= 5000 && !done[i] {
                    done[i] = true;
                    let (a, b, c) = Mode::Offboard.do_set_mode_params(Flavour::Px4).unwrap();
                    out.push(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                        param1: a,
                        param2: b,
                        param3: c,
                        command: MavCmd::MAV_CMD_DO_SET_MODE,
                        target_system: sys,
                        target_component: 1,
                        ..Default::default()
                    }));
                    out.push(cmd(sys, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
                }
                out.push(sp(sys, t, if t > 5000 { -1.0 } else { 0.0 }));
                send(from, &out);
            }
        }
    }
    let wall = wall.elapsed().as_secs_f64();
    let mut sim = sim;
    let s = rt.block_on(sim.wait());
    (log, s, wall)
}

#[test]
fn lockstep_is_deterministic_and_fast() {
    let (a, sa, wall) = lockstep_run(5);
    let (b, sb, _) = lockstep_run(5);
    assert!(a.len() > 500, "only {} frames", a.len());
    assert_eq!(a.len(), b.len());
    assert!(a == b, "lock-step runs differ");
    assert_eq!(
        sa.vehicles[0].final_position_formation,
        sb.vehicles[0].final_position_formation
    );
    // The vehicles flew: offboard climb after t = 5 s.
    assert!(
        sa.vehicles[0].final_position_formation[2] > 2.0,
        "{:?}",
        sa.vehicles[0]
    );
    assert_eq!(sa.lockstep_timeouts, sb.lockstep_timeouts);
    assert!(sa.lockstep_steps > 1000);
    // A different fault seed changes what was lost, hence the bytes.
    let (c, _, _) = lockstep_run(6);
    assert!(a != c);
    eprintln!("12 s of sim time for 2 vehicles in {wall:.2} s of wall time");
}

#[test]
fn lockstep_timeout_releases_a_silent_client() {
    let rt = runtime();
    let mut cfg = SimConfig::loopback(Flavour::Px4, 1);
    cfg.time = TimeMode::Lockstep {
        timeout: Duration::from_millis(100),
        pace: None,
    };
    let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
    let c = client_for(&sim, 0, Flavour::Px4, 1.0);
    // One echoing set-point opts in; then silence.
    c.send(&c.velocity_setpoint([0.0; 3]));
    std::thread::sleep(Duration::from_millis(1500));
    let t1 = rt.block_on(sim.sim_time()).unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    let t2 = rt.block_on(sim.sim_time()).unwrap();
    // After three unanswered samples the silent client is dropped from the gate and the
    // clock runs free.
    assert!(
        t2 > t1 + Duration::from_secs(5),
        "clock stuck: {t1:?} -> {t2:?}"
    );
    let s = stop(&rt, sim);
    assert!(
        (1..=4).contains(&s.lockstep_timeouts),
        "{} timeouts",
        s.lockstep_timeouts
    );
}

#[test]
fn collisions_are_detected_and_summarised() {
    let rt = runtime();
    let mut cfg = SimConfig::loopback(Flavour::ArduPilot, 2);
    cfg.origins = vec![v2(0.0, 0.0), v2(0.0, 1.0)];
    cfg.world = World::new(vec![proto::Obstacle::Circle {
        center: v2(4.0, 1.5),
        radius: 1.0,
    }]);
    cfg.r_a = 0.3;
    cfg.boot_delay = Some(Duration::from_millis(500));
    cfg.time = TimeMode::RealTime { speedup: 5.0 };
    let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
    let a = client_for(&sim, 0, Flavour::ArduPilot, 5.0);
    let b = client_for(&sim, 1, Flavour::ArduPilot, 5.0);
    for c in [&a, &b] {
        assert!(c.wait_ready(10.0));
        assert_eq!(
            c.set_interval(ids::LOCAL_POSITION_NED, 20.0),
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
        assert_eq!(
            c.set_mode(Mode::Offboard),
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
        assert_eq!(c.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
        assert_eq!(
            c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 2.0]),
            Some(MavResult::MAV_RESULT_ACCEPTED)
        );
    }
    a.sleep(9.0);
    // Vehicle 0 flies east into vehicle 1 (1 m east of it), then on north into the obstacle.
    a.stream_velocity([0.0, 1.0, 0.0], 10.0, 2.0);
    a.stream_velocity([1.0, 0.0, 0.0], 10.0, 5.0);
    let s = stop(&rt, sim);
    assert!(
        s.collisions
            .iter()
            .any(|c| c.kind == CollisionKind::Pair { a: 0, b: 1 }),
        "{:?}",
        s.collisions
    );
    assert!(
        s.collisions
            .iter()
            .any(|c| c.kind == CollisionKind::Obstacle { vehicle: 0 }),
        "{:?}",
        s.collisions
    );
    assert!(s.min_pair_distance_m < 0.3);
    assert!(s.min_obstacle_clearance_m < 0.0);
    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains("\"kind\":\"pair\""), "{json}");
}

#[test]
fn unsupported_and_nan_commands_are_refused() {
    let rt = runtime();
    for (f, nan_result) in [
        (Flavour::Px4, MavResult::MAV_RESULT_DENIED),
        (Flavour::ArduPilot, MavResult::MAV_RESULT_FAILED),
    ] {
        let mut cfg = SimConfig::loopback(f, 1);
        cfg.time = TimeMode::RealTime { speedup: 4.0 };
        let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
        let c = client_for(&sim, 0, f, 4.0);
        c.sleep(0.5);
        assert_eq!(
            c.command(
                MavCmd::MAV_CMD_DO_FENCE_ENABLE,
                [1.0, 0., 0., 0., 0., 0., 0.]
            ),
            Some(MavResult::MAV_RESULT_UNSUPPORTED)
        );
        assert_eq!(
            c.command(MavCmd::MAV_CMD_DO_SET_MODE, [f32::NAN; 7]),
            Some(nan_result)
        );
        let s = stop(&rt, sim);
        assert_eq!(s.vehicles[0].vehicle.non_finite, 1);
    }
}

#[test]
fn sends_to_its_remote_until_a_client_talks_then_answers_the_client() {
    let rt = runtime();
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sink.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let mut cfg = SimConfig::loopback(Flavour::ArduPilot, 1);
    cfg.remote = Some(sitl_sim::driver::RemotePlan {
        host: "127.0.0.1".parse().unwrap(),
        base: sink.local_addr().unwrap().port(),
        stride: 10,
        cap: None,
    });
    cfg.time = TimeMode::RealTime { speedup: 4.0 };
    let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
    let mut buf = [0u8; 512];
    let (n, from) = sink.recv_from(&mut buf).expect("heartbeat at the remote");
    assert_eq!(from, sim.ports().vehicles[0].local);
    assert_eq!(buf[0], 0xFD, "MAVLink 2");
    assert_eq!(buf[7], 0, "a HEARTBEAT ({n} bytes)");
    let c = client_for(&sim, 0, Flavour::ArduPilot, 4.0);
    let m = c.mark();
    assert!(
        c.wait_for(m, 2.0, |msg| matches!(msg, MavMessage::HEARTBEAT(_)))
            .is_some()
    );
    // The remote hears nothing more once the client has talked.
    std::thread::sleep(Duration::from_millis(100));
    while sink.recv_from(&mut buf).is_ok() {}
    sink.set_read_timeout(Some(Duration::from_millis(700)))
        .unwrap();
    assert!(
        sink.recv_from(&mut buf).is_err(),
        "still sending to the remote"
    );
    stop(&rt, sim);
}

#[test]
fn lockstep_does_not_crawl_for_a_dead_guided_client() {
    let rt = runtime();
    let mut cfg = SimConfig::loopback(Flavour::ArduPilot, 1);
    cfg.boot_delay = Some(Duration::from_millis(500));
    // Paced: while nothing holds the clock (disarmed, or climbing under its own takeoff) an
    // unpaced sim floods the client's socket and its ACKs can be lost under load.
    cfg.time = TimeMode::Lockstep {
        timeout: Duration::from_millis(100),
        pace: Some(20.0),
    };
    let sim = rt.block_on(Sim::spawn(cfg)).unwrap();
    let c = client_for(&sim, 0, Flavour::ArduPilot, 1.0);
    assert!(c.wait_ready(20.0));
    assert_eq!(
        c.set_interval(ids::LOCAL_POSITION_NED, 30.0),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(
        c.set_mode(Mode::Offboard),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(c.arm(true), Some(MavResult::MAV_RESULT_ACCEPTED));
    assert_eq!(
        c.command(MavCmd::MAV_CMD_NAV_TAKEOFF, [0., 0., 0., 0., 0., 0., 2.0]),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    // The takeoff climb is not waited for; once hovering in GUIDED the vehicle is, and its
    // client never answers.
    std::thread::sleep(Duration::from_millis(1500));
    let t1 = rt.block_on(sim.sim_time()).unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    let t2 = rt.block_on(sim.sim_time()).unwrap();
    assert!(
        t2 > t1 + Duration::from_secs(5),
        "clock crawls: {t1:?} -> {t2:?}"
    );
    assert_eq!(c.mode(), Some(Mode::Offboard));
    assert!(
        c.last_position().is_some_and(|l| l.z < -1.5),
        "never climbed"
    );
    let s = stop(&rt, sim);
    assert_eq!(
        s.lockstep_timeouts, 3,
        "waited {} times",
        s.lockstep_timeouts
    );
}
