//! The autopilot's parameters under their PX4 names and in PX4's units
//! (degrees and degrees per second where PX4 uses them), for the outputs
//! PX4 tools read: the ULog parameter section and the MAVLink parameter
//! list. Parameters PX4 does not have carry the prefix `RCAC_` (the
//! adaptive laws) or `HIL_` (this project's own); every name fits PX4's
//! 16 characters.

use crate::params::{AdaptiveLaw, AutopilotParams};

/// A parameter's value, typed as PX4 types it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// `float` (MAV_PARAM_TYPE_REAL32).
    Float(f32),
    /// `int32_t` (MAV_PARAM_TYPE_INT32): switches and enumerations.
    Int(i32),
}

impl ParamValue {
    /// The value as a float (a MAVLink PARAM_VALUE carries every type in
    /// a float field; an `Int` is sent bytewise, see the MAVLink crate).
    pub fn as_f32(self) -> f32 {
        match self {
            ParamValue::Float(v) => v,
            ParamValue::Int(v) => v as f32,
        }
    }
}

/// One named parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    /// PX4's name (or `RCAC_…`, `HIL_…`), at most 16 characters.
    pub name: &'static str,
    /// Its value.
    pub value: ParamValue,
}

fn f(name: &'static str, v: f64) -> Param {
    Param {
        name,
        value: ParamValue::Float(v as f32),
    }
}

fn deg(name: &'static str, rad: f64) -> Param {
    f(name, rad.to_degrees())
}

fn flag(name: &'static str, on: bool) -> Param {
    Param {
        name,
        value: ParamValue::Int(i32::from(on)),
    }
}

