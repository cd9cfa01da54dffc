//! Set-points: what a program asks for, and the MAVLink message that carries it.

use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::type_mask;

/// Gain of the altitude hold carried by velocity set-points (1/s).
const KZ: f32 = 1.0;

/// One set-point: `mask` says which of `p` and `v` are used.
#[derive(Clone, Copy, Debug)]
pub struct Sp {
    pub mask: u16,
    pub p: [f32; 3],
    pub v: [f32; 3],
}

/// Latest sample: position and velocity (NED).
#[derive(Clone, Copy, Debug)]
pub struct Now {
    pub p: [f32; 3],
    pub v: [f32; 3],
}

impl Now {
    pub fn of(l: &LOCAL_POSITION_NED_DATA) -> Now {
        Now {
            p: [l.x, l.y, l.z],
            v: [l.vx, l.vy, l.vz],
        }
    }
}

/// A set-point program: (seconds since it started, latest sample) -> (set-point, phase name).
pub type Gen = Box<dyn FnMut(f64, &Now) -> (Sp, &'static str) + Send>;

/// Velocity set-point with the altitude held at `z_t`.
pub fn vel(vx: f32, vy: f32, z_t: f32, now: &Now) -> Sp {
    Sp {
        mask: type_mask::VELOCITY,
        p: [f32::NAN; 3],
        v: [vx, vy, (KZ * (z_t - now.p[2])).clamp(-1.5, 1.0)],
    }
}

/// Position + velocity set-point.
pub fn posvel(p: [f32; 3], v: [f32; 3]) -> Sp {
    Sp {
        mask: type_mask::POSITION_VELOCITY,
        p,
        v,
    }
}

/// Position-only set-point.
pub fn pos(p: [f32; 3]) -> Sp {
    Sp {
        mask: type_mask::POSITION,
        p,
        v: [f32::NAN; 3],
    }
}

/// SET_POSITION_TARGET_LOCAL_NED for `sp` (unused fields sent as 0), `echo` in its
/// time_boot_ms.
pub fn message(sp: &Sp, sysid: u8, echo: u32) -> MavMessage {
    let f = |x: f32| if x.is_finite() { x } else { 0.0 };
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: echo,
        x: f(sp.p[0]),
        y: f(sp.p[1]),
        z: f(sp.p[2]),
        vx: f(sp.v[0]),
        vy: f(sp.v[1]),
        vz: f(sp.v[2]),
        type_mask: PositionTargetTypemask::from_bits_truncate(sp.mask),
        target_system: sysid,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}
