//! TECS, the total energy control system (PX4 `TECS.cpp` structure):
//! altitude and airspeed demands to a pitch (elevation) setpoint and a
//! throttle command.

use crate::G;
use crate::limit::Limit;
use crate::params::TecsParams;

/// What TECS needs from the vehicle each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TecsInput {
    /// Altitude above the field (m).
    pub altitude: f64,
    /// Climb rate (m/s, positive up).
    pub climb_rate: f64,
    /// True airspeed (m/s).
    pub tas: f64,
    /// Measured airspeed derivative (m/s²).
    pub tas_rate: f64,
    /// Bank angle (rad), for the turn throttle compensation.
    pub roll: f64,
}

/// Demands and limits for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TecsDemand {
    /// Altitude setpoint (m).
    pub altitude: f64,
    /// True-airspeed setpoint (m/s).
    pub tas: f64,
    /// Minimum pitch setpoint (rad).
    pub pitch_min: f64,
    /// Maximum pitch setpoint (rad).
    pub pitch_max: f64,
    /// Climb-out: speed is held by pitch alone (SPDWEIGHT forced to 2).
    pub climbout: bool,
    /// Maximum throttle allowed this step.
    pub throttle_max: f64,
    /// PX4's `hgt_rate_sp` (m/s): when set, TECS tracks this height rate
    /// and the altitude loop is bypassed (the flare).
    pub height_rate: Option<f64>,
    /// The rate of a moving altitude setpoint (m/s, the glide slope's sink):
    /// fed forward in full, the (1 − FW_T_HRATE_FF) part that the altitude
    /// filter's own feed-forward leaves out added to the height-rate demand.
    pub height_rate_ff: f64,
    /// FW_THRTC_SC: factor on FW_T_ALT_TC (1 outside the landing).
    pub alt_tc_scale: f64,
    /// FW_T_SPDWEIGHT for this step, if not the parameter's.
    pub speed_weight: Option<f64>,
    /// FW_T_PTCH_DAMP for this step, if not the parameter's.
    pub pitch_damp: Option<f64>,
    /// Largest sink-rate demand this step (m/s), if below FW_T_SINK_MAX.
    pub sink_max: Option<f64>,
}

impl TecsDemand {
    /// Altitude and airspeed demands with the default extras: no
    /// height-rate setpoint or feed-forward, FW_T_ALT_TC unscaled,
    /// FW_T_SPDWEIGHT as set.
    pub fn new(altitude: f64, tas: f64, pitch_min: f64, pitch_max: f64, throttle_max: f64) -> Self {
        Self {
            altitude,
            tas,
            pitch_min,
            pitch_max,
            climbout: false,
            throttle_max,
            height_rate: None,
            height_rate_ff: 0.0,
            alt_tc_scale: 1.0,
            speed_weight: None,
            pitch_damp: None,
            sink_max: None,
        }
    }
}

/// TECS outputs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TecsOutput {
    /// Elevation setpoint Θ_s (rad).
    pub pitch: f64,
    /// Throttle (0..1).
    pub throttle: f64,
    /// Height-rate setpoint (m/s).
    pub climb_rate_sp: f64,
}

/// The TECS state.
#[derive(Debug, Clone, Copy)]
pub struct Tecs {
    p: TecsParams,
    initialised: bool,
    h_demand: f64,
    h_adj: f64,
    tas_est: f64,
    tas_rate_est: f64,
    ste_rate_error_f: f64,
    thr_integ: f64,
    pitch_integ: f64,
    pitch_sp: f64,
    pitch_unc: f64,
    throttle: f64,
}

impl Tecs {
    /// A new, uninitialised TECS (initialises on the first update).
    pub fn new(p: TecsParams) -> Self {
        Self {
            p,
            initialised: false,
            h_demand: 0.0,
            h_adj: 0.0,
            tas_est: 0.0,
            tas_rate_est: 0.0,
            ste_rate_error_f: 0.0,
            thr_integ: 0.0,
            pitch_integ: 0.0,
            pitch_sp: 0.0,
            pitch_unc: 0.0,
            throttle: 0.0,
        }
    }

    /// Forces re-initialisation at the next update (e.g. after take-off).
    pub fn reset(&mut self) {
        self.initialised = false;
    }

