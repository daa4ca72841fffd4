//! The whole cascade in one deterministic, allocation-free step:
//! mission → L1 + TECS → attitude P loops (+ u_Φ, u_Θ) → Euler→body →
//! rate loops (+ u_ω) → allocation.

use crate::limit::Limit;
use crate::low_pass::LowPass;
use crate::setpoints::{AttitudeSetpoint, GuidanceStatus};
use serde::{Deserialize, Serialize};

use crate::allocation::{ActuatorCommands, AxisCommands, allocate};
use crate::attitude::{
    BodyRates, EulerRates, airspeed_scaler, clamp_body_rates, coordinated_turn_rate, euler_to_body,
};
use crate::error::ControllerError;
use crate::l1_guidance::{L1Guidance, Ne};
use crate::mission::{FlightPhase, Mission, NavInput, Navigator};
use crate::params::{AdaptiveLaw, AutopilotParams, AxisGains, DegradationForm, TurnAirspeed};
use crate::rate_loop::{RateAxis, RateInput};
use crate::rcac::Rcac;
use crate::tecs::{Tecs, TecsDemand, TecsInput};
use crate::telemetry::{RcacSnapshot, Telemetry};

/// What the autopilot measures (state estimate), SI units, NED/body axes.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Measurements {
    /// Bank Φ (rad).
    pub roll: f64,
    /// Elevation Θ (rad).
    pub pitch: f64,
    /// Heading Ψ (rad).
    pub yaw: f64,
    /// Body rates (rad/s).
    pub rates: BodyRates,
    /// Indicated airspeed (m/s).
    pub ias: f64,
    /// True airspeed (m/s).
    pub tas: f64,
    /// Specific force along body x (m/s²).
    pub accel_x: f64,
    /// Position north/east of the field origin (m).
    pub position: Ne,
    /// Altitude above the field (m).
    pub altitude: f64,
    /// Ground velocity north/east (m/s).
    pub velocity: Ne,
    /// Climb rate (m/s, up positive).
    pub climb_rate: f64,
}

