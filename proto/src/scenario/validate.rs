//! The rules a scenario file must meet, one function per section, so each reads on its own.

use super::{
    FormationSection, GoalSection, MissionSection, ObstacleSpec, RunSection, Scenario,
    ScenarioError, ScenarioFile, StartSection, UavSection, VehicleSection, WorldSection,
};
use crate::geom::{Vec2, v2};
use crate::params::{Gains, Params, Profile};
use crate::world::{NARROW_PASSAGE_MAX_WIDTH, Obstacle, Polygon, World, narrow_passage};
use std::path::Path;

/// Validates a parsed file; `path` names the file in errors.
pub(super) fn validate(file: ScenarioFile, path: &Path) -> Result<Scenario, ScenarioError> {
    Validator { path }.validate(file)
}

pub(super) struct Validator<'a> {
    path: &'a Path,
}

/// The largest formation a scenario may ask for.
pub const MAX_UAVS: usize = 5000;

impl<'a> Validator<'a> {
    pub(super) fn new(path: &'a Path) -> Self {
        Self { path }
    }
}

impl Validator<'_> {
    pub(super) fn err(&self, field: impl Into<String>, rule: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.path.to_owned(),
            field: field.into(),
            rule: rule.into(),
        }
    }

    pub(super) fn positive(&self, field: &str, v: f64) -> Result<(), ScenarioError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.err(field, format!("must be a finite number > 0 (got {v})")))
        }
    }

    fn point(&self, field: &str, p: [f64; 2]) -> Result<Vec2, ScenarioError> {
        if p.iter().all(|c| c.is_finite()) {
            Ok(v2(p[0], p[1]))
        } else {
            Err(self.err(field, format!("coordinates must be finite (got {p:?})")))
        }
    }

    fn outside(&self, field: &str, p: Vec2, world: &World) -> Result<(), ScenarioError> {
        if world.inside_any(p) {
            Err(self.err(
                field,
                format!(
                    "({}, {}) lies inside an obstacle; it must be outside",
                    p.x, p.y
                ),
            ))
        } else {
            Ok(())
        }
    }

    fn validate(&self, file: ScenarioFile) -> Result<Scenario, ScenarioError> {
        let f = &file.formation;
        let u = &file.uav;
        self.formation(f)?;
        self.gains(&file.gains)?;
        self.uav(u)?;
        self.profile(&file.profile, u)?;
        self.run(&file.run)?;
        let world = self.world(&file.world)?;
        let goal = self.goal(&file.goal, &world)?;
        let (center, start_positions) = self.start(&file.start, f, u, &world)?;
        self.mission(&file.mission)?;
        self.vehicles(&file.vehicles, f)?;
        let soak = self.soak(&file.soak, &file.run, &file.mission)?;

        let params = Params {
            d: f.d,
            alpha: f.alpha_deg.to_radians(),
            gains: file.gains,
            r_a: u.r_a,
            r_s: u.r_s,
            v_max: u.v_max,
            profile: file.profile,
        };
        let name = file.name.clone().unwrap_or_else(|| {
            self.path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "scenario".into())
        });
        Ok(Scenario {
            name,
            source: self.path.to_owned(),
            n: f.n,
            params,
            run: file.run.clone(),
            start_center: center,
            start_spread: file.start.spread,
            start_positions,
            goal,
            world,
            soak,
            file,
        })
    }

    fn formation(&self, f: &FormationSection) -> Result<(), ScenarioError> {
        if f.n < 2 {
            return Err(self.err(
                "formation.n",
                format!("a formation needs n >= 2 UAVs (got {})", f.n),
            ));
        }
        if f.n > MAX_UAVS {
            return Err(self.err(
                "formation.n",
                format!(
                    "at most {MAX_UAVS} UAVs (the largest formation the project measures and tests); got {}",
                    f.n
                ),
            ));
        }
        self.positive("formation.d", f.d)?;
        if !(f.alpha_deg.is_finite() && f.alpha_deg > 0.0 && f.alpha_deg <= 180.0) {
            return Err(self.err(
                "formation.alpha_deg",
                format!(
                    "must be in (0, 180] degrees from the leader's heading (got {})",
                    f.alpha_deg
                ),
            ));
        }
        Ok(())
    }

    fn gains(&self, g: &Gains) -> Result<(), ScenarioError> {
        for (name, v) in [
            ("gains.k_f", g.k_f),
            ("gains.k_g", g.k_g),
            ("gains.k_o", g.k_o),
            ("gains.k_c", g.k_c),
            ("gains.beta_c", g.beta_c),
            ("gains.k_r", g.k_r),
            ("gains.beta_r", g.beta_r),
        ] {
            self.positive(name, v)?;
        }
        Ok(())
    }

    fn uav(&self, u: &UavSection) -> Result<(), ScenarioError> {
        self.positive("uav.r_a", u.r_a)?;
        self.positive("uav.r_s", u.r_s)?;
        self.positive("uav.v_max", u.v_max)?;
        if u.r_a >= u.r_s {
            return Err(self.err(
                "uav.r_a",
                format!(
                    "the alert radius must be smaller than the sensing radius: r_a < r_s (got {} >= {})",
                    u.r_a, u.r_s
                ),
            ));
        }
        Ok(())
    }

    fn profile(&self, pr: &Profile, u: &UavSection) -> Result<(), ScenarioError> {
        self.positive("profile.guard_distance", pr.guard_distance)?;
        if pr.singularity_guards && pr.guard_distance >= u.r_a {
            return Err(self.err(
                "profile.guard_distance",
                format!(
                    "must be smaller than uav.r_a (got {} >= {})",
                    pr.guard_distance, u.r_a
                ),
            ));
        }
        if let Some(l) = pr.goal_speed_limit {
            self.positive("profile.goal_speed_limit", l)?;
        }
        if !(pr.goal_deadband.is_finite() && pr.goal_deadband >= 0.0) {
            return Err(self.err(
                "profile.goal_deadband",
                format!("must be a finite number >= 0 (got {})", pr.goal_deadband),
            ));
        }
        self.positive("profile.obstacle_gain_factor", pr.obstacle_gain_factor)?;
        self.positive("profile.safety_margin", pr.safety_margin)?;
        self.positive("profile.safety_clearance", pr.safety_clearance)?;
        self.positive("profile.safety_time_constant", pr.safety_time_constant)?;
        Ok(())
    }

    fn run(&self, r: &RunSection) -> Result<(), ScenarioError> {
        self.positive("run.dt", r.dt)?;
        if r.max_steps == 0 {
            return Err(self.err("run.max_steps", "must be at least 1"));
        }
        self.positive("run.goal_tolerance", r.goal_tolerance)?;
        if !(r.start_window_s.is_finite() && r.start_window_s >= 0.0) {
            return Err(self.err(
                "run.start_window_s",
                format!("must be a finite number >= 0 (got {})", r.start_window_s),
            ));
        }
        Ok(())
    }

    fn world(&self, w: &WorldSection) -> Result<World, ScenarioError> {
        let mut obstacles = Vec::new();
        if let Some(np) = &w.narrow_passage {
            if !(np.width.is_finite() && np.width > 0.0 && np.width < NARROW_PASSAGE_MAX_WIDTH) {
                return Err(self.err(
                    "world.narrow_passage.width",
                    format!(
                        "must be in (0, {NARROW_PASSAGE_MAX_WIDTH}) m (got {})",
                        np.width
                    ),
                ));
            }
            obstacles.extend(narrow_passage(np.width));
        }
        for (k, o) in w.obstacles.iter().enumerate() {
            obstacles.push(self.obstacle(k, o)?);
        }
        let mut world = World::new(obstacles);
        if let Some([lo, hi]) = w.bounds {
            let lo = self.point("world.bounds", lo)?;
            let hi = self.point("world.bounds", hi)?;
            if !(lo.x < hi.x && lo.y < hi.y) {
                return Err(self.err(
                    "world.bounds",
                    "must be [[x_min, y_min], [x_max, y_max]] with min < max",
                ));
            }
            world.bounds = Some((lo, hi));
        }
        Ok(world)
    }

    fn obstacle(&self, k: usize, o: &ObstacleSpec) -> Result<Obstacle, ScenarioError> {
        let field = format!("world.obstacles[{k}]");
        Ok(match o {
            ObstacleSpec::Polygon { vertices } => {
                let vs = vertices
                    .iter()
                    .map(|&p| self.point(&format!("{field}.vertices"), p))
                    .collect::<Result<Vec<_>, _>>()?;
                Obstacle::Polygon(
                    Polygon::new(vs)
                        .map_err(|e| self.err(format!("{field}.vertices"), e.to_string()))?,
                )
            }
            ObstacleSpec::Circle { center, radius } => {
                let c = self.point(&format!("{field}.center"), *center)?;
                self.positive(&format!("{field}.radius"), *radius)?;
                Obstacle::Circle {
                    center: c,
                    radius: *radius,
                }
            }
        })
    }

    fn goal(&self, goal: &GoalSection, world: &World) -> Result<Vec2, ScenarioError> {
        let goal = self.point("goal.position", goal.position)?;
        self.outside("goal.position", goal, world)?;
        Ok(goal)
    }

    /// The start centre and the explicit start positions, if any.
    fn start(
        &self,
        start: &StartSection,
        f: &FormationSection,
        u: &UavSection,
        world: &World,
    ) -> Result<(Vec2, Option<Vec<Vec2>>), ScenarioError> {
        let center = self.point("start.center", start.center)?;
        self.outside("start.center", center, world)?;
        let start_positions = match &start.positions {
            Some(ps) => {
                if ps.len() != f.n {
                    return Err(self.err(
                        "start.positions",
                        format!(
                            "must list one position per UAV: formation.n = {} but {} given",
                            f.n,
                            ps.len()
                        ),
                    ));
                }
                let mut out: Vec<Vec2> = Vec::with_capacity(ps.len());
                for (k, &p) in ps.iter().enumerate() {
                    let field = format!("start.positions[{k}]");
                    let p = self.point(&field, p)?;
                    self.outside(&field, p, world)?;
                    if let Some((j, q)) = out
                        .iter()
                        .enumerate()
                        .find(|(_, q)| (**q - p).norm() < u.r_a)
                    {
                        return Err(self.err(
                            field,
                            format!(
                                "must be at least uav.r_a = {} m from start.positions[{j}] (they are {:.3} m apart)",
                                u.r_a,
                                (q - p).norm()
                            ),
                        ));
                    }
                    out.push(p);
                }
                Some(out)
            }
            None => {
                self.positive("start.spread", start.spread)?;
                // Packing bound: n discs of diameter r_a must fit in the square.
                let side = 2.0 * start.spread;
                let capacity = ((side / u.r_a).floor() + 1.0).powi(2);
                if (f.n as f64) > capacity {
                    return Err(self.err(
                        "start.spread",
                        format!(
                            "a square of half-width {} m cannot hold {} UAVs r_a = {} m apart",
                            start.spread, f.n, u.r_a
                        ),
                    ));
                }
                None
            }
        };
        Ok((center, start_positions))
    }

    fn mission(&self, m: &MissionSection) -> Result<(), ScenarioError> {
        for (name, v) in [
            ("mission.altitude", m.altitude),
            ("mission.altitude_tolerance", m.altitude_tolerance),
            ("mission.altitude_gain", m.altitude_gain),
            ("mission.vz_max", m.vz_max),
            ("mission.telemetry_max_age_s", m.telemetry_max_age_s),
            ("mission.heartbeat_timeout_s", m.heartbeat_timeout_s),
            ("mission.connect_timeout_s", m.connect_timeout_s),
            ("mission.arm_timeout_s", m.arm_timeout_s),
            ("mission.climb_timeout_s", m.climb_timeout_s),
            ("mission.prestream_s", m.prestream_s),
            ("mission.settle_s", m.settle_s),
            ("mission.end_timeout_s", m.end_timeout_s),
            ("mission.tracking_leash_m", m.tracking_leash_m),
            ("mission.safety_time_constant_s", m.safety_time_constant_s),
        ] {
            self.positive(name, v)?;
        }
        Ok(())
    }

    fn vehicles(
        &self,
        vehicles: &[VehicleSection],
        f: &FormationSection,
    ) -> Result<(), ScenarioError> {
        if !vehicles.is_empty() && vehicles.len() != f.n {
            return Err(self.err(
                "vehicles",
                format!(
                    "must list one vehicle per UAV: formation.n = {} but {} listed",
                    f.n,
                    vehicles.len()
                ),
            ));
        }
        let mut ids = std::collections::BTreeMap::new();
        for (k, v) in vehicles.iter().enumerate() {
            let field = format!("vehicles[{k}]");
            if v.system_id == 0 || v.system_id == 255 {
                return Err(self.err(
                    format!("{field}.system_id"),
                    format!(
                        "must be in 1..=254 (0 is broadcast, 255 is the companion); got {}",
                        v.system_id
                    ),
                ));
            }
            if let Some(prev) = ids.insert(v.system_id, k) {
                return Err(self.err(
                    format!("{field}.system_id"),
                    format!(
                        "system id {} is already used by vehicles[{prev}]: vehicles must be told apart by system id",
                        v.system_id
                    ),
                ));
            }
            v.url
                .parse::<crate::endpoint::Endpoint>()
                .map_err(|e| self.err(format!("{field}.url"), e.to_string()))?;
            self.point(&format!("{field}.origin"), v.origin)?;
            if let Some(fl) = &v.flavour {
                fl.parse::<crate::autopilot::Flavour>()
                    .map_err(|e| self.err(format!("{field}.flavour"), e.to_string()))?;
            }
        }
        Ok(())
    }
}
