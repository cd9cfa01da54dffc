//! The constants a GCS can read and set by name sit beside the protocol that reaches them.

use super::Vehicle;
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::Flavour;
use std::time::Duration;

/// Per-flavour constants that are parameters on the real autopilot, at their defaults.
#[derive(Clone, Copy, Debug)]
pub(super) struct Profile {
    /// From a takeoff request (ArduPilot) or arming (PX4) until the motors lift the vehicle.
    pub(super) spool_up: Duration,
    pub(super) takeoff_speed: f64,
    /// PX4 MPC_TKO_RAMP_T: the climb rate ramps up over this time.
    pub(super) takeoff_ramp: Duration,
    /// PX4 MIS_TAKEOFF_ALT (m).
    pub(super) default_takeoff_alt: f64,
    /// A takeoff counts as done this close below its altitude (PX4 NAV_MC_ALT_RAD); the hold
    /// that follows finishes the climb.
    pub(super) takeoff_done_within: f64,
    pub(super) land_speed: f64,
    /// Time on the ground after touchdown before the automatic disarm.
    pub(super) land_disarm_delay: Duration,
    /// Armed on the ground without taking off for this long disarms (COM_DISARM_PRFLT /
    /// DISARM_DELAY).
    pub(super) preflight_disarm: Duration,
    pub(super) rtl_min_alt: f64,
    pub(super) rtl_max_alt: f64,
    pub(super) cruise_speed: f64,
    /// When the first HEARTBEAT and the first LOCAL_POSITION_NED go out after boot.
    pub(super) first_heartbeat: Duration,
    pub(super) first_local_position: Duration,
}

impl Profile {
    pub(super) fn of(f: Flavour, boot_delay: Duration) -> Self {
        match f {
            Flavour::Px4 => Profile {
                spool_up: Duration::from_millis(1500),
                takeoff_speed: 1.5,
                takeoff_ramp: Duration::from_secs(3),
                default_takeoff_alt: 2.5,
                takeoff_done_within: 0.8,
                land_speed: 0.7,
                land_disarm_delay: Duration::from_secs(2),
                preflight_disarm: Duration::from_secs(10),
                rtl_min_alt: 0.0,
                rtl_max_alt: 60.0,
                cruise_speed: 5.0,
                first_heartbeat: Duration::from_millis(1400).min(boot_delay),
                first_local_position: Duration::from_millis(500).min(boot_delay),
            },
            Flavour::ArduPilot => Profile {
                spool_up: Duration::from_millis(3000),
                takeoff_speed: 1.8,
                takeoff_ramp: Duration::ZERO,
                default_takeoff_alt: 0.0,
                takeoff_done_within: 0.1,
                land_speed: 0.5,
                land_disarm_delay: Duration::from_secs(3),
                preflight_disarm: Duration::from_secs(10),
                rtl_min_alt: 15.0,
                rtl_max_alt: 15.0,
                cruise_speed: 5.0,
                first_heartbeat: Duration::ZERO,
                // ArduPilot reports positions only once the EKF uses GPS.
                first_local_position: boot_delay,
            },
        }
    }
}

impl Vehicle {
    /// PARAM_REQUEST_LIST: every parameter, in index order.
    pub(super) fn param_request_list(&mut self) {
        for k in 0..self.params().len() {
            let m = self.param_value(k);
            self.outbox.push_back(m);
        }
    }

    /// PARAM_REQUEST_READ, by index or by name.
    pub(super) fn param_request_read(&mut self, r: &PARAM_REQUEST_READ_DATA) {
        let k = if r.param_index >= 0 {
            Some(r.param_index as usize).filter(|&k| k < self.params().len())
        } else {
            self.param_index(&r.param_id)
        };
        match k {
            Some(k) => {
                let m = self.param_value(k);
                self.outbox.push_back(m);
            }
            // Both autopilots stay silent for an unknown name.
            None => {
                tracing::debug!(sys = self.cfg.system_id, "unknown parameter requested")
            }
        }
    }

    /// PARAM_SET of a known parameter, answered with the value in force.
    pub(super) fn param_set(&mut self, ps: &PARAM_SET_DATA) {
        if let Some(k) = self.param_index(&ps.param_id) {
            if !ps.param_value.is_finite() {
                self.stats.non_finite += 1;
            } else {
                self.set_param(k, ps.param_value);
            }
            // The answer is the value now in force, whether or not it changed.
            let m = self.param_value(k);
            self.outbox.push_back(m);
        }
    }

