//! Autopilot parameters: one serde struct, TOML-loadable, validated on load.
//!
//! Field docs carry the PX4 parameter name. Defaults are PX4's where the
//! airframe does not demand otherwise; values tuned for the Aerosonde say so.
//! Angles are in radians, rates in rad/s, speeds in m/s, times in seconds.

use serde::{Deserialize, Serialize};

use crate::error::ControllerError;
use crate::rcac::{FilterTaps, RcacConfig};

pub(crate) fn check_finite(field: &str, v: f64) -> Result<(), ControllerError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ControllerError::InvalidParam {
            field: field.to_string(),
            value: v,
            reason: "must be finite",
        })
    }
}

pub(crate) fn check_positive(field: &str, v: f64) -> Result<(), ControllerError> {
    check_finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ControllerError::InvalidParam {
            field: field.to_string(),
            value: v,
            reason: "must be > 0",
        })
    }
}

pub(crate) fn check_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ControllerError> {
    check_finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ControllerError::OutOfRange {
            field: field.to_string(),
            value: v,
            lo,
            hi,
        })
    }
}

/// Attitude P loops and body-rate limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AttitudeParams {
    /// FW_R_TC: roll time constant (0.1 < τ < 3 s); k_φ = 1/τ.
    pub roll_tc: f64,
    /// FW_P_TC: pitch time constant (0.1 < τ < 3 s); k_θ = 1/τ.
    pub pitch_tc: f64,
    /// FW_R_RMAX: roll-rate setpoint limit (rad/s). PX4 70 °/s.
    pub roll_rate_max: f64,
    /// FW_P_RMAX_POS: nose-up pitch-rate limit (rad/s). PX4 60 °/s.
    pub pitch_rate_max_pos: f64,
    /// FW_P_RMAX_NEG: nose-down pitch-rate limit (rad/s). PX4 60 °/s.
    pub pitch_rate_max_neg: f64,
    /// FW_Y_RMAX: yaw-rate setpoint limit (rad/s). PX4 50 °/s.
    pub yaw_rate_max: f64,
    /// FW_R_LIM: bank-angle setpoint limit (rad). PX4 50°.
    pub roll_limit: f64,
    /// FW_P_LIM_MIN: minimum pitch setpoint (rad). PX4 −45°.
    pub pitch_limit_min: f64,
    /// FW_P_LIM_MAX: maximum pitch setpoint (rad). PX4 45°.
    pub pitch_limit_max: f64,
    /// Airspeed of the coordinated-turn law Ψ̇ = g·tanΦ·cosΘ/V: `true`
    /// (the paper's V_T, default) or `indicated` (PX4's code). With air
    /// denser than standard, IAS > TAS and the PX4 form commands a yaw rate
    /// below the actual turn rate (1.7 % for the Aerosonde's ρ = 1.2682).
    pub turn_airspeed: TurnAirspeed,
}

/// Which airspeed the coordinated-turn law divides by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TurnAirspeed {
    /// True airspeed (the paper).
    #[default]
    True,
    /// Indicated airspeed (PX4 `ecl_yaw_controller`).
    Indicated,
}

impl Default for AttitudeParams {
    fn default() -> Self {
        Self {
            roll_tc: 0.4,
            pitch_tc: 0.4,
            roll_rate_max: 70f64.to_radians(),
            pitch_rate_max_pos: 60f64.to_radians(),
            pitch_rate_max_neg: 60f64.to_radians(),
            yaw_rate_max: 50f64.to_radians(),
            roll_limit: 50f64.to_radians(),
            pitch_limit_min: (-45f64).to_radians(),
            pitch_limit_max: 45f64.to_radians(),
            turn_airspeed: TurnAirspeed::True,
        }
    }
}

/// Feed-forward + PI gains of one rate axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisGains {
    /// FW_xR_FF: feed-forward gain (normalised command per rad/s).
    pub ff: f64,
    /// FW_xR_P: proportional gain.
    pub p: f64,
    /// FW_xR_I: integral gain.
    pub i: f64,
    /// FW_xR_IMAX: integrator limit (normalised command).
    pub imax: f64,
}