impl Measurements {
    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        [
            self.roll,
            self.pitch,
            self.yaw,
            self.rates.p,
            self.rates.q,
            self.rates.r,
            self.ias,
            self.tas,
            self.accel_x,
            self.position.n,
            self.position.e,
            self.altitude,
            self.velocity.n,
            self.velocity.e,
            self.climb_rate,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// Who sets the bank and elevation setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The mission's outer loops (L1, TECS).
    #[default]
    Mission,
    /// External setpoints (pilot or test), see [`Autopilot::set_stabilized`].
    Stabilized,
    /// Wings level, pitch hold, throttle per configuration.
    Failsafe,
}

const RATE_AXES: usize = 3;

/// The autopilot: every loop's state. Build once, then call [`Autopilot::step`].
#[derive(Debug, Clone)]
pub struct Autopilot {
    params: AutopilotParams,
    nav: Navigator,
    l1: L1Guidance,
    tecs: Tecs,
    mode: Mode,
    stabilized: (f64, f64, f64),
    rate_axes: [RateAxis; RATE_AXES],
    rcac_pitch: Rcac<1>,
    rcac_roll: Rcac<1>,
    rcac_rate: [Rcac<2>; RATE_AXES],
    gamma: [f64; RATE_AXES],
    /// Low-passed error entries of the regressors: roll angle, pitch
    /// angle, then p, q, r.
    regressor_lpf: [LowPass; 5],
    telemetry: Telemetry,
    time: f64,
    rejected_measurements: u64,
    /// Throttle at the start of the flare (held and blended out).
    flare_throttle0: f64,
    /// Whether the adaptive laws ran in the previous step.
    adapting: bool,
}

impl Autopilot {
    /// Validates the parameters and builds the autopilot.
    pub fn new(params: AutopilotParams, mission: Mission) -> Result<Self, ControllerError> {
        params.validate()?;
        let (lo, hi) = (params.rate.airspeed_min, params.rate.airspeed_max);
        if !(lo..=hi).contains(&mission.cruise_airspeed) {
            return Err(ControllerError::Mission(format!(
                "cruise airspeed {} m/s is outside FW_AIRSPD_MIN..FW_AIRSPD_MAX ({lo}..{hi} m/s)",
                mission.cruise_airspeed
            )));
        }
        // A loiter tighter than the bank limit allows at cruise speed is
        // never flown: the aircraft circles outside it forever.
        let v = mission.cruise_airspeed;
        let r_min = v * v / (crate::G * params.attitude.roll_limit.tan());
        for i in 0..mission.len() {
            if let Some(crate::Leg::Loiter { radius, .. }) = mission.leg(i)
                && radius < r_min
            {
                return Err(ControllerError::Mission(format!(
                    "leg {i} (loiter): radius {radius} m is tighter than {r_min:.0} m, the smallest circle at {v} m/s within the bank limit FW_R_LIM = {:.0}°",
                    params.attitude.roll_limit.to_degrees()
                )));
            }
        }
        let ad = &params.adaptive;
        let mk1 = |l: &AdaptiveLaw| {
            let mut r = Rcac::<1>::new(l.rcac);
            r.set_enabled(ad.enabled && l.enabled);
            r
        };
        let mk2 = |l: &AdaptiveLaw| {
            let mut r = Rcac::<2>::new(l.rcac);
            r.set_enabled(ad.enabled && l.enabled);
            r
        };
        Ok(Self {
            nav: Navigator::new(mission),
            l1: L1Guidance::new(params.l1),
            tecs: Tecs::new(params.tecs),
            mode: Mode::Mission,
            stabilized: (0.0, 0.0, params.tecs.thr_cruise),
            rate_axes: [RateAxis::default(); RATE_AXES],
            rcac_pitch: mk1(&ad.pitch_angle),
            rcac_roll: mk1(&ad.roll_angle),
            rcac_rate: [mk2(&ad.roll_rate), mk2(&ad.pitch_rate), mk2(&ad.yaw_rate)],
            gamma: [0.0; RATE_AXES],
            regressor_lpf: [
                LowPass::new(ad.roll_angle.regressor_lpf_hz),
                LowPass::new(ad.pitch_angle.regressor_lpf_hz),
                LowPass::new(ad.roll_rate.regressor_lpf_hz),
                LowPass::new(ad.pitch_rate.regressor_lpf_hz),
                LowPass::new(ad.yaw_rate.regressor_lpf_hz),
            ],
            telemetry: Telemetry::default(),
            time: 0.0,
            rejected_measurements: 0,
            flare_throttle0: 0.0,
            adapting: false,
            params,
        })
    }

    /// The parameters in force.
    pub fn params(&self) -> &AutopilotParams {
        &self.params
    }

    /// The mission.
    pub fn mission(&self) -> &Mission {
        self.nav.mission()
    }

    /// Switches the setpoint source.
    pub fn set_mode(&mut self, mode: Mode) {
        self.mode = mode;
    }

    /// The active mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Setpoints for [`Mode::Stabilized`]: bank (rad), elevation (rad),
    /// throttle (0..1). Non-finite values are ignored.
    pub fn set_stabilized(&mut self, roll: f64, pitch: f64, throttle: f64) {
        if roll.is_finite() && pitch.is_finite() && throttle.is_finite() {
            let a = &self.params.attitude;
            self.stabilized = (
                roll.limit(-a.roll_limit, a.roll_limit),
                pitch.limit(a.pitch_limit_min, a.pitch_limit_max),
                throttle.limit(0.0, 1.0),
            );
        }
    }

    /// True once the mission has landed and stopped.
    pub fn mission_complete(&self) -> bool {
        self.nav.complete()
    }

    /// The latest telemetry snapshot.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// Steps whose measurements were not finite (the previous command was held).
    pub fn rejected_measurements(&self) -> u64 {
        self.rejected_measurements
    }

