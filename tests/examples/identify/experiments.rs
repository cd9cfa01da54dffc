//! The experiments' set-point programs, each flown from a steady hover at `home` (NED) and
//! named by the phases that the CSV's `seg` column and `fit_response`'s figures refer to.

use crate::setpoints::{Gen, pos, posvel, vel};
use std::f32::consts::PI;

/// A set-point program and how long it runs.
pub struct Experiment {
    pub name: &'static str,
    pub secs: f64,
    pub prog: Gen,
}

/// All of them, in the order they are flown.
pub fn experiments(home: [f32; 3]) -> Vec<Experiment> {
    let e = |name, secs, prog| Experiment { name, secs, prog };
    vec![
        e("a1", 13.0, step(home, 1.0)),
        e("a2", 13.0, step(home, 2.0)),
        e("b", 16.0, reversal(home)),
        e("c", 40.0, sine(home)),
        e("d1", 27.0, cruise(home)),
        e("d2", 16.0, moving_reversal(home)),
        e("e", 23.0, pos_steps(home)),
    ]
}

/// Velocity step 0 -> `v` m/s north for 5 s, then 0.
fn step(home: [f32; 3], v: f32) -> Gen {
    let z_t = home[2];
    Box::new(move |t, n| match t {
        t if t < 2.0 => (vel(0.0, 0.0, z_t, n), "hover"),
        t if t < 7.0 => (vel(v, 0.0, z_t, n), "step"),
        _ => (vel(0.0, 0.0, z_t, n), "stop"),
    })
}

/// Velocity +2 m/s east for 4 s, then -2 m/s for 4 s, then 0.
fn reversal(home: [f32; 3]) -> Gen {
    let z_t = home[2];
    Box::new(move |t, n| match t {
        t if t < 2.0 => (vel(0.0, 0.0, z_t, n), "hover"),
        t if t < 6.0 => (vel(0.0, 2.0, z_t, n), "east"),
        t if t < 10.0 => (vel(0.0, -2.0, z_t, n), "west"),
        _ => (vel(0.0, 0.0, z_t, n), "stop"),
    })
}

/// 1 m/s north; lateral sine of 1 m/s: 3 periods of 4 s, 5 of 2 s, 6 of 1 s.
fn sine(home: [f32; 3]) -> Gen {
    let z_t = home[2];
    Box::new(move |t, n| {
        let s = |t0: f64, period: f64| (2.0 * PI * ((t - t0) / period) as f32).sin();
        match t {
            t if t < 2.0 => (vel(0.0, 0.0, z_t, n), "hover"),
            t if t < 5.0 => (vel(1.0, 0.0, z_t, n), "cruise"),
            t if t < 17.0 => (vel(1.0, s(5.0, 4.0), z_t, n), "sine4"),
            t if t < 27.0 => (vel(1.0, s(17.0, 2.0), z_t, n), "sine2"),
            t if t < 33.0 => (vel(1.0, s(27.0, 1.0), z_t, n), "sine1"),
            t if t < 35.0 => (vel(1.0, 0.0, z_t, n), "cruise2"),
            _ => (vel(0.0, 0.0, z_t, n), "stop"),
        }
    })
}

/// Position + velocity: a reference cruising 1.5 m/s north from t = 2 s, stepping 0.5 m east
/// at 14 s, stopping at 20 s.
fn cruise(home: [f32; 3]) -> Gen {
    let z_t = home[2];
    Box::new(move |t, _| {
        let t = t as f32;
        let north = |t: f32| home[0] + 1.5 * (t.min(20.0) - 2.0).max(0.0);
        let east = home[1] + if t >= 14.0 { 0.5 } else { 0.0 };
        let v = if (2.0..20.0).contains(&t) { 1.5 } else { 0.0 };
        let seg = match t {
            t if t < 2.0 => "hover",
            t if t < 14.0 => "cruise",
            t if t < 20.0 => "lat_step",
            _ => "stop",
        };
        (posvel([north(t), east, z_t], [v, 0.0, 0.0]), seg)
    })
}

/// Position + velocity: +2 m/s east for 4 s, -2 m/s for 4 s, then hold; the position is the
/// integral of the velocity.
fn moving_reversal(home: [f32; 3]) -> Gen {
    let z_t = home[2];
    Box::new(move |t, _| {
        let t = t as f32;
        let (east, v, seg) = match t {
            t if t < 2.0 => (0.0, 0.0, "hover"),
            t if t < 6.0 => (2.0 * (t - 2.0), 2.0, "east"),
            t if t < 10.0 => (8.0 - 2.0 * (t - 6.0), -2.0, "west"),
            _ => (0.0, 0.0, "stop"),
        };
        (posvel([home[0], home[1] + east, z_t], [0.0, v, 0.0]), seg)
    })
}

/// Position-only steps of 1 m: north, east, then back diagonally.
fn pos_steps(home: [f32; 3]) -> Gen {
    let z_t = home[2];
    Box::new(move |t, _| {
        let (dn, de, seg) = match t {
            t if t < 2.0 => (0.0, 0.0, "hover"),
            t if t < 9.0 => (1.0, 0.0, "north"),
            t if t < 16.0 => (1.0, 1.0, "east"),
            _ => (0.0, 0.0, "back"),
        };
        (pos([home[0] + dn, home[1] + de, z_t]), seg)
    })
}