/// Body-rate loops: gains, airspeed scaling, trims.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RateParams {
    /// FW_RR_FF / FW_RR_P / FW_RR_I / FW_RR_IMAX.
    pub roll: AxisGains,
    /// FW_PR_FF / FW_PR_P / FW_PR_I / FW_PR_IMAX.
    pub pitch: AxisGains,
    /// FW_YR_FF / FW_YR_P / FW_YR_I / FW_YR_IMAX.
    pub yaw: AxisGains,
    /// FW_AIRSPD_MIN (m/s).
    pub airspeed_min: f64,
    /// FW_AIRSPD_TRIM (m/s): the scaler's reference speed.
    pub airspeed_trim: f64,
    /// FW_AIRSPD_MAX (m/s).
    pub airspeed_max: f64,
    /// FW_ARSP_SCALE_EN: airspeed scaling on (s for FF, s² for P and I).
    pub airspeed_scaling: bool,
    /// TRIM_ROLL (normalised).
    pub trim_roll: f64,
    /// TRIM_PITCH (normalised).
    pub trim_pitch: f64,
    /// TRIM_YAW (normalised).
    pub trim_yaw: f64,
}

impl Default for RateParams {
    /// Tuned for the Aerosonde at 22 m/s (see README, "Nominal tuning"),
    /// starting from the PX4 module defaults.
    fn default() -> Self {
        Self {
            roll: AxisGains {
                ff: 0.4,
                p: 0.08,
                i: 0.1,
                imax: 0.2,
            },
            pitch: AxisGains {
                ff: 1.0,
                p: 0.3,
                i: 0.3,
                imax: 0.4,
            },
            yaw: AxisGains {
                ff: 0.3,
                p: 0.3,
                i: 0.1,
                imax: 0.2,
            },
            airspeed_min: 15.0,
            airspeed_trim: 22.0,
            airspeed_max: 30.0,
            airspeed_scaling: true,
            trim_roll: 0.0,
            trim_pitch: 0.33,
            trim_yaw: 0.0,
        }
    }
}

/// L1 lateral guidance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct L1Params {
    /// FW_L1_PERIOD (s; logged as PX4 1.14's NPFG_PERIOD). PX4 20 s, SITL 12 s.
    pub period: f64,
    /// FW_L1_DAMPING (logged as NPFG_DAMPING). PX4 0.75.
    pub damping: f64,
    /// FW_L1_R_SLEW_MAX (rad/s; logged as FW_PN_R_SLEW_MAX): roll-setpoint slew limit. PX4 90 °/s.
    pub roll_slew_max: f64,
    /// NAV_ACC_RAD (m): waypoint acceptance radius. PX4 10 m, SITL 15 m.
    pub acceptance_radius: f64,
}

impl Default for L1Params {
    fn default() -> Self {
        Self {
            period: 12.0,
            damping: 0.75,
            roll_slew_max: 90f64.to_radians(),
            acceptance_radius: 15.0,
        }
    }
}

/// Total energy control system (longitudinal).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TecsParams {
    /// FW_T_CLMB_MAX (m/s).
    pub climb_max: f64,
    /// FW_T_SINK_MIN (m/s).
    pub sink_min: f64,
    /// FW_T_SINK_MAX (m/s).
    pub sink_max: f64,
    /// FW_T_ALT_TC (s).
    pub alt_tc: f64,
    /// FW_T_TAS_TC (s).
    pub tas_tc: f64,
    /// FW_T_HRATE_FF.
    pub hrate_ff: f64,
    /// FW_T_THR_DAMP.
    pub thr_damp: f64,
    /// FW_T_I_GAIN_THR.
    pub i_gain_thr: f64,
    /// FW_T_I_GAIN_PIT.
    pub i_gain_pit: f64,
    /// FW_T_PTCH_DAMP.
    pub ptch_damp: f64,
    /// FW_T_VERT_ACC (m/s²).
    pub vert_acc: f64,
    /// FW_T_SPD_OMEGA (rad/s).
    pub spd_omega: f64,
    /// FW_T_RLL2THR.
    pub rll2thr: f64,
    /// FW_T_SPDWEIGHT (0..2).
    pub spdweight: f64,
    /// FW_T_STE_R_TC (s).
    pub ste_rate_tc: f64,
    /// FW_THR_CRUISE (0..1): tuned for the Aerosonde with C_Dp = 0.043.
    pub thr_cruise: f64,
    /// FW_THR_MIN (0..1).
    pub thr_min: f64,
    /// FW_THR_MAX (0..1).
    pub thr_max: f64,
    /// FW_PSP_OFF (rad): pitch setpoint offset.
    pub pitch_offset: f64,
}

impl Default for TecsParams {
    fn default() -> Self {
        Self {
            climb_max: 5.0,
            sink_min: 2.0,
            sink_max: 5.0,
            alt_tc: 5.0,
            tas_tc: 5.0,
            hrate_ff: 0.3,
            thr_damp: 0.1,
            i_gain_thr: 0.3,
            i_gain_pit: 0.1,
            ptch_damp: 0.1,
            vert_acc: 7.0,
            spd_omega: 2.0,
            rll2thr: 15.0,
            spdweight: 1.0,
            ste_rate_tc: 0.4,
            thr_cruise: 0.55,
            thr_min: 0.0,
            thr_max: 1.0,
            pitch_offset: 0.0,
        }
    }
}