    /// One control step. `dt` is clamped to [0.002, 0.04] s as in PX4.
    /// The stages follow PX4's modules: the outer loop (navigator, L1,
    /// TECS) gives the attitude setpoint, the attitude loops (with u_Φ,
    /// u_Θ) the body-rate setpoint, the rate loops (with u_ω) the axis
    /// commands, and the allocation the surfaces.
    pub fn step(&mut self, m: &Measurements, dt: f64) -> ActuatorCommands {
        let dt = if dt.is_finite() {
            dt.limit(0.002, 0.04)
        } else {
            0.004
        };
        self.time += dt;
        if !m.is_finite() {
            self.rejected_measurements += 1;
            return self.telemetry.actuators;
        }
        let (att_sp, guidance) = self.outer_loop(m, dt);
        let gate = self.adaptation_gate(guidance.phase, m, dt);
        let att = self.attitude_loops(&att_sp, m, gate.adapt, dt);
        let rates = self.rate_loops(&att.rate_sp, m, gate, dt);
        let axis = AxisCommands {
            roll: rates.cmd[0],
            pitch: rates.cmd[1],
            yaw: rates.cmd[2],
            throttle: att_sp.throttle,
        };
        let act = allocate(&axis, &self.params.allocation);
        self.record(m, &att_sp, &guidance, &att, &rates);
        self.telemetry.axis = axis;
        self.telemetry.actuators = act;
        act
    }

    /// The outer loop: the navigator with L1 and TECS in mission mode, the
    /// external setpoints when stabilized, wings level in failsafe.
    fn outer_loop(&mut self, m: &Measurements, dt: f64) -> (AttitudeSetpoint, GuidanceStatus) {
        let p = self.params;
        match self.mode {
            Mode::Mission => {
                let nin = NavInput {
                    pos: m.position,
                    vel: m.velocity,
                    altitude: m.altitude,
                    climb_rate: m.climb_rate,
                };
                let d = self.nav.update(&self.l1, &p, &nin, dt);
                let roll_sp = self.l1.roll_setpoint(d.l1.lateral_accel, d.roll_limit, dt);
                let tin = TecsInput {
                    altitude: m.altitude,
                    climb_rate: m.climb_rate,
                    tas: m.tas,
                    tas_rate: m.accel_x - crate::G * m.pitch.sin(),
                    roll: m.roll,
                };
                let td = TecsDemand {
                    climbout: d.climbout,
                    height_rate: d.height_rate,
                    height_rate_ff: d.height_rate_ff,
                    alt_tc_scale: d.alt_tc_scale,
                    speed_weight: d.speed_weight,
                    pitch_damp: d.pitch_damp,
                    sink_max: d.sink_max,
                    ..TecsDemand::new(
                        d.altitude,
                        d.airspeed,
                        d.pitch_min,
                        d.pitch_max,
                        d.throttle_max,
                    )
                };
                let t = self.tecs.update(&tin, &td, dt);
                // The flare blends the TECS throttle with the throttle held
                // from its start (PX4: continuity from altitude to height-rate
                // control).
                if d.phase != FlightPhase::Flare {
                    self.flare_throttle0 = self.telemetry.axis.throttle;
                }
                let blend = d.throttle_blend.limit(0.0, 1.0);
                let thr = blend * t.throttle + (1.0 - blend) * self.flare_throttle0;
                let (pitch_sp, thr) = d.pitch_throttle_override.unwrap_or((t.pitch, thr));
                self.telemetry.altitude_sp = d.altitude;
                self.telemetry.airspeed_sp = d.airspeed;
                self.telemetry.climb_rate_sp = t.climb_rate_sp;
                (
                    AttitudeSetpoint {
                        roll: roll_sp,
                        pitch: pitch_sp,
                        throttle: thr,
                    },
                    GuidanceStatus {
                        phase: d.phase,
                        crosstrack: d.l1.crosstrack,
                        leg: d.leg,
                    },
                )
            }
            Mode::Stabilized => {
                self.l1.reset(self.stabilized.0);
                self.tecs.reset();
                self.telemetry.climb_rate_sp = f64::NAN;
                let sp = AttitudeSetpoint {
                    roll: self.stabilized.0,
                    pitch: self.stabilized.1,
                    throttle: self.stabilized.2,
                };
                (sp, self.idle_guidance())
            }
            Mode::Failsafe => {
                self.l1.reset(0.0);
                self.tecs.reset();
                self.telemetry.climb_rate_sp = f64::NAN;
                let sp = AttitudeSetpoint {
                    roll: 0.0,
                    pitch: p.failsafe.pitch,
                    throttle: p.failsafe.throttle,
                };
                (sp, self.idle_guidance())
            }
        }
    }

