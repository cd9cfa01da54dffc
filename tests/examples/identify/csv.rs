//! One experiment's CSV (format in the example's documentation).

use crate::stream::SpRow;
use mavlink::dialects::ardupilotmega::LOCAL_POSITION_NED_DATA;
use std::time::Instant;

/// Milliseconds from `t0`.
fn ms(t0: Instant, at: Instant) -> i64 {
    at.duration_since(t0).as_millis() as i64
}

/// Three decimals; empty for an unused (NaN) field.
fn num(x: f32) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        String::new()
    }
}

/// Rows of set-points sent and samples received, merged in time order.
pub fn csv(t0: Instant, sps: &[SpRow], samples: &[(Instant, LOCAL_POSITION_NED_DATA)]) -> String {
    // Autopilot clock = host clock + offset; the largest boot - host difference is the sample
    // that arrived quickest.
    let offset = samples
        .iter()
        .map(|(at, l)| i64::from(l.time_boot_ms) - ms(t0, *at))
        .max()
        .unwrap_or(0);
    // Label samples with the phase of the latest set-point sent before them.
    let mut out = String::from("kind,seg,host_ms,boot_ms,mask,x,y,z,vx,vy,vz\n");
    let mut rows: Vec<(Instant, String)> = Vec::new();
    for r in sps {
        let h = ms(t0, r.at);
        let line = format!(
            "sp,{},{},{},{},{},{},{},{},{},{}\n",
            r.seg,
            h,
            h + offset,
            r.sp.mask,
            num(r.sp.p[0]),
            num(r.sp.p[1]),
            num(r.sp.p[2]),
            num(r.sp.v[0]),
            num(r.sp.v[1]),
            num(r.sp.v[2]),
        );
        rows.push((r.at, line));
    }
    for (at, l) in samples {
        let seg = sps
            .iter()
            .rev()
            .find(|r| r.at <= *at)
            .map_or("start", |r| r.seg);
        let line = format!(
            "pos,{},{},{},,{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}\n",
            seg,
            ms(t0, *at),
            l.time_boot_ms,
            l.x,
            l.y,
            l.z,
            l.vx,
            l.vy,
            l.vz
        );
        rows.push((*at, line));
    }
    rows.sort_by_key(|r| r.0);
    for (_, l) in rows {
        out.push_str(&l);
    }
    out
}
