use super::*;
use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd};
use proto::autopilot::Flavour;
use proto::v2;

fn fleet(n: usize, r_a: f64, origins: Vec<Vec2>) -> Fleet {
    Fleet::new(FleetConfig {
        vehicles: (0..n)
            .map(|i| VehicleConfig::new(Flavour::Px4, proto::autopilot::system_id(i)))
            .collect(),
        origins,
        faults: vec![FaultSpec::default(); n],
        world: World::new(vec![]),
        r_a,
        seed: 1,
        signing_key: None,
        epoch_us: 0,
    })
}

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

#[test]
fn unknown_command_ids_are_answered_unsupported() {
    let mut f = fleet(1, 0.3, vec![v2(0.0, 0.0)]);
    let mut frame = wire::frame(
        GCS,
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    // Put command id 0xBEEF in (payload bytes 28-29) and fix the CRC.
    let len = frame[1] as usize;
    frame[10 + 28] = 0xEF;
    frame[10 + 29] = 0xBE;
    let crc = proto::wire::crc(&frame[1..10 + len], MavMessage::extra_crc(76));
    frame[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    f.on_datagram(Route::Vehicle(0), &frame, |_| {});
    f.advance(Duration::from_millis(1));
    let mut acks = vec![];
    while let Some((_, b)) = f.poll_transmit() {
        if b[7] == 77 {
            acks.push(b);
        }
    }
    assert_eq!(acks.len(), 1);
    assert_eq!(&acks[0][10..13], &[0xEF, 0xBE, 3]);
    // A well-formed frame the receiver checks like any other.
    let crc = proto::wire::crc(&acks[0][1..13], MavMessage::extra_crc(77));
    assert_eq!(&acks[0][13..15], &crc.to_le_bytes());
    assert_eq!(f.summary().vehicles[0].vehicle.commands_rejected, 1);
}

#[test]
fn pair_collisions_open_and_close() {
    let mut f = fleet(2, 0.5, vec![v2(0.0, 0.0), v2(0.0, 0.4)]);
    f.advance(Duration::from_millis(50));
    let s = f.summary();
    assert_eq!(s.collision_count, 1);
    assert_eq!(s.collisions[0].kind, CollisionKind::Pair { a: 0, b: 1 });
    assert!((s.min_pair_distance_m - 0.4).abs() < 1e-9);
    assert!(s.collisions[0].end_s >= 0.04);
}

#[test]
fn a_killed_vehicle_goes_silent() {
    let mut f = fleet(2, 0.3, vec![v2(0.0, 0.0), v2(0.0, 2.0)]);
    f.advance(Duration::from_secs(1));
    while f.poll_transmit().is_some() {}
    f.kill(0);
    while f.now() < Duration::from_secs(3) {
        let next = f.poll_timeout().min(Duration::from_secs(3));
        f.advance(next);
    }
    let mut from = [0usize; 2];
    while let Some((i, _)) = f.poll_transmit() {
        from[i] += 1;
    }
    assert_eq!(from[0], 0);
    assert!(from[1] > 50);
    assert!(f.is_dead(0));
    assert!(!f.vehicle(0).snapshot().armed);
}
