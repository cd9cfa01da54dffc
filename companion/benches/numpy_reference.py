"""The published narrow-passage loop in numpy: the speed anchor of `benches/control.rs`.

This ports the authors' published MATLAB loop as our reference profile runs it, i.e. exactly
what `companion::sim::Simulation` computes for `configs/reference/narrow-passage.toml`, so
that the benchmark compares the same algorithm, the same steps and the same profile:

* Sequential in-place update: each step updates UAV 0..n-1 in turn, and UAV i sees the new
  position and velocity of UAVs 0..i-1 (`UpdateOrder::Sequential` in `companion::stepper`).
  That is why the loop over UAVs stays a Python loop; the work inside it (all pairs, all
  polygon edges) is vectorised.
* The leader (slot ceil(n/2), 0-based `(n + 1) // 2 - 1`) gets the goal term, clipped to
  `goal_speed_limit` and zero within `goal_deadband`; followers get the formation term
  towards their V slot plus the leader's last applied velocity. The V is oriented along the
  leader's last applied velocity, or towards the goal while the leader has none (the first
  step), as `proto::controller::FormationFrame` does.
* Pairs (`proto::controller::Controller::command_from`): the published wing rule
  `(i <= l and j <= l) or (i > l and j >= l)` decides same-wing; same-wing pairs get the
  reconfiguration term at any distance, the others the collision term within r_s (`<=`).
  No singularity guards: both terms are the published formulas.
* Obstacles (`proto::world`): per polygon, the closest point over its true edges; the term
  applies when that distance is `<= r_s`, with the gain k_o times `obstacle_gain_factor`,
  pushing along (p - closest) / |p - closest| as the published code does (also from inside).
  Rust first skips a polygon whose bounding box is beyond r_s: that saves work, not terms.
* The sum is clipped to v_max by norm, then p += u dt.
* The run stops when the leader is within `goal_tolerance` of the goal, checked before each
  step, or after `max_steps` steps.

The floating-point operations are written in the same order as the Rust code (for example
|x|^2.5 as x * x * sqrt(x), norms as sqrt(x*x + y*y), the closest point as a + ab t before
p - closest), so the two runs agree to within the rounding of `exp`: numpy's vectorised exp
and the C library's (which Rust calls) differ in the last bit for a few percent of
arguments. The loop carries such differences forward, but the final positions still agree
to about 1e-14 m.

Not ported, because this run never reaches them: Rust's fallbacks for coincident UAVs or a
UAV exactly on an obstacle edge (directions of zero-length vectors), and its handling of
infinite terms in the speed clip (a pair exactly r_a apart).

Modes:
  --check   run once and print JSON: steps, whether the goal was reached, final positions
            and the minimum pair distance over all samples (the start included).
  --serve   read integers k from stdin, one a line; for each, run the loop k times and print
            the total seconds (time.perf_counter) of those runs, loop only, on one line.
"""

import argparse
import json
import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

DEFAULT_SCENARIO = (
    Path(__file__).resolve().parents[2] / "configs" / "reference" / "narrow-passage.toml"
)

# The profile this port implements; any other scenario profile is refused.
REQUIRED_PROFILE = {
    "update": "sequential",
    "wing_rule": "reference",
    "reconfiguration_range": "unlimited",
    "gate": "inclusive",
    "singularity_guards": False,
    "safety_filter": False,
}

# A velocity shorter than this has no heading (proto::controller::unit_heading).
MIN_HEADING_SPEED = 1e-9


def norm(v):
    """Euclidean norm over the last axis, summed in the same order as the Rust code."""
    return np.sqrt((v * v).sum(axis=-1))


