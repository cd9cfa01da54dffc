//! The autopilot's position-control parameters, recorded next to the experiments since the
//! fits are read against them.

use integration_tests::sitl_client::Client;
use mavlink::dialects::ardupilotmega::*;
use proto::autopilot::Flavour;
use std::fmt::Write as _;
use std::path::Path;

/// Reads one parameter (PARAM_REQUEST_READ), formatted; PX4 sends integers bit-cast into the
/// float.
fn read_param(c: &Client, name: &str) -> Option<String> {
    for _ in 0..3 {
        let mark = c.mark();
        c.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: c.target.system_id,
            target_component: 1,
            param_id: name.into(),
        }));
        let got = c.wait_for(mark, 1.0, |m| {
            matches!(m, MavMessage::PARAM_VALUE(p) if p.param_id.to_str().is_ok_and(|s| s == name))
        });
        if let Some(r) = got {
            let MavMessage::PARAM_VALUE(p) = r.msg else {
                unreachable!()
            };
            let int = matches!(
                p.param_type,
                MavParamType::MAV_PARAM_TYPE_INT32
                    | MavParamType::MAV_PARAM_TYPE_UINT32
                    | MavParamType::MAV_PARAM_TYPE_INT16
                    | MavParamType::MAV_PARAM_TYPE_UINT16
                    | MavParamType::MAV_PARAM_TYPE_INT8
                    | MavParamType::MAV_PARAM_TYPE_UINT8
            );
            return Some(if int && c.flavour() == Flavour::Px4 {
                (p.param_value.to_bits() as i32).to_string()
            } else {
                p.param_value.to_string()
            });
        }
    }
    None
}

/// PX4's multicopter position control, rate control, offboard loss and SIH's airframe.
const PX4_PARAMS: &[&str] = &[
    "MPC_ACC_HOR",
    "MPC_ACC_HOR_MAX",
    "MPC_JERK_AUTO",
    "MPC_JERK_MAX",
    "MPC_XY_P",
    "MPC_XY_VEL_P_ACC",
    "MPC_XY_VEL_I_ACC",
    "MPC_XY_VEL_D_ACC",
    "MPC_XY_VEL_MAX",
    "MPC_XY_CRUISE",
    "MPC_XY_ERR_MAX",
    "MPC_TILTMAX_AIR",
    "MPC_Z_P",
    "MPC_Z_VEL_P_ACC",
    "MPC_Z_VEL_I_ACC",
    "MPC_Z_VEL_D_ACC",
    "MPC_Z_VEL_MAX_UP",
    "MPC_Z_VEL_MAX_DN",
    "MPC_ACC_UP_MAX",
    "MPC_ACC_DOWN_MAX",
    "MPC_THR_HOVER",
    "MPC_POS_MODE",
    "MC_ROLL_P",
    "MC_ROLLRATE_P",
    "COM_OF_LOSS_T",
    "SIH_MASS",
    "SIH_KDV",
    "SIH_KDW",
];

/// ArduCopter's position control, waypoint navigation, attitude control and guided mode.
const ARDUPILOT_PARAMS: &[&str] = &[
    "PSC_POSXY_P",
    "PSC_VELXY_P",
    "PSC_VELXY_I",
    "PSC_VELXY_D",
    "PSC_VELXY_FLTE",
    "PSC_VELXY_FLTD",
    "PSC_JERK_XY",
    "PSC_POSZ_P",
    "PSC_VELZ_P",
    "PSC_ACCZ_P",
    "PSC_JERK_Z",
    "PSC_ANGLE_MAX",
    "WPNAV_ACCEL",
    "WPNAV_ACCEL_Z",
    "WPNAV_SPEED",
    "WPNAV_SPEED_UP",
    "WPNAV_SPEED_DN",
    "WPNAV_RADIUS",
    "ANGLE_MAX",
    "ATC_ACCEL_R_MAX",
    "ATC_ACCEL_P_MAX",
    "ATC_INPUT_TC",
    "ATC_ANG_RLL_P",
    "GUID_TIMEOUT",
    "GUID_OPTIONS",
    "WP_YAW_BEHAVIOR",
    "SCHED_LOOP_RATE",
    "SIM_WIND_SPD",
];

/// Reads the flavour's parameters and writes `<flavour>-params.csv` in `out` (an empty value
/// for those that got no answer).
pub fn record_params(c: &Client, flavour: Flavour, out: &Path) -> Result<(), String> {
    let names = match flavour {
        Flavour::Px4 => PX4_PARAMS,
        Flavour::ArduPilot => ARDUPILOT_PARAMS,
    };
    let mut params = String::from("name,value\n");
    for n in names {
        match read_param(c, n) {
            Some(v) => {
                eprintln!("param {n} = {v}");
                let _ = writeln!(params, "{n},{v}");
            }
            None => {
                eprintln!("param {n}: no answer");
                let _ = writeln!(params, "{n},");
            }
        }
    }
    std::fs::write(out.join(format!("{}-params.csv", flavour.name())), params)
        .map_err(|e| e.to_string())
}
