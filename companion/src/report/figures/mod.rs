//! The figures of a run, after the paper's: the map with trajectories and key formations,
//! reconfiguration activity, pair distances, formation error, consecutive distance, order;
//! and, for flights and soaks, their message timing.

mod map;
mod timeline;
pub mod timing;

pub use map::trajectories;
pub use timeline::{consecutive_distance, formation_error, order, pair_distances, reconfiguration};

pub(super) fn extent(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
}