    /// Guidance status when the navigator is not flying the mission.
    fn idle_guidance(&self) -> GuidanceStatus {
        GuidanceStatus {
            phase: self.nav.phase(),
            crosstrack: 0.0,
            leg: self.nav.leg_index(),
        }
    }

    /// Whether the adaptive laws run and the integrators are locked this
    /// step. On the ground the rate integrators and γ reset; on the edge
    /// where adaptation stops, the laws pause.
    fn adaptation_gate(&mut self, phase: FlightPhase, m: &Measurements, dt: f64) -> Gate {
        let p = &self.params;
        let landed = phase == FlightPhase::Landed;
        let flying = !landed && m.ias > 0.7 * p.rate.airspeed_min;
        let adapt = flying && (self.mode == Mode::Mission || p.adaptive.adapt_in_stabilized);
        let lock_integrators = dt > 0.02 || !flying;
        if landed {
            for a in &mut self.rate_axes {
                a.reset_integrator();
            }
            self.gamma = [0.0; RATE_AXES];
        }
        if self.adapting && !adapt {
            // Paused laws keep θ and P but forget their histories, so the
            // first update after resuming pairs z with fresh φ and u. (A new
            // law starts paused, so only the edge needs it.)
            self.rcac_roll.pause();
            self.rcac_pitch.pause();
            for r in &mut self.rcac_rate {
                r.pause();
            }
            for f in &mut self.regressor_lpf {
                f.reset();
            }
        }
        self.adapting = adapt;
        Gate {
            adapt,
            lock_integrators,
        }
    }

    /// The attitude P loops plus u_Φ, u_Θ, the coordinated-turn yaw rate,
    /// Euler → body rates and the rate clamps.
    fn attitude_loops(
        &mut self,
        sp: &AttitudeSetpoint,
        m: &Measurements,
        adapt: bool,
        dt: f64,
    ) -> AttitudeOutput {
        let p = &self.params;
        let e_roll = sp.roll - m.roll;
        let e_pitch = sp.pitch - m.pitch;
        let k_roll = p.alpha_d / p.attitude.roll_tc;
        let k_pitch = p.alpha_d / p.attitude.pitch_tc;
        let u_roll = if adapt {
            let phi = self.regressor_lpf[0].update(e_roll, dt);
            self.rcac_roll.step(e_roll, [phi])
        } else {
            0.0
        };
        let u_pitch = if adapt {
            let phi = self.regressor_lpf[1].update(e_pitch, dt);
            self.rcac_pitch.step(e_pitch, [phi])
        } else {
            0.0
        };
        let p = &self.params;
        let euler = EulerRates {
            roll: k_roll * e_roll + u_roll,
            pitch: k_pitch * e_pitch + u_pitch,
            yaw: coordinated_turn_rate(
                sp.roll,
                m.roll,
                m.pitch,
                match p.attitude.turn_airspeed {
                    TurnAirspeed::True => m.tas,
                    TurnAirspeed::Indicated => m.ias,
                },
                p.rate.airspeed_min,
            ),
        };
        AttitudeOutput {
            rate_sp: clamp_body_rates(euler_to_body(euler, m.roll, m.pitch), &p.attitude),
            u_roll,
            u_pitch,
            k_roll,
            k_pitch,
        }
    }

    /// The body-rate loops (FF + PI per axis) plus u_ω, whose regressor
    /// holds the low-passed rate error and the integrator-like γ.
    fn rate_loops(
        &mut self,
        rate_sp: &BodyRates,
        m: &Measurements,
        gate: Gate,
        dt: f64,
    ) -> RateOutput {
        let p = self.params;
        let s = airspeed_scaler(m.ias, &p.rate);
        let sp = [rate_sp.p, rate_sp.q, rate_sp.r];
        let meas = [m.rates.p, m.rates.q, m.rates.r];
        let gains: [AxisGains; RATE_AXES] = [p.rate.roll, p.rate.pitch, p.rate.yaw];
        let trims = [p.rate.trim_roll, p.rate.trim_pitch, p.rate.trim_yaw];
        let mut out = RateOutput::default();
        #[allow(clippy::needless_range_loop)] // six per-axis arrays in lock step
        for i in 0..RATE_AXES {
            let x = RateInput {
                setpoint: sp[i],
                measured: meas[i],
                scaler: s,
                dt,
                lock_integrator: gate.lock_integrators,
            };
            let fixed = self.rate_axes[i].update(&gains[i], p.alpha_d, p.degradation_form, &x);
            let e = sp[i] - meas[i];
            if !gate.lock_integrators {
                self.update_gamma(i, e, s, &gains[i], dt);
            }
            out.u_rate[i] = if gate.adapt {
                let phi_e = self.regressor_lpf[2 + i].update(e, dt);
                self.rcac_rate[i].step(e, [phi_e, self.gamma[i]])
            } else {
                0.0
            };
            let total = fixed + out.u_rate[i];
            self.rate_axes[i].set_last_output(total);
            out.cmd[i] = total.limit(-1.0, 1.0) + trims[i];
        }
        out
    }

