//! Property: for any finite input, every command is finite and within v_max, in both profiles,
//! including pairs at or inside r_a, coincident UAVs, UAVs on or inside obstacles and a leader at rest.

use proptest::prelude::*;
use proto::world::narrow_passage;
use proto::{Controller, Obstacle, Params, Profile, UavState, Vec2, World, v2};

#[derive(Clone, Debug)]
enum Placement {
    Free(f64, f64),
    /// Exactly on top of an earlier UAV.
    Coincident(usize),
    /// At distance `r_a * factor` from an earlier UAV, in direction `theta`.
    Near(usize, f64, f64),
    /// On the corridor walls or inside the obstacles.
    Wall(f64, f64),
}

fn placement() -> impl Strategy<Value = Placement> {
    prop_oneof![
        4 => (-25.0f64..25.0, -1.0f64..8.0).prop_map(|(x, y)| Placement::Free(x, y)),
        1 => (0usize..16).prop_map(Placement::Coincident),
        2 => (0usize..16, prop_oneof![Just(1.0), Just(0.999), 0.0f64..1.2], 0.0f64..6.3)
            .prop_map(|(j, f, t)| Placement::Near(j, f, t)),
        2 => (10.0f64..15.0, prop_oneof![Just(3.15), Just(3.85), 2.0f64..5.0])
            .prop_map(|(x, y)| Placement::Wall(x, y)),
    ]
}

fn build(placements: &[Placement], r_a: f64) -> Vec<Vec2> {
    let mut ps: Vec<Vec2> = Vec::new();
    for pl in placements {
        let p = match *pl {
            Placement::Free(x, y) | Placement::Wall(x, y) => v2(x, y),
            Placement::Coincident(j) if !ps.is_empty() => ps[j % ps.len()],
            Placement::Near(j, f, t) if !ps.is_empty() => {
                ps[j % ps.len()] + v2(t.cos(), t.sin()) * (r_a * f)
            }
            _ => v2(0.0, 0.0),
        };
        ps.push(p);
    }
    ps
}

fn world() -> World {
    let mut obstacles = narrow_passage(0.7);
    obstacles.push(Obstacle::Circle {
        center: v2(-5.0, 3.5),
        radius: 0.5,
    });
    World::new(obstacles)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn commands_are_finite_and_bounded(
        placements in prop::collection::vec(placement(), 2..16),
        vels in prop::collection::vec((-3.0f64..3.0, -3.0f64..3.0, any::<bool>()), 16),
        headings in prop::collection::vec(-4.0f64..4.0, 16),
        goal in prop_oneof![
            (-25.0f64..25.0, -1.0f64..8.0).prop_map(|(x, y)| Some(v2(x, y))),
            Just(None),
        ],
        reference in any::<bool>(),
    ) {
        let params = Params {
            profile: if reference { Profile::reference() } else { Profile::default() },
            ..Params::default()
        };
        let ps = build(&placements, params.r_a);
        let states: Vec<UavState> = ps
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let (vx, vy, rest) = vels[i];
                UavState::with_heading(p, if rest { Vec2::zeros() } else { v2(vx, vy) }, headings[i])
            })
            .collect();
        // `None`: the goal sits exactly on the leader (a leader at rest on its goal).
        let goal = goal.unwrap_or(states[proto::vshape::leader_index(states.len())].p);
        let w = world();
        let mut c = Controller::new(params);
        let mut out = Vec::new();
        c.commands(&states, &w, goal, &mut out);
        prop_assert_eq!(out.len(), states.len());
        for (i, cmd) in out.iter().enumerate() {
            prop_assert!(cmd.u.x.is_finite() && cmd.u.y.is_finite(), "uav {}: {:?}", i, cmd);
            prop_assert!(cmd.u.norm() <= params.v_max * (1.0 + 1e-12), "uav {}: {:?}", i, cmd);
            let single = c.command(i, &states, &w, goal);
            prop_assert!(single.u.x.is_finite() && single.u.y.is_finite());
            prop_assert!(single.u.norm() <= params.v_max * (1.0 + 1e-12));
            if !reference {
                // With the guards on, every individual term is finite too.
                for t in [cmd.terms.formation, cmd.terms.goal, cmd.terms.obstacle, cmd.terms.collision, cmd.terms.reconfiguration] {
                    prop_assert!(t.x.is_finite() && t.y.is_finite(), "uav {}: {:?}", i, cmd.terms);
                }
            }
        }
    }

    #[test]
    fn guarded_repulsion_separates_close_pairs(
        x in -5.0f64..5.0, y in -5.0f64..5.0, f in 0.0f64..1.0, theta in 0.0f64..6.3,
    ) {
        // Two UAVs inside r_a (or coincident) are always pushed apart by the default profile.
        let params = Params::default();
        let a = v2(x, y);
        let b = a + v2(theta.cos(), theta.sin()) * params.r_a * f;
        let states = vec![UavState::at(a), UavState::at(b)];
        let c = Controller::new(params);
        let w = World::default();
        let goal = v2(100.0, 0.0);
        let ua = c.command(0, &states, &w, goal).terms;
        let ub = c.command(1, &states, &w, goal).terms;
        let ra = ua.collision + ua.reconfiguration;
        let rb = ub.collision + ub.reconfiguration;
        // Relative push along the separation direction is outward.
        let sep = if (a - b).norm() > 1e-12 { (a - b).normalize() } else { proto::geom::pair_fallback(0, 1) };
        prop_assert!((ra - rb).dot(&sep) > 0.0, "{:?} {:?}", ra, rb);
    }
}