/// Take-off and landing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LandingParams {
    /// FW_LND_ANG (rad): glide-slope angle. PX4 5°.
    pub glide_angle: f64,
    /// FW_LND_FLALT (m): lowest flare altitude. PX4 3 m. The flare starts
    /// at max(FW_LND_FL_TIME × sink rate, FW_LND_FLALT).
    pub flare_alt: f64,
    /// FW_LND_FL_TIME (s): time over which the flare ramps its height-rate
    /// setpoint, pitch limits and throttle limit in. PX4 1 s.
    pub flare_time: f64,
    /// FW_LND_FL_SINK (m/s): the flare's final sink-rate setpoint. PX4 0.25.
    pub flare_sink: f64,
    /// FW_LND_FL_PMIN (rad): pitch-setpoint minimum in the flare. PX4
    /// 2.5°; here 0°: on the 22 m/s approach an updraft in the flare made
    /// the aircraft balloon metres up at 2.5° and stall from there (322 of
    /// 340 moderate-turbulence landings completed; 327 at 0°).
    pub flare_pitch_min: f64,
    /// FW_LND_FL_PMAX (rad): pitch-setpoint maximum in the flare. PX4 15°.
    pub flare_pitch_max: f64,
    /// FW_THRTC_SC: factor on FW_T_ALT_TC on the landing approach (tighter
    /// glide-slope tracking). PX4 1 (range 0.2–1).
    pub alt_tc_scale: f64,
    /// FW_T_SPDWEIGHT in the flare (no PX4 parameter): 0 gives pitch the
    /// height rate alone while the throttle is brought to idle.
    pub flare_speed_weight: f64,
    /// FW_T_SPDWEIGHT on the final approach (no PX4 parameter; PX4 flies
    /// its FW_T_SPDWEIGHT until the flare). 0: pitch holds the glide slope
    /// alone and the throttle the airspeed, so a gust that takes airspeed
    /// away near the ground is not answered by pitching down (in moderate
    /// turbulence, 86 of 108 landings completed with 1, 105 with 0).
    pub approach_speed_weight: f64,
    /// FW_T_PTCH_DAMP on the final approach and in the flare (no PX4
    /// parameter; PX4 flies its FW_T_PTCH_DAMP throughout): the pitch
    /// setpoint's response to a height-rate error, which near the ground
    /// must hold a vertical gust off.
    pub pitch_damp: f64,
    /// FW_T_SINK_R_SP (m/s): the approach's sink-rate limit is the glide
    /// slope's sink or this, whichever is more (PX4 2 m/s).
    pub sink_rate_target: f64,
    /// Approach airspeed (m/s) = FW_LND_AIRSPD_SC × FW_AIRSPD_MIN. 22 m/s
    /// (FW_LND_AIRSPD_SC ≈ 1.47 over 15 m/s, above PX4's default 1.3 as
    /// pilots add a gust margin): at 19 m/s a gust that took 4 m/s away
    /// in the flare left the Aerosonde's elevator at its stop without
    /// the pitch-up (135 of 144 moderate-turbulence landings completed;
    /// 144 of 144 at 22 m/s).
    pub approach_airspeed: f64,
    /// Roll limit near the ground (rad). PX4 15°.
    pub roll_limit_ground: f64,
    /// FW_TKO_PITCH_MIN (rad): climb-out pitch during the catapult leg.
    pub takeoff_pitch: f64,
}

impl Default for LandingParams {
    fn default() -> Self {
        Self {
            glide_angle: 5f64.to_radians(),
            flare_alt: 3.0,
            flare_time: 1.0,
            flare_sink: 0.25,
            flare_pitch_min: 0.0,
            flare_pitch_max: 15f64.to_radians(),
            alt_tc_scale: 1.0,
            flare_speed_weight: 0.0,
            approach_speed_weight: 0.0,
            pitch_damp: 1.0,
            sink_rate_target: 2.0,
            approach_airspeed: 22.0,
            roll_limit_ground: 15f64.to_radians(),
            takeoff_pitch: 10f64.to_radians(),
        }
    }
}

/// Mapping of the normalised axis commands to surface deflections.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AllocationParams {
    /// Aileron deflection (rad) for a roll command of 1.
    pub aileron_max: f64,
    /// Elevator deflection (rad) for a pitch command of 1.
    pub elevator_max: f64,
    /// Rudder deflection (rad) for a yaw command of 1.
    pub rudder_max: f64,
}

impl Default for AllocationParams {
    fn default() -> Self {
        let d = 30f64.to_radians();
        Self {
            aileron_max: d,
            elevator_max: d,
            rudder_max: d,
        }
    }
}