    /// The height-rate demand: the altitude loop (h_sp, h_adj, FW_T_ALT_TC
    /// scaled by FW_THRTC_SC, the feed-forwards), or in the flare the
    /// height-rate setpoint with the altitude demand following the aircraft.
    fn height_rate_demand(&mut self, x: &TecsInput, d: &TecsDemand, dt: f64) -> f64 {
        let p = self.p;
        // Height demand (or, in the flare, a height-rate demand with the
        // altitude demand following the aircraft, as PX4's hgt_rate_sp).
        let sink_max = d.sink_max.map_or(p.sink_max, |s| s.limit(0.0, p.sink_max));
        if let Some(hdot) = d.height_rate.filter(|h| h.is_finite()) {
            self.h_demand = x.altitude;
            self.h_adj = x.altitude;
            hdot.limit(-sink_max, p.climb_max)
        } else {
            let h_sp_raw = 0.5 * (d.altitude + self.h_demand);
            let h_prev = self.h_demand;
            self.h_demand = h_sp_raw.limit(h_prev - sink_max * dt, h_prev + p.climb_max * dt);
            let h_adj_prev = self.h_adj;
            self.h_adj = 0.1 * self.h_demand + 0.9 * self.h_adj;
            let alt_tc = p.alt_tc * d.alt_tc_scale.limit(0.05, 1.0);
            ((self.h_adj - x.altitude) / alt_tc
                + p.hrate_ff * (self.h_adj - h_adj_prev) / dt
                + (1.0 - p.hrate_ff).max(0.0) * d.height_rate_ff)
                .limit(-sink_max, p.climb_max)
        }
    }