class NarrowPassage:
    """The scenario's constants, prepared once; `run` is the loop."""

    def __init__(self, scenario_path):
        """Read the scenario and precompute what does not change during a run."""
        with open(scenario_path, "rb") as f:
            sc = tomllib.load(f)
        profile = sc["profile"]
        for key, want in REQUIRED_PROFILE.items():
            if profile.get(key) != want:
                raise SystemExit(
                    f"{scenario_path}: profile.{key} is {profile.get(key)!r}; "
                    f"this port implements {want!r}"
                )
        form, gains, uav, run = sc["formation"], sc["gains"], sc["uav"], sc["run"]

        self.n = n = form["n"]
        self.leader = leader = (n + 1) // 2 - 1
        self.d = form["d"]
        alpha = math.radians(form["alpha_deg"])
        self.sin_a, self.cos_a = math.sin(alpha), math.cos(alpha)
        self.k_f, self.k_g = gains["k_f"], gains["k_g"]
        self.k_o = gains["k_o"] * profile["obstacle_gain_factor"]
        self.k_c, self.beta_c = gains["k_c"], gains["beta_c"]
        self.k_r, self.beta_r = gains["k_r"], gains["beta_r"]
        if self.beta_r != 2.5:
            raise SystemExit("this port writes |x|^beta_r as x * x * sqrt(x): beta_r = 2.5")
        self.r_a, self.r_s, self.v_max = uav["r_a"], uav["r_s"], uav["v_max"]
        self.goal_limit = profile["goal_speed_limit"]
        self.goal_deadband = profile["goal_deadband"]
        self.dt, self.max_steps = run["dt"], run["max_steps"]
        self.tolerance = run["goal_tolerance"]

        self.start = np.array(sc["start"]["positions"], dtype=float)
        if self.start.shape != (n, 2):
            raise SystemExit("this port needs explicit start positions, one per UAV")
        self.goal = np.array(sc["goal"]["position"], dtype=float)

        # Per UAV i: the other slots j (ascending, as the Rust loop visits them), which of
        # them share i's wing, and their desired distance d |i - j|.
        slots = np.arange(n)
        self.others = [slots[slots != i] for i in range(n)]
        self.same_wing = [
            ((i <= leader) & (j <= leader)) | ((i > leader) & (j >= leader))
            for i, j in zip(slots, self.others, strict=True)
        ]
        self.d_ij = [
            self.d * np.abs(i - j).astype(float) for i, j in zip(slots, self.others, strict=True)
        ]
        self.slot_distance = [self.d * abs(i - leader) for i in range(n)]

        # Polygon edges as (polygon, edge, xy) arrays: edge k runs from vertex k to k + 1.
        polygons = [np.array(o["vertices"], dtype=float) for o in sc["world"]["obstacles"]]
        if any(o["type"] != "polygon" for o in sc["world"]["obstacles"]):
            raise SystemExit("this port handles polygon obstacles only")
        if len({len(p) for p in polygons}) != 1:
            raise SystemExit("this port stacks polygons with the same vertex count")
        self.edge_a = np.stack(polygons)
        self.edge_ab = np.roll(self.edge_a, -1, axis=1) - self.edge_a
        self.edge_len2 = (self.edge_ab * self.edge_ab).sum(axis=2)
        self.polygon_rows = np.arange(len(polygons))

    def leader_heading(self, pos, vel):
        """Return the V's heading: the leader's last applied velocity, else to the goal."""
        v = vel[self.leader]
        speed = norm(v)
        if speed > MIN_HEADING_SPEED:
            return v / speed
        # While the loop runs the leader is farther than goal_tolerance from the goal, so
        # this has a direction (Rust's last fallback, the leader's old heading, is unused).
        to_goal = self.goal - pos[self.leader]
        return to_goal / norm(to_goal)

    def command(self, i, pos, vel):
        """Saturated velocity command of UAV i, from the current (partly updated) state."""
        p = pos[i]
        if i == self.leader:
            e = p - self.goal
            if norm(e) <= self.goal_deadband:
                base = np.zeros(2)
            else:
                base = -self.k_g * e
                speed = norm(base)
                if speed > self.goal_limit:
                    base = base * (self.goal_limit / speed)
        else:
            hx, hy = self.leader_heading(pos, vel)
            c, s = self.cos_a, self.sin_a
            if i < self.leader:
                wing = np.array([hx * c - hy * s, hy * c + hx * s])
            else:
                wing = np.array([hx * c + hy * s, hy * c - hx * s])
            desired = pos[self.leader] + wing * self.slot_distance[i]
            base = -self.k_f * (p - desired) + vel[self.leader]

        # Every other UAV at once: reconfiguration (same wing, any distance) or collision
        # (other wing, within r_s), each along p_ij / |p_ij|.
        p_ij = p - pos[self.others[i]]
        dist = norm(p_ij)
        unit = p_ij / dist[:, None]
        delta = dist - self.r_a
        same = self.same_wing[i]
        x = np.abs(dist - self.d_ij[i])
        reconf = np.where(same, self.k_r * (x * x * np.sqrt(x)) / (delta * delta), 0.0)
        collide = np.where(
            ~same & (dist <= self.r_s),
            self.k_c * np.exp(-self.beta_c * delta) / delta,
            0.0,
        )
        u_c = (collide[:, None] * unit).sum(axis=0)
        u_r = (reconf[:, None] * unit).sum(axis=0)

        # Every polygon edge at once; then each polygon's closest point.
        w = p - self.edge_a
        t = np.clip((w * self.edge_ab).sum(axis=2) / self.edge_len2, 0.0, 1.0)
        diff = p - (self.edge_a + self.edge_ab * t[..., None])
        d2 = (diff * diff).sum(axis=2)
        nearest = d2.argmin(axis=1)
        away = diff[self.polygon_rows, nearest]
        d_o = np.sqrt(d2[self.polygon_rows, nearest])
        push = np.where(
            d_o <= self.r_s,
            self.k_o * (1.0 / (d_o * d_o) - 1.0 / (self.r_s * self.r_s)),
            0.0,
        )
        u_o = (push[:, None] * (away / d_o[:, None])).sum(axis=0)

        u = base + u_o + u_c + u_r
        speed = norm(u)
        if speed > self.v_max:
            u = u * (self.v_max / speed)
        return u

    def run(self, record=False):
        """One run from the start positions: (steps, final positions, samples or None)."""
        pos = self.start.copy()
        vel = np.zeros_like(pos)
        samples = [pos.copy()] if record else None
        steps = 0
        # `not <=` rather than `>`: a NaN distance keeps running to the step cap, as in Rust.
        while not norm(pos[self.leader] - self.goal) <= self.tolerance:
            if steps >= self.max_steps:
                break
            for i in range(self.n):
                u = self.command(i, pos, vel)
                pos[i] += u * self.dt
                vel[i] = u
            steps += 1
            if record:
                samples.append(pos.copy())
        return steps, pos, samples


def check(sim):
    """Run once, recording every sample, and return what `--check` prints."""
    steps, pos, samples = sim.run(record=True)
    traj = np.stack(samples)
    gaps = norm(traj[:, :, None, :] - traj[:, None, :, :])
    upper = np.triu_indices(sim.n, k=1)
    return {
        "numpy": np.__version__,
        "steps": steps,
        "reached_goal": bool(norm(pos[sim.leader] - sim.goal) <= sim.tolerance),
        "final_positions": pos.tolist(),
        "min_pair_distance": float(gaps[:, upper[0], upper[1]].min()),
    }


def serve(sim):
    """Answer each stdin line k with the seconds that k whole runs take."""
    for line in sys.stdin:
        k = int(line)
        t0 = time.perf_counter()
        for _ in range(k):
            sim.run()
        print(time.perf_counter() - t0, flush=True)


def main():
    """Parse the mode, prepare the scenario once, then check or serve."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="run once, print JSON")
    mode.add_argument("--serve", action="store_true", help="time k runs per stdin line")
    ap.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    args = ap.parse_args()
    sim = NarrowPassage(args.scenario)
    if args.check:
        print(json.dumps(check(sim)))
    else:
        serve(sim)


if __name__ == "__main__":
    main()