/// How α_d is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DegradationForm {
    /// The paper: all 11 fixed gains are multiplied by α_d.
    #[default]
    Gains,
    /// The RCAC branches' `alpha_PID`: the fixed-gain loop outputs are
    /// multiplied by α_d (differs only when the integrator clamp binds).
    Output,
}

/// One adaptive law: on/off and its RCAC hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptiveLaw {
    /// Whether the law runs (when adaptation is on at all).
    pub enabled: bool,
    /// Corner frequency (Hz, 0..100; 0 = off) of a first-order low-pass
    /// on the error entry of the regressor φ. z stays the raw error; u = φθ is then
    /// free of the sensor noise above the corner. Its phase cost at f is
    /// atan(f/f_c).
    pub regressor_lpf_hz: f64,
    /// RCAC hyperparameters.
    pub rcac: RcacConfig,
}

impl Default for AdaptiveLaw {
    fn default() -> Self {
        Self {
            enabled: true,
            regressor_lpf_hz: 0.0,
            rcac: RcacConfig::default(),
        }
    }
}

/// The adaptive augmentation: u_Θ, u_Φ and u_ω (p, q, r).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdaptiveParams {
    /// Master switch: false flies the nominal (fixed-gain) autopilot.
    pub enabled: bool,
    /// u_Θ: P law on the elevation error, added to Θ̇_s.
    pub pitch_angle: AdaptiveLaw,
    /// u_Φ: P law on the bank error, added to Φ̇_s.
    pub roll_angle: AdaptiveLaw,
    /// u_ω,p: PI law on the roll-rate error, added to the roll-rate output.
    pub roll_rate: AdaptiveLaw,
    /// u_ω,q: PI law on the pitch-rate error.
    pub pitch_rate: AdaptiveLaw,
    /// u_ω,r: PI law on the yaw-rate error.
    pub yaw_rate: AdaptiveLaw,
    /// Whether the PI-law integrator γ is airspeed-scaled by s² (as PX4's).
    pub gamma_scaled: bool,
    /// Adapt in stabilized mode too (the paper's flights did not say).
    pub adapt_in_stabilized: bool,
}

/// Markov parameters H_1 … H_32 of the roll-rate loop that u_ω,p sees:
/// from a one-step normalised roll command to z = p_s − p at 250 Hz,
/// through the servos (2 ms delay, 20 ms lag, 600 °/s) and the sensors,
/// at 22 m/s. Measured with
/// `cargo run --release -p gateway --example loop_markov_parameters`.
pub const ROLL_RATE_MARKOV: [f64; 32] = [
    -0.0026, -0.0334, -0.0627, -0.0840, -0.0989, -0.1089, -0.1150, -0.1181, -0.1189, -0.1179,
    -0.1156, -0.1124, -0.1085, -0.1042, -0.0996, -0.0948, -0.0900, -0.0852, -0.0806, -0.0760,
    -0.0717, -0.0675, -0.0635, -0.0597, -0.0562, -0.0528, -0.0497, -0.0467, -0.0440, -0.0414,
    -0.0390, -0.0368,
];

/// The pitch-rate loop's Markov parameters (as [`ROLL_RATE_MARKOV`]).
pub const PITCH_RATE_MARKOV: [f64; 32] = [
    -0.0007, -0.0095, -0.0183, -0.0252, -0.0306, -0.0348, -0.0380, -0.0403, -0.0419, -0.0430,
    -0.0435, -0.0438, -0.0437, -0.0433, -0.0427, -0.0420, -0.0411, -0.0401, -0.0390, -0.0378,
    -0.0365, -0.0353, -0.0339, -0.0326, -0.0312, -0.0298, -0.0284, -0.0269, -0.0255, -0.0241,
    -0.0227, -0.0213,
];

/// The yaw-rate loop's Markov parameters (as [`ROLL_RATE_MARKOV`]).
pub const YAW_RATE_MARKOV: [f64; 32] = [
    -0.0005, -0.0066, -0.0128, -0.0179, -0.0220, -0.0253, -0.0280, -0.0301, -0.0318, -0.0332,
    -0.0343, -0.0351, -0.0357, -0.0362, -0.0366, -0.0368, -0.0370, -0.0371, -0.0371, -0.0371,
    -0.0370, -0.0369, -0.0367, -0.0366, -0.0364, -0.0362, -0.0359, -0.0357, -0.0354, -0.0352,
    -0.0349, -0.0346,
];

