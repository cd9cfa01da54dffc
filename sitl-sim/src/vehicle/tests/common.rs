//! Pins what must hold whatever the flavour: model, frames, parameters, wire, determinism.

use super::*;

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
fn the_ideal_model_is_a_single_integrator() {
    let mut cfg = VehicleConfig::new(Flavour::ArduPilot, 1);
    cfg.model = crate::ModelParams::ideal(2.0);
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

/// A vehicle's streams run on its own phase, before a rate request and after it, as an
/// autopilot keeps its own schedule; phase zero is the fleet's shared grid.
#[test]
fn streams_keep_the_vehicles_phase() {
    let lpn_offsets = |phase: Duration| {
        let mut cfg = VehicleConfig::new(Flavour::Px4, 1);
        cfg.stream_phase = phase;
        let mut r = Rig::with(cfg);
        r.gcs_heartbeat();
        r.run_to(s(1.0));
        let default_rate: Vec<Duration> = r
            .out
            .iter()
            .filter(|(_, m)| is_lpn(m))
            .map(|(t, _)| *t)
            .collect();
        r.out.clear();
        // Asked for 50 Hz at an instant off every grid.
        r.run_to(s(1.0123));
        assert_eq!(
            r.interval(Stream::LocalPositionNed.msg_id(), 50.0),
            MavResult::MAV_RESULT_ACCEPTED
        );
        r.out.clear();
        r.run_to(s(2.0));
        let at_50hz: Vec<u128> = r
            .out
            .iter()
            .filter(|(_, m)| is_lpn(m))
            .map(|(t, _)| t.as_micros() % 20_000)
            .collect();
        (default_rate, at_50hz)
    };
    let (aligned, aligned_50) = lpn_offsets(Duration::ZERO);
    let (shifted, shifted_50) = lpn_offsets(Duration::from_micros(1_234_567));
    assert!(aligned.len() > 10 && aligned_50.len() > 40);
    assert!(aligned_50.iter().all(|&us| us == 0), "{aligned_50:?}");
    // 1 234 567 us is 14 567 us into a 20 ms period.
    assert!(shifted_50.iter().all(|&us| us == 14_567), "{shifted_50:?}");
    // Before the request, the default 30 Hz schedule is shifted by the phase within one
    // interval, not delayed by all of it.
    let iv = Stream::LocalPositionNed
        .default_interval(Flavour::Px4)
        .unwrap();
    let shift = Duration::from_nanos((1_234_567_000u128 % iv.as_nanos()) as u64);
    assert_eq!(shifted[0], aligned[0] + shift);
    for (a, b) in aligned.iter().zip(&shifted) {
        assert_eq!(*b, *a + shift);
    }
}
