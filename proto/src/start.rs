//! Seeded start positions that never put two UAVs closer than r_a.

use crate::geom::{Vec2, v2};
use crate::world::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Draws per UAV before giving up: far more than any feasible square needs.
const ATTEMPTS_PER_UAV: usize = 100_000;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "could not place UAV {placed} of {n} at least r_a = {r_a} m from the others and outside obstacles within +-{spread} m of the start"
)]
pub struct StartError {
    pub placed: usize,
    pub n: usize,
    pub r_a: f64,
    pub spread: f64,
}

/// Draws `n` positions uniformly in `center +- spread`, each outside every obstacle and farther
/// than `r_a` from those already placed. ChaCha8 makes the same seed give the same bits on
/// every platform.
pub fn sample_start(
    n: usize,
    center: Vec2,
    spread: f64,
    r_a: f64,
    world: &World,
    seed: u64,
) -> Result<Vec<Vec2>, StartError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out: Vec<Vec2> = Vec::with_capacity(n);
    for placed in 0..n {
        let mut ok = false;
        for _ in 0..ATTEMPTS_PER_UAV {
            let p = v2(
                center.x + rng.random_range(-spread..=spread),
                center.y + rng.random_range(-spread..=spread),
            );
            if !world.inside_any(p) && out.iter().all(|q| (p - q).norm() > r_a) {
                out.push(p);
                ok = true;
                break;
            }
        }
        if !ok {
            return Err(StartError {
                placed,
                n,
                r_a,
                spread,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::narrow_passage;

    #[test]
    fn same_seed_same_bits_and_separated() {
        let w = World::new(narrow_passage(0.7));
        let a = sample_start(5, v2(-20.0, 3.5), 1.0, 0.3, &w, 7).unwrap();
        let b = sample_start(5, v2(-20.0, 3.5), 1.0, 0.3, &w, 7).unwrap();
        assert_eq!(a, b);
        let c = sample_start(5, v2(-20.0, 3.5), 1.0, 0.3, &w, 8).unwrap();
        assert_ne!(a, c);
        for seed in 0..200 {
            let ps = sample_start(5, v2(-20.0, 3.5), 1.0, 0.3, &w, seed).unwrap();
            for i in 0..5 {
                assert!((ps[i] - v2(-20.0, 3.5)).abs().max() <= 1.0);
                for j in 0..i {
                    assert!((ps[i] - ps[j]).norm() > 0.3);
                }
            }
        }
    }

    #[test]
    fn infeasible_square_is_an_error() {
        let e = sample_start(50, v2(0.0, 0.0), 0.2, 0.3, &World::default(), 1).unwrap_err();
        assert!(e.placed < 50);
    }
}