impl Default for AdaptiveParams {
    /// u_Θ, u_Φ: the paper's SITL hyperparameters (P0 = 1, R_u = 0.001,
    /// σ = −0.1, R_z = 1) with λ = 0.9997 (the paper states no λ) and the
    /// regressor's error entry low-passed at 1 Hz.
    /// u_ω (p, q, r): this project's choice, documented in the README
    /// ("RCAC hyperparameters"): G_f = the loop's 32 measured Markov
    /// parameters, P0 = 1.5, R_u = 0.01, λ = 0.9998, |θ_i| ≤ 1.5, |u| ≤ 1, regressor
    /// error low-passed at 10 Hz. All laws carry a covariance wind-up guard.
    fn default() -> Self {
        const ANGLE_LAMBDA: f64 = 0.9997;
        const RATE_LAMBDA: f64 = 0.9998;
        const RATE_P0: f64 = 1.5;
        let angle = AdaptiveLaw {
            enabled: true,
            regressor_lpf_hz: 1.0,
            rcac: RcacConfig {
                lambda: ANGLE_LAMBDA,
                trace_p_max: 10.0,
                ..RcacConfig::default()
            },
        };
        let rate = |markov: &[f64; 32]| AdaptiveLaw {
            enabled: true,
            regressor_lpf_hz: 10.0,
            rcac: RcacConfig {
                p0: RATE_P0,
                ru: 0.01,
                sigma: markov[0],
                filter: FilterTaps::new(markov).unwrap_or_default(),
                lambda: RATE_LAMBDA,
                theta_max: 1.5,
                u_max: 1.0,
                trace_p_max: 40.0 * RATE_P0,
                ..RcacConfig::default()
            },
        };
        Self {
            enabled: false,
            pitch_angle: angle,
            roll_angle: angle,
            roll_rate: rate(&ROLL_RATE_MARKOV),
            pitch_rate: rate(&PITCH_RATE_MARKOV),
            yaw_rate: rate(&YAW_RATE_MARKOV),
            gamma_scaled: false,
            adapt_in_stabilized: true,
        }
    }
}

/// Failsafe behaviour (used by the gateway on sensor loss).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FailsafeParams {
    /// Throttle (0..1) held in failsafe.
    pub throttle: f64,
    /// Pitch setpoint (rad) held in failsafe.
    pub pitch: f64,
}

impl Default for FailsafeParams {
    fn default() -> Self {
        Self {
            throttle: 0.5,
            pitch: 3f64.to_radians(),
        }
    }
}