fn law(out: &mut Vec<Param>, names: [&'static str; 6], l: &AdaptiveLaw) {
    out.push(flag(names[0], l.enabled));
    out.push(f(names[1], l.rcac.p0));
    out.push(f(names[2], l.rcac.ru));
    out.push(f(names[3], l.rcac.rz));
    out.push(f(names[4], l.rcac.lambda));
    out.push(f(names[5], l.regressor_lpf_hz));
}

/// Every parameter, in a fixed order (the MAVLink index is the position).
pub fn parameters(p: &AutopilotParams) -> Vec<Param> {
    let mut v = Vec::with_capacity(96);
    attitude_and_rates(p, &mut v);
    guidance_and_energy(p, &mut v);
    landing_and_adaptive(p, &mut v);
    v
}

fn attitude_and_rates(p: &AutopilotParams, v: &mut Vec<Param>) {
    let a = &p.attitude;
    let r = &p.rate;
    v.extend([
        f("FW_R_TC", a.roll_tc),
        f("FW_P_TC", a.pitch_tc),
        deg("FW_R_RMAX", a.roll_rate_max),
        deg("FW_P_RMAX_POS", a.pitch_rate_max_pos),
        deg("FW_P_RMAX_NEG", a.pitch_rate_max_neg),
        deg("FW_Y_RMAX", a.yaw_rate_max),
        deg("FW_R_LIM", a.roll_limit),
        deg("FW_P_LIM_MIN", a.pitch_limit_min),
        deg("FW_P_LIM_MAX", a.pitch_limit_max),
    ]);
    for (axis, g) in [
        (["FW_RR_FF", "FW_RR_P", "FW_RR_I", "FW_RR_IMAX"], r.roll),
        (["FW_PR_FF", "FW_PR_P", "FW_PR_I", "FW_PR_IMAX"], r.pitch),
        (["FW_YR_FF", "FW_YR_P", "FW_YR_I", "FW_YR_IMAX"], r.yaw),
    ] {
        v.extend([
            f(axis[0], g.ff),
            f(axis[1], g.p),
            f(axis[2], g.i),
            f(axis[3], g.imax),
        ]);
    }
    v.extend([
        f("FW_AIRSPD_MIN", r.airspeed_min),
        f("FW_AIRSPD_TRIM", r.airspeed_trim),
        f("FW_AIRSPD_MAX", r.airspeed_max),
        flag("FW_ARSP_SCALE_EN", r.airspeed_scaling),
        f("TRIM_ROLL", r.trim_roll),
        f("TRIM_PITCH", r.trim_pitch),
        f("TRIM_YAW", r.trim_yaw),
    ]);
}

fn guidance_and_energy(p: &AutopilotParams, v: &mut Vec<Param>) {
    let t = &p.tecs;
    v.extend([
        // The guidance is PX4 v1.13's L1 (the paper's). PX4 1.14 replaced
        // it by NPFG and renamed its parameters in its own translation
        // table: FW_L1_PERIOD → NPFG_PERIOD, FW_L1_R_SLEW_MAX →
        // FW_PN_R_SLEW_MAX; FW_L1_DAMPING has no translation there and
        // takes NPFG's damping ratio, NPFG_DAMPING, the same quantity.
        f("NPFG_PERIOD", p.l1.period),
        f("NPFG_DAMPING", p.l1.damping),
        deg("FW_PN_R_SLEW_MAX", p.l1.roll_slew_max),
        f("NAV_ACC_RAD", p.l1.acceptance_radius),
        f("FW_T_CLMB_MAX", t.climb_max),
        f("FW_T_SINK_MIN", t.sink_min),
        f("FW_T_SINK_MAX", t.sink_max),
        f("FW_T_ALT_TC", t.alt_tc),
        f("FW_T_TAS_TC", t.tas_tc),
        f("FW_T_HRATE_FF", t.hrate_ff),
        f("FW_T_THR_DAMP", t.thr_damp),
        f("FW_T_I_GAIN_THR", t.i_gain_thr),
        f("FW_T_I_GAIN_PIT", t.i_gain_pit),
        f("FW_T_PTCH_DAMP", t.ptch_damp),
        f("FW_T_VERT_ACC", t.vert_acc),
        f("FW_T_SPD_OMEGA", t.spd_omega),
        f("FW_T_RLL2THR", t.rll2thr),
        f("FW_T_SPDWEIGHT", t.spdweight),
        f("FW_T_STE_R_TC", t.ste_rate_tc),
        f("FW_THR_CRUISE", t.thr_cruise),
        f("FW_THR_MIN", t.thr_min),
        f("FW_THR_MAX", t.thr_max),
        deg("FW_PSP_OFF", t.pitch_offset),
    ]);
}

fn landing_and_adaptive(p: &AutopilotParams, v: &mut Vec<Param>) {
    let l = &p.landing;
    v.extend([
        deg("FW_LND_ANG", l.glide_angle),
        f("FW_LND_FLALT", l.flare_alt),
        deg("FW_TKO_PITCH_MIN", l.takeoff_pitch),
        f("FW_LND_FL_TIME", l.flare_time),
        f("FW_LND_FL_SINK", l.flare_sink),
        deg("FW_LND_FL_PMIN", l.flare_pitch_min),
        deg("FW_LND_FL_PMAX", l.flare_pitch_max),
        f("FW_THRTC_SC", l.alt_tc_scale),
        f("HIL_LND_FL_SPDW", l.flare_speed_weight),
        f("HIL_LND_APP_SPDW", l.approach_speed_weight),
        f("HIL_LND_PTCH_DMP", l.pitch_damp),
        f("FW_T_SINK_R_SP", l.sink_rate_target),
        f("HIL_LND_AIRSPD", l.approach_airspeed),
        deg("HIL_LND_R_LIM", l.roll_limit_ground),
        f("HIL_ALPHA_D", p.alpha_d),
        flag("RCAC_EN", p.adaptive.enabled),
    ]);
    let d = &p.adaptive;
    for (prefix, l) in [
        ("RCAC_PA", &d.pitch_angle),
        ("RCAC_RA", &d.roll_angle),
        ("RCAC_RR", &d.roll_rate),
        ("RCAC_PR", &d.pitch_rate),
        ("RCAC_YR", &d.yaw_rate),
    ] {
        law(v, law_names(prefix), l);
    }
}

/// `RCAC_xx_EN`, `_P0`, `_RU`, `_RZ`, `_LAMBDA`, `_LPF` of one law.
fn law_names(prefix: &str) -> [&'static str; 6] {
    const NAMES: [(&str, [&str; 6]); 5] = [
        (
            "RCAC_PA",
            [
                "RCAC_PA_EN",
                "RCAC_PA_P0",
                "RCAC_PA_RU",
                "RCAC_PA_RZ",
                "RCAC_PA_LAMBDA",
                "RCAC_PA_LPF",
            ],
        ),
        (
            "RCAC_RA",
            [
                "RCAC_RA_EN",
                "RCAC_RA_P0",
                "RCAC_RA_RU",
                "RCAC_RA_RZ",
                "RCAC_RA_LAMBDA",
                "RCAC_RA_LPF",
            ],
        ),
        (
            "RCAC_RR",
            [
                "RCAC_RR_EN",
                "RCAC_RR_P0",
                "RCAC_RR_RU",
                "RCAC_RR_RZ",
                "RCAC_RR_LAMBDA",
                "RCAC_RR_LPF",
            ],
        ),
        (
            "RCAC_PR",
            [
                "RCAC_PR_EN",
                "RCAC_PR_P0",
                "RCAC_PR_RU",
                "RCAC_PR_RZ",
                "RCAC_PR_LAMBDA",
                "RCAC_PR_LPF",
            ],
        ),
        (
            "RCAC_YR",
            [
                "RCAC_YR_EN",
                "RCAC_YR_P0",
                "RCAC_YR_RU",
                "RCAC_YR_RZ",
                "RCAC_YR_LAMBDA",
                "RCAC_YR_LPF",
            ],
        ),
    ];
    NAMES
        .iter()
        .find(|(p, _)| *p == prefix)
        .map_or(NAMES[0].1, |(_, n)| *n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_px4_sized_and_values_in_px4_units() {
        let p = AutopilotParams::default();
        let v = parameters(&p);
        let mut names: Vec<&str> = v.iter().map(|x| x.name).collect();
        assert!(
            names.iter().all(|n| !n.is_empty() && n.len() <= 16),
            "{names:?}"
        );
        let n = names.len();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), n, "duplicate name");
        let get = |name: &str| v.iter().find(|x| x.name == name).map(|x| x.value);
        assert_eq!(
            get("FW_R_LIM"),
            Some(ParamValue::Float(p.attitude.roll_limit.to_degrees() as f32))
        );
        assert_eq!(
            get("FW_RR_P"),
            Some(ParamValue::Float(p.rate.roll.p as f32))
        );
        assert!(matches!(get("RCAC_EN"), Some(ParamValue::Int(0 | 1))));
    }
}