    /// One TECS step.
    pub fn update(&mut self, x: &TecsInput, d: &TecsDemand, dt: f64) -> TecsOutput {
        let p = self.p;
        if !self.initialised {
            self.h_demand = x.altitude;
            self.h_adj = x.altitude;
            self.tas_est = x.tas.max(3.0);
            self.tas_rate_est = 0.0;
            self.ste_rate_error_f = 0.0;
            self.thr_integ = 0.0;
            self.pitch_integ = 0.0;
            self.pitch_sp = d.pitch_max.min(d.pitch_min.max(0.0));
            self.pitch_unc = self.pitch_sp;
            self.throttle = p.thr_cruise;
            self.initialised = true;
        }

        // Speed estimate: complementary filter.
        let w = p.spd_omega;
        let eps = x.tas - self.tas_est;
        self.tas_rate_est += eps * w * w * dt;
        self.tas_est += (self.tas_rate_est + x.tas_rate + std::f64::consts::SQRT_2 * w * eps) * dt;
        self.tas_est = self.tas_est.max(3.0);
        let v = self.tas_est;
        let v_dot = x.tas_rate + self.tas_rate_est;

        let hdot_sp = self.height_rate_demand(x, d, dt);

        // Speed demand.
        let ste_max = G * p.climb_max;
        let ste_min = -G * p.sink_min;
        let tas_sp = d.tas;
        let vdot_sp = ((tas_sp - v) / p.tas_tc).limit(0.5 * ste_min / v, 0.5 * ste_max / v);

        // Energy rates.
        let spe_rate_sp = G * hdot_sp;
        let ske_rate_sp = v * vdot_sp;
        let spe_rate = G * x.climb_rate;
        let ske_rate = v * v_dot;

        // Throttle.
        let cos_phi = x.roll.cos().max(0.2);
        let ste_rate_sp =
            (spe_rate_sp + ske_rate_sp + p.rll2thr * (1.0 / cos_phi - 1.0)).limit(ste_min, ste_max);
        let ste_rate_err = ste_rate_sp - (spe_rate + ske_rate);
        let a = dt / (dt + p.ste_rate_tc);
        self.ste_rate_error_f += a * (ste_rate_err - self.ste_rate_error_f);
        let thr_max = d.throttle_max.min(p.thr_max);
        let ff = if ste_rate_sp >= 0.0 {
            p.thr_cruise + ste_rate_sp / ste_max * (thr_max - p.thr_cruise)
        } else {
            p.thr_cruise + ste_rate_sp / ste_min * (p.thr_min - p.thr_cruise)
        };
        let to_thr = 1.0 / (ste_max - ste_min);
        let mut integ_in = self.ste_rate_error_f * p.i_gain_thr;
        if self.throttle >= thr_max {
            integ_in = integ_in.min(0.0);
        } else if self.throttle <= p.thr_min {
            integ_in = integ_in.max(0.0);
        }
        self.thr_integ = (self.thr_integ + integ_in * dt * to_thr).limit(-0.5, 0.5);
        let throttle = if d.climbout {
            thr_max
        } else {
            ff + self.ste_rate_error_f * p.thr_damp * to_thr + self.thr_integ
        };
        self.throttle = throttle.limit(p.thr_min, thr_max);

        // Pitch: specific energy balance.
        let mut w_k = d.speed_weight.unwrap_or(p.spdweight);
        if d.climbout {
            w_k = 2.0;
        }
        let w_p = (2.0 - w_k).limit(0.0, 1.0);
        let w_k = w_k.limit(0.0, 1.0);
        let seb_rate_sp = spe_rate_sp * w_p - ske_rate_sp * w_k;
        let seb_rate_err = seb_rate_sp - (spe_rate * w_p - ske_rate * w_k);
        let climb_to_seb = v * G;
        let mut pin = seb_rate_err * p.i_gain_pit;
        if self.pitch_unc > d.pitch_max {
            pin = pin.min(0.0);
        } else if self.pitch_unc < d.pitch_min {
            pin = pin.max(0.0);
        }
        self.pitch_integ += pin * dt;
        let ptch_damp = d.pitch_damp.unwrap_or(p.ptch_damp);
        let seb_corr = seb_rate_err * ptch_damp + self.pitch_integ + seb_rate_sp;
        self.pitch_unc = seb_corr / climb_to_seb + p.pitch_offset;
        let target = self.pitch_unc.limit(d.pitch_min, d.pitch_max);
        let max_step = dt * p.vert_acc / v;
        self.pitch_sp += (target - self.pitch_sp).limit(-max_step, max_step);
        self.pitch_sp = self.pitch_sp.limit(d.pitch_min, d.pitch_max);
        if !self.pitch_sp.is_finite() {
            self.initialised = false;
            self.pitch_sp = 0.0;
        }
        TecsOutput {
            pitch: self.pitch_sp,
            throttle: self.throttle,
            climb_rate_sp: hdot_sp,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(h: f64, tas: f64, d_alt: f64, d_tas: f64) -> TecsOutput {
        let mut t = Tecs::new(TecsParams::default());
        let x = TecsInput {
            altitude: h,
            climb_rate: 0.0,
            tas,
            tas_rate: 0.0,
            roll: 0.0,
        };
        // initialise on the current state, then demand the change
        t.update(&x, &demand(h, tas), 0.004);
        let mut out = TecsOutput::default();
        for _ in 0..250 {
            out = t.update(&x, &demand(d_alt, d_tas), 0.004);
        }
        out
    }

    fn demand(alt: f64, tas: f64) -> TecsDemand {
        TecsDemand::new(alt, tas, -0.5, 0.5, 1.0)
    }

    #[test]
    fn trimmed_state_gives_level_pitch_and_cruise_throttle() {
        let o = run(20.0, 22.0, 20.0, 22.0);
        assert!(o.pitch.abs() < 1e-6, "{}", o.pitch);
        assert!((o.throttle - TecsParams::default().thr_cruise).abs() < 1e-6);
    }

    #[test]
    fn below_altitude_pitches_up_and_adds_throttle() {
        let o = run(20.0, 22.0, 40.0, 22.0);
        assert!(o.pitch > 0.01, "pitch {}", o.pitch);
        assert!(o.throttle > TecsParams::default().thr_cruise + 0.01);
    }

    #[test]
    fn above_altitude_pitches_down_and_cuts_throttle() {
        let o = run(40.0, 22.0, 20.0, 22.0);
        assert!(o.pitch < -0.01);
        assert!(o.throttle < TecsParams::default().thr_cruise - 0.01);
    }

    #[test]
    fn too_slow_adds_throttle_and_pitches_down() {
        let o = run(20.0, 18.0, 20.0, 22.0);
        assert!(o.throttle > TecsParams::default().thr_cruise + 0.01);
        assert!(o.pitch < -0.001, "pitch {}", o.pitch);
    }

    #[test]
    fn too_fast_cuts_throttle_and_pitches_up() {
        let o = run(20.0, 26.0, 20.0, 22.0);
        assert!(o.throttle < TecsParams::default().thr_cruise - 0.01);
        assert!(o.pitch > 0.001);
    }

    #[test]
    fn height_rate_demand_bypasses_the_altitude_loop() {
        let mut t = Tecs::new(TecsParams::default());
        let sinking = TecsInput {
            altitude: 2.0,
            climb_rate: -3.0,
            tas: 19.0,
            tas_rate: 0.0,
            roll: 0.0,
        };
        let d = TecsDemand {
            height_rate: Some(-0.25),
            pitch_damp: Some(1.0),
            ..demand(20.0, 19.0)
        };
        let mut out = TecsOutput::default();
        for _ in 0..100 {
            out = t.update(&sinking, &d, 0.004);
        }
        assert!(
            (out.climb_rate_sp + 0.25).abs() < 1e-12,
            "{}",
            out.climb_rate_sp
        );
        assert!(out.pitch > 0.01, "pitch {}", out.pitch);
    }

    #[test]
    fn sink_limit_caps_the_height_rate_demand() {
        let mut t = Tecs::new(TecsParams::default());
        let x = TecsInput {
            altitude: 30.0,
            climb_rate: 0.0,
            tas: 19.0,
            tas_rate: 0.0,
            roll: 0.0,
        };
        let d = TecsDemand {
            sink_max: Some(2.0),
            ..demand(0.0, 19.0)
        };
        let mut out = TecsOutput::default();
        for _ in 0..250 {
            out = t.update(&x, &d, 0.004);
        }
        assert!(out.climb_rate_sp >= -2.0 - 1e-12, "{}", out.climb_rate_sp);
    }
}