/// Lays `user` over `base`: tables merge key by key, any other value
/// replaces the base's.
fn overlay(base: &mut toml::Table, user: toml::Table) {
    for (k, v) in user {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(u)) => overlay(b, u),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Every parameter of the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AutopilotParams {
    /// Attitude loops.
    pub attitude: AttitudeParams,
    /// Rate loops.
    pub rate: RateParams,
    /// L1 guidance.
    pub l1: L1Params,
    /// TECS.
    pub tecs: TecsParams,
    /// Take-off and landing.
    pub landing: LandingParams,
    /// Control allocation.
    pub allocation: AllocationParams,
    /// Adaptive augmentation.
    pub adaptive: AdaptiveParams,
    /// Failsafe.
    pub failsafe: FailsafeParams,
    /// Degradation factor α_d ∈ [0, 1] (1 = nominal, 0 = cold start).
    pub alpha_d: f64,
    /// How α_d is applied.
    pub degradation_form: DegradationForm,
}

impl Default for AutopilotParams {
    fn default() -> Self {
        Self {
            attitude: AttitudeParams::default(),
            rate: RateParams::default(),
            l1: L1Params::default(),
            tecs: TecsParams::default(),
            landing: LandingParams::default(),
            allocation: AllocationParams::default(),
            adaptive: AdaptiveParams::default(),
            failsafe: FailsafeParams::default(),
            alpha_d: 1.0,
            degradation_form: DegradationForm::Gains,
        }
    }
}

impl AutopilotParams {
    /// Parses and validates a TOML document; missing fields take defaults.
    ///
    /// The document is laid over the defaults table by table, so a partial
    /// table (`[rate.roll]` with only `ff`) keeps the defaults of its other
    /// fields. Unknown fields are still rejected.
    pub fn from_toml_str(s: &str) -> Result<Self, ControllerError> {
        let terr = |e: &dyn std::fmt::Display| ControllerError::Toml(e.to_string());
        let user: toml::Table = toml::from_str(s).map_err(|e| terr(&e))?;
        let mut merged = toml::Table::try_from(Self::default()).map_err(|e| terr(&e))?;
        overlay(&mut merged, user);
        let p: Self = match toml::Value::Table(merged).try_into() {
            Ok(p) => p,
            // Prefer the error of the document itself (it carries the line).
            Err(e) => {
                return Err(toml::from_str::<Self>(s)
                    .err()
                    .map_or(terr(&e), |e| terr(&e)));
            }
        };
        p.validate()?;
        Ok(p)
    }

    /// The parameters as a TOML document.
    pub fn to_toml_string(&self) -> Result<String, ControllerError> {
        toml::to_string_pretty(self).map_err(|e| ControllerError::Toml(e.to_string()))
    }

    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), ControllerError> {
        let a = &self.attitude;
        let tc = |f: &str, v: f64| -> Result<(), ControllerError> {
            check_finite(f, v)?;
            if v > 0.1 && v < 3.0 {
                Ok(())
            } else {
                Err(ControllerError::InvalidParam {
                    field: f.into(),
                    value: v,
                    reason: "time constant must be in (0.1, 3) s",
                })
            }
        };
        tc("attitude.roll_tc", a.roll_tc)?;
        tc("attitude.pitch_tc", a.pitch_tc)?;
        check_positive("attitude.roll_rate_max", a.roll_rate_max)?;
        check_positive("attitude.pitch_rate_max_pos", a.pitch_rate_max_pos)?;
        check_positive("attitude.pitch_rate_max_neg", a.pitch_rate_max_neg)?;
        check_positive("attitude.yaw_rate_max", a.yaw_rate_max)?;
        check_range("attitude.roll_limit", a.roll_limit, 0.01, 1.5)?;
        check_range("attitude.pitch_limit_min", a.pitch_limit_min, -1.5, 0.0)?;
        check_range("attitude.pitch_limit_max", a.pitch_limit_max, 0.0, 1.5)?;

        let r = &self.rate;
        for (name, g) in [("roll", r.roll), ("pitch", r.pitch), ("yaw", r.yaw)] {
            check_range(&format!("rate.{name}.ff"), g.ff, 0.0, 10.0)?;
            check_range(&format!("rate.{name}.p"), g.p, 0.0, 10.0)?;
            check_range(&format!("rate.{name}.i"), g.i, 0.0, 10.0)?;
            check_range(&format!("rate.{name}.imax"), g.imax, 0.0, 1.0)?;
        }
        check_positive("rate.airspeed_min", r.airspeed_min)?;
        check_range(
            "rate.airspeed_trim",
            r.airspeed_trim,
            r.airspeed_min,
            r.airspeed_max,
        )?;
        check_range("rate.airspeed_max", r.airspeed_max, r.airspeed_min, 200.0)?;
        check_range("rate.trim_roll", r.trim_roll, -0.5, 0.5)?;
        check_range("rate.trim_pitch", r.trim_pitch, -0.9, 0.9)?;
        check_range("rate.trim_yaw", r.trim_yaw, -0.5, 0.5)?;

        let l = &self.l1;
        check_range("l1.period", l.period, 1.0, 100.0)?;
        check_range("l1.damping", l.damping, 0.1, 2.0)?;
        check_positive("l1.roll_slew_max", l.roll_slew_max)?;
        check_positive("l1.acceptance_radius", l.acceptance_radius)?;

        let t = &self.tecs;
        check_positive("tecs.climb_max", t.climb_max)?;
        check_positive("tecs.sink_min", t.sink_min)?;
        check_positive("tecs.sink_max", t.sink_max)?;
        check_positive("tecs.alt_tc", t.alt_tc)?;
        check_positive("tecs.tas_tc", t.tas_tc)?;
        check_range("tecs.hrate_ff", t.hrate_ff, 0.0, 1.0)?;
        check_range("tecs.thr_damp", t.thr_damp, 0.0, 10.0)?;
        check_range("tecs.i_gain_thr", t.i_gain_thr, 0.0, 10.0)?;
        check_range("tecs.i_gain_pit", t.i_gain_pit, 0.0, 10.0)?;
        check_range("tecs.ptch_damp", t.ptch_damp, 0.0, 10.0)?;
        check_positive("tecs.vert_acc", t.vert_acc)?;
        check_positive("tecs.spd_omega", t.spd_omega)?;
        check_range("tecs.rll2thr", t.rll2thr, 0.0, 100.0)?;
        check_range("tecs.spdweight", t.spdweight, 0.0, 2.0)?;
        check_positive("tecs.ste_rate_tc", t.ste_rate_tc)?;
        check_range("tecs.thr_min", t.thr_min, 0.0, 1.0)?;
        check_range("tecs.thr_max", t.thr_max, t.thr_min, 1.0)?;
        check_range("tecs.thr_cruise", t.thr_cruise, t.thr_min, t.thr_max)?;
        check_range("tecs.pitch_offset", t.pitch_offset, -0.5, 0.5)?;

        self.validate_landing()?;

        let al = &self.allocation;
        check_range("allocation.aileron_max", al.aileron_max, 0.01, 1.0)?;
        check_range("allocation.elevator_max", al.elevator_max, 0.01, 1.0)?;
        check_range("allocation.rudder_max", al.rudder_max, 0.01, 1.0)?;

        let ad = &self.adaptive;
        for (name, law) in [
            ("pitch_angle", &ad.pitch_angle),
            ("roll_angle", &ad.roll_angle),
            ("roll_rate", &ad.roll_rate),
            ("pitch_rate", &ad.pitch_rate),
            ("yaw_rate", &ad.yaw_rate),
        ] {
            law.rcac.validate(&format!("adaptive.{name}.rcac"))?;
            check_range(
                &format!("adaptive.{name}.regressor_lpf_hz"),
                law.regressor_lpf_hz,
                0.0,
                100.0,
            )?;
        }

        check_range("failsafe.throttle", self.failsafe.throttle, 0.0, 1.0)?;
        check_range("failsafe.pitch", self.failsafe.pitch, -0.5, 0.5)?;
        check_range("alpha_d", self.alpha_d, 0.0, 1.0)?;
        self.validate_pairs()
    }

    /// The landing parameters' ranges.
    fn validate_landing(&self) -> Result<(), ControllerError> {
        let g = &self.landing;
        check_range("landing.glide_angle", g.glide_angle, 0.01, 0.5)?;
        check_range("landing.flare_alt", g.flare_alt, 0.1, 50.0)?;
        check_range("landing.flare_time", g.flare_time, 0.1, 5.0)?;
        check_range("landing.flare_sink", g.flare_sink, 0.0, 2.0)?;
        check_range("landing.flare_pitch_min", g.flare_pitch_min, -0.5, 0.5)?;
        check_range("landing.flare_pitch_max", g.flare_pitch_max, 0.0, 0.8)?;
        check_range("landing.alt_tc_scale", g.alt_tc_scale, 0.2, 1.0)?;
        check_range("landing.flare_speed_weight", g.flare_speed_weight, 0.0, 2.0)?;
        check_range(
            "landing.approach_speed_weight",
            g.approach_speed_weight,
            0.0,
            2.0,
        )?;
        check_range("landing.pitch_damp", g.pitch_damp, 0.0, 2.0)?;
        check_range("landing.sink_rate_target", g.sink_rate_target, 0.1, 10.0)?;
        check_positive("landing.approach_airspeed", g.approach_airspeed)?;
        check_range("landing.roll_limit_ground", g.roll_limit_ground, 0.0, 1.0)?;
        check_range("landing.takeoff_pitch", g.takeoff_pitch, 0.0, 0.6)?;
        Ok(())
    }

    /// The cross-field constraints: every lower bound below its upper bound,
    /// and every setpoint the loops clamp within the limits it is clamped to.
    fn validate_pairs(&self) -> Result<(), ControllerError> {
        let a = &self.attitude;
        let order = |field: &str, v: f64, ok: bool, reason: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(ControllerError::InvalidParam {
                    field: field.into(),
                    value: v,
                    reason,
                })
            }
        };
        order(
            "attitude.pitch_limit_min",
            a.pitch_limit_min,
            a.pitch_limit_min < a.pitch_limit_max,
            "must be below attitude.pitch_limit_max",
        )?;
        order(
            "landing.takeoff_pitch",
            self.landing.takeoff_pitch,
            self.landing.takeoff_pitch <= a.pitch_limit_max,
            "must not exceed attitude.pitch_limit_max (TECS clamps the climb-out pitch between them)",
        )?;
        order(
            "landing.flare_pitch_max",
            self.landing.flare_pitch_max,
            self.landing.flare_pitch_max <= a.pitch_limit_max,
            "must not exceed attitude.pitch_limit_max",
        )?;
        order(
            "landing.flare_pitch_min",
            self.landing.flare_pitch_min,
            self.landing.flare_pitch_min < self.landing.flare_pitch_max
                && self.landing.flare_pitch_min >= a.pitch_limit_min,
            "must lie between attitude.pitch_limit_min and landing.flare_pitch_max",
        )?;
        order(
            "failsafe.pitch",
            self.failsafe.pitch,
            (a.pitch_limit_min..=a.pitch_limit_max).contains(&self.failsafe.pitch),
            "must lie within attitude.pitch_limit_min .. attitude.pitch_limit_max",
        )?;
        order(
            "tecs.sink_min",
            self.tecs.sink_min,
            self.tecs.sink_min <= self.tecs.sink_max,
            "must not exceed tecs.sink_max",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let p = AutopilotParams::default();
        p.validate().expect("defaults valid");
        let s = p.to_toml_string().expect("serialise");
        let q = AutopilotParams::from_toml_str(&s).expect("parse back");
        assert_eq!(p, q);
    }

    #[test]
    fn partial_table_takes_the_defaults_of_its_own_fields() {
        let p = AutopilotParams::from_toml_str("[rate.roll]\nff = 0.3\n")
            .unwrap_or_else(|e| panic!("{e}"));
        let d = AutopilotParams::default();
        assert_eq!(p.rate.roll.ff, 0.3);
        assert_eq!(p.rate.roll.p, d.rate.roll.p);
        assert_eq!(p.rate.pitch, d.rate.pitch);
        let p = AutopilotParams::from_toml_str("[adaptive.roll_rate.rcac]\np0 = 2.0\n")
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(p.adaptive.roll_rate.rcac.p0, 2.0);
        assert_eq!(
            p.adaptive.roll_rate.rcac.filter,
            d.adaptive.roll_rate.rcac.filter
        );
        // unknown fields are still errors, and name the field
        let e = AutopilotParams::from_toml_str("[rate.roll]\nfff = 0.3\n").unwrap_err();
        assert!(e.to_string().contains("fff"), "{e}");
        let e = AutopilotParams::from_toml_str("[rate.roll]\nff = \"x\"\n").unwrap_err();
        assert!(e.to_string().contains("ff"), "{e}");
    }

    #[test]
    fn partial_file_takes_defaults() {
        let p = AutopilotParams::from_toml_str(
            "alpha_d = 0.5\n[rate.roll]\nff = 0.3\np = 0.1\ni = 0.2\nimax = 0.3\n",
        )
        .expect("valid");
        assert_eq!(p.alpha_d, 0.5);
        assert_eq!(p.rate.roll.ff, 0.3);
        assert_eq!(p.rate.pitch, RateParams::default().pitch);
    }

    fn field_of(e: ControllerError) -> String {
        match e {
            ControllerError::InvalidParam { field, .. }
            | ControllerError::OutOfRange { field, .. } => field,
            other => panic!("expected InvalidParam or OutOfRange, got {other:?}"),
        }
    }

    #[test]
    fn an_out_of_range_value_names_its_range() {
        let e = AutopilotParams::from_toml_str("alpha_d = 3\n").unwrap_err();
        assert!(e.to_string().contains("must be within [0, 1]"), "{e}");
        assert_eq!(field_of(e), "alpha_d");
    }

    #[test]
    fn negative_time_constant_names_field() {
        let e = AutopilotParams::from_toml_str("[attitude]\nroll_tc = -0.4\n").unwrap_err();
        assert_eq!(field_of(e), "attitude.roll_tc");
    }

    #[test]
    fn nan_names_field() {
        let mut p = AutopilotParams::default();
        p.rate.pitch.p = f64::NAN;
        assert_eq!(field_of(p.validate().unwrap_err()), "rate.pitch.p");
        let e = AutopilotParams::from_toml_str("[tecs]\nalt_tc = nan\n").unwrap_err();
        assert_eq!(field_of(e), "tecs.alt_tc");
    }

    #[test]
    fn out_of_range_alpha_d_and_unknown_field() {
        let e = AutopilotParams::from_toml_str("alpha_d = 1.5\n").unwrap_err();
        assert_eq!(field_of(e), "alpha_d");
        let e = AutopilotParams::from_toml_str("alpah_d = 0.5\n").unwrap_err();
        assert!(
            matches!(e, ControllerError::Toml(ref m) if m.contains("alpah_d")),
            "{e}"
        );
    }

    #[test]
    fn cross_field_limits_are_validated() {
        // TECS clamps the climb-out pitch between takeoff_pitch and
        // pitch_limit_max: this file used to pass and then panic in flight.
        let e = AutopilotParams::from_toml_str("[attitude]\npitch_limit_max = 0.1\n").unwrap_err();
        assert_eq!(field_of(e), "landing.takeoff_pitch");
        let e =
            AutopilotParams::from_toml_str("[tecs]\nsink_min = 9.0\nsink_max = 5.0\n").unwrap_err();
        assert_eq!(field_of(e), "tecs.sink_min");
        let e = AutopilotParams::from_toml_str(
            "[failsafe]\npitch = 0.4\n[attitude]\npitch_limit_max = 0.35\n",
        )
        .unwrap_err();
        assert_eq!(field_of(e), "failsafe.pitch");
    }

    #[test]
    fn rcac_hyperparameters_are_validated() {
        let e =
            AutopilotParams::from_toml_str("[adaptive.roll_angle.rcac]\np0 = 0.0\n").unwrap_err();
        assert_eq!(field_of(e), "adaptive.roll_angle.rcac.p0");
    }
}