    /// γ of axis `i`: the integral of the rate error (scaled by the
    /// airspeed scaler² if so configured), frozen while the last output
    /// saturates in the same direction, bounded by the axis's imax.
    fn update_gamma(&mut self, i: usize, e: f64, s: f64, gains: &AxisGains, dt: f64) {
        let scale = if self.params.adaptive.gamma_scaled {
            s * s
        } else {
            1.0
        };
        let mut dg = e * dt * scale;
        let last = self.rate_axes[i].last_output();
        if last < -1.0 {
            dg = dg.max(0.0);
        } else if last > 1.0 {
            dg = dg.min(0.0);
        }
        let gmax = gains.imax.max(1e-3);
        self.gamma[i] = (self.gamma[i] + dg).limit(-gmax, gmax);
    }

    /// The telemetry snapshot of this step (plain data, no allocation).
    fn record(
        &mut self,
        m: &Measurements,
        sp: &AttitudeSetpoint,
        g: &GuidanceStatus,
        att: &AttitudeOutput,
        rates: &RateOutput,
    ) {
        let p = &self.params;
        let alpha = p.alpha_d;
        let gains: [AxisGains; RATE_AXES] = [p.rate.roll, p.rate.pitch, p.rate.yaw];
        let t = &mut self.telemetry;
        t.time = self.time;
        t.mode = self.mode;
        t.phase = g.phase;
        t.leg = g.leg as u8;
        t.roll_sp = sp.roll;
        t.pitch_sp = sp.pitch;
        t.roll = m.roll;
        t.pitch = m.pitch;
        t.rate_sp = att.rate_sp;
        t.rates = m.rates;
        t.crosstrack = g.crosstrack;
        t.k_roll = att.k_roll;
        t.k_pitch = att.k_pitch;
        t.fixed_gains = match p.degradation_form {
            DegradationForm::Gains | DegradationForm::Output => [
                alpha * gains[0].ff,
                alpha * gains[0].p,
                alpha * gains[0].i,
                alpha * gains[1].ff,
                alpha * gains[1].p,
                alpha * gains[1].i,
                alpha * gains[2].ff,
                alpha * gains[2].p,
                alpha * gains[2].i,
            ],
        };
        t.rcac_pitch = RcacSnapshot::of(&self.rcac_pitch, att.u_pitch);
        t.rcac_roll = RcacSnapshot::of(&self.rcac_roll, att.u_roll);
        for ((snap, r), u) in t
            .rcac_rate
            .iter_mut()
            .zip(&self.rcac_rate)
            .zip(rates.u_rate)
        {
            *snap = RcacSnapshot::of(r, u);
        }
        t.mission_complete = self.nav.complete();
    }
}

/// Whether the adaptive laws run and the rate integrators are locked.
#[derive(Debug, Clone, Copy)]
struct Gate {
    adapt: bool,
    lock_integrators: bool,
}

/// What the attitude loops hand on: the body-rate setpoint, and the
/// adaptive terms and gains for the telemetry.
#[derive(Debug, Clone, Copy)]
struct AttitudeOutput {
    rate_sp: BodyRates,
    u_roll: f64,
    u_pitch: f64,
    k_roll: f64,
    k_pitch: f64,
}

/// What the rate loops hand on: the normalised axis commands (trim
/// included) and the adaptive terms u_ω.
#[derive(Debug, Clone, Copy, Default)]
struct RateOutput {
    cmd: [f64; RATE_AXES],
    u_rate: [f64; RATE_AXES],
}