    /// The parameters this simulator models, by their names on the real autopilot. Values
    /// are in the autopilot's units (ArduPilot cm/s and cm where it uses them).
    fn params(&self) -> &'static [(&'static str, MavParamType)] {
        use MavParamType::*;
        match self.cfg.flavour {
            Flavour::Px4 => &[
                ("COM_DISARM_LAND", MAV_PARAM_TYPE_REAL32),
                ("COM_DISARM_PRFLT", MAV_PARAM_TYPE_REAL32),
                ("COM_OF_LOSS_T", MAV_PARAM_TYPE_REAL32),
                ("MAV_SYS_ID", MAV_PARAM_TYPE_INT32),
                ("MIS_TAKEOFF_ALT", MAV_PARAM_TYPE_REAL32),
                ("MPC_LAND_SPEED", MAV_PARAM_TYPE_REAL32),
                ("MPC_TKO_SPEED", MAV_PARAM_TYPE_REAL32),
                ("MPC_XY_CRUISE", MAV_PARAM_TYPE_REAL32),
                ("RTL_RETURN_ALT", MAV_PARAM_TYPE_REAL32),
            ],
            Flavour::ArduPilot => &[
                ("DISARM_DELAY", MAV_PARAM_TYPE_INT16),
                ("GUID_TIMEOUT", MAV_PARAM_TYPE_REAL32),
                ("LAND_SPEED", MAV_PARAM_TYPE_INT16),
                ("RTL_ALT", MAV_PARAM_TYPE_INT32),
                ("SYSID_THISMAV", MAV_PARAM_TYPE_INT16),
                ("WPNAV_SPEED", MAV_PARAM_TYPE_REAL32),
                ("WPNAV_SPEED_UP", MAV_PARAM_TYPE_REAL32),
            ],
        }
    }

    fn param_index(&self, id: &mavlink::types::CharArray<16>) -> Option<usize> {
        let name = std::str::from_utf8(&id[..]).ok()?.trim_end_matches('\0');
        self.params().iter().position(|(n, _)| *n == name)
    }

    fn param_get(&self, name: &str) -> f32 {
        let p = &self.prof;
        let c = &self.cfg;
        let v = match name {
            "COM_DISARM_LAND" => p.land_disarm_delay.as_secs_f64(),
            "COM_DISARM_PRFLT" | "DISARM_DELAY" => p.preflight_disarm.as_secs_f64(),
            "COM_OF_LOSS_T" => c.offboard_loss_timeout.as_secs_f64(),
            "GUID_TIMEOUT" => c.guided_timeout.as_secs_f64(),
            "MAV_SYS_ID" | "SYSID_THISMAV" => f64::from(c.system_id),
            "MIS_TAKEOFF_ALT" => p.default_takeoff_alt,
            "MPC_LAND_SPEED" => p.land_speed,
            "LAND_SPEED" => p.land_speed * 100.0,
            "MPC_TKO_SPEED" => p.takeoff_speed,
            "WPNAV_SPEED_UP" => p.takeoff_speed * 100.0,
            "MPC_XY_CRUISE" => p.cruise_speed,
            "WPNAV_SPEED" => p.cruise_speed * 100.0,
            "RTL_RETURN_ALT" => p.rtl_max_alt,
            "RTL_ALT" => p.rtl_max_alt * 100.0,
            _ => 0.0,
        };
        v as f32
    }

    /// Sets parameter `k`; out-of-range values and read-only parameters (system ids) keep
    /// the value in force, as the autopilots do.
    fn set_param(&mut self, k: usize, value: f32) {
        let name = self.params()[k].0;
        let v = f64::from(value);
        let secs = |v: f64| Duration::try_from_secs_f64(v).ok().filter(|d| !d.is_zero());
        let p = &mut self.prof;
        let c = &mut self.cfg;
        let positive = v > 0.0;
        match name {
            "COM_DISARM_LAND" => p.land_disarm_delay = secs(v).unwrap_or(p.land_disarm_delay),
            "COM_DISARM_PRFLT" | "DISARM_DELAY" => {
                p.preflight_disarm = secs(v).unwrap_or(p.preflight_disarm)
            }
            "COM_OF_LOSS_T" => c.offboard_loss_timeout = secs(v).unwrap_or(c.offboard_loss_timeout),
            "GUID_TIMEOUT" => c.guided_timeout = secs(v).unwrap_or(c.guided_timeout),
            "MIS_TAKEOFF_ALT" if positive => p.default_takeoff_alt = v,
            "MPC_LAND_SPEED" if positive => p.land_speed = v,
            "LAND_SPEED" if positive => p.land_speed = v / 100.0,
            "MPC_TKO_SPEED" if positive => p.takeoff_speed = v,
            "WPNAV_SPEED_UP" if positive => p.takeoff_speed = v / 100.0,
            "MPC_XY_CRUISE" if positive => p.cruise_speed = v,
            "WPNAV_SPEED" if positive => p.cruise_speed = v / 100.0,
            "RTL_RETURN_ALT" if positive => p.rtl_max_alt = v,
            "RTL_ALT" if positive => {
                p.rtl_max_alt = v / 100.0;
                p.rtl_min_alt = v / 100.0;
            }
            _ => tracing::debug!(
                sys = self.cfg.system_id,
                name,
                value,
                "parameter not changed"
            ),
        }
    }

    fn param_value(&self, k: usize) -> MavMessage {
        let (name, ty) = self.params()[k];
        let v = self.param_get(name);
        // PX4 sends integers bytewise in the float; ArduPilot casts them.
        let param_value = match (self.cfg.flavour, ty) {
            (Flavour::Px4, MavParamType::MAV_PARAM_TYPE_INT32) => f32::from_bits(v as i32 as u32),
            _ => v,
        };
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value,
            param_count: self.params().len() as u16,
            param_index: k as u16,
            param_id: name.into(),
            param_type: ty,
        })
    }
}
