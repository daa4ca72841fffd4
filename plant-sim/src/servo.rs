//! Servo model per surface: transport delay, quantisation, deadband,
//! first-order lag with a slew limit, deflection limits; feedback of the
//! measured position (noisy), current, temperature and status flags; and
//! the channel's fault behaviour.

use serde::{Deserialize, Serialize};

use crate::error::{PlantError, check};
use crate::faults::FaultKind;
use crate::rng::Rng;

/// Longest transport delay, in physics steps.
pub const MAX_DELAY_STEPS: usize = 64;

/// Servo parameters (angles in radians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoParams {
    /// Transport delay (s).
    pub delay: f64,
    /// Slew limit expressed as seconds per 60° (0.10 s/60° = 600 °/s).
    pub seconds_per_60deg: f64,
    /// First-order lag time constant (s).
    pub tau: f64,
    /// Deadband (rad): command changes smaller than this are ignored.
    pub deadband: f64,
    /// Deflection limit ± (rad).
    pub limit: f64,
    /// Position quantum of the servo's command input (rad).
    pub quantum: f64,
    /// Feedback position noise σ (rad).
    pub feedback_noise: f64,
    /// Idle current (A).
    pub idle_current: f64,
    /// Current per rad/s of slewing (A·s/rad).
    pub current_per_rate: f64,
    /// Current per rad of position error (A/rad): load / stall current.
    pub current_per_error: f64,
    /// Thermal time constant (s).
    pub thermal_tau: f64,
    /// Temperature rise per A² at equilibrium (°C/A²).
    pub heating: f64,
    /// Ambient temperature (°C).
    pub ambient: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            delay: 0.002,
            seconds_per_60deg: 0.10,
            tau: 0.02,
            deadband: 0.1f64.to_radians(),
            limit: 30f64.to_radians(),
            quantum: 0.01f64.to_radians(),
            feedback_noise: 0.05f64.to_radians(),
            idle_current: 0.1,
            current_per_rate: 0.2,
            current_per_error: 4.0,
            thermal_tau: 120.0,
            heating: 4.0,
            ambient: 25.0,
        }
    }
}

impl ServoParams {
    /// Slew limit (rad/s).
    pub fn slew_rate(&self) -> f64 {
        60f64.to_radians() / self.seconds_per_60deg
    }

    /// Checks every field; `prefix` names it.
    pub fn validate(&self, prefix: &str) -> Result<(), PlantError> {
        let f = |n: &str| format!("{prefix}.{n}");
        check(&f("delay"), self.delay, self.delay >= 0.0, "must be ≥ 0")?;
        check(
            &f("seconds_per_60deg"),
            self.seconds_per_60deg,
            self.seconds_per_60deg > 0.0,
            "must be > 0",
        )?;
        check(&f("tau"), self.tau, self.tau >= 0.0, "must be ≥ 0")?;
        check(
            &f("deadband"),
            self.deadband,
            self.deadband >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            &f("limit"),
            self.limit,
            self.limit > 0.0 && self.limit < 1.6,
            "must be in (0, 1.6) rad",
        )?;
        check(
            &f("quantum"),
            self.quantum,
            self.quantum >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            &f("feedback_noise"),
            self.feedback_noise,
            self.feedback_noise >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            &f("thermal_tau"),
            self.thermal_tau,
            self.thermal_tau > 0.0,
            "must be > 0",
        )?;
        check(
            &f("idle_current"),
            self.idle_current,
            self.idle_current >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            &f("current_per_rate"),
            self.current_per_rate,
            self.current_per_rate >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            &f("current_per_error"),
            self.current_per_error,
            self.current_per_error >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            &f("heating"),
            self.heating,
            self.heating >= 0.0,
            "must be ≥ 0",
        )?;
        check(&f("ambient"), self.ambient, true, "must be finite")?;
        Ok(())
    }
}

/// Servo status bits.
pub mod status {
    /// The surface is moving faster than 1 °/s.
    pub const MOVING: u8 = 1 << 0;
    /// At a deflection limit.
    pub const AT_LIMIT: u8 = 1 << 1;
    /// Temperature above 70 °C.
    pub const OVERTEMP: u8 = 1 << 2;
    /// High current (stall or overload, > 2 A).
    pub const OVERCURRENT: u8 = 1 << 3;
    /// In STANDBY (no command received within the timeout).
    pub const STANDBY: u8 = 1 << 4;
}

/// What the servo reports.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ServoFeedback {
    /// Measured position (rad).
    pub position: f64,
    /// Current (A).
    pub current: f64,
    /// Temperature (°C).
    pub temperature: f64,
    /// Status bits, see [`status`].
    pub status: u8,
    /// False when the servo sends nothing (dropout).
    pub valid: bool,
}

/// One servo.
#[derive(Debug, Clone)]
pub struct Servo {
    p: ServoParams,
    buf: [f64; MAX_DELAY_STEPS],
    head: usize,
    delay_steps: usize,
    target: f64,
    pos: f64,
    rate: f64,
    current: f64,
    temperature: f64,
    fault: Option<FaultKind>,
    frozen_feedback: f64,
    standby: bool,
    rng: Rng,
}

impl Servo {
    /// A servo at `initial` position, for physics step `dt`.
    pub fn new(p: ServoParams, dt: f64, initial: f64, rng: Rng) -> Self {
        let delay_steps = ((p.delay / dt).round() as usize).min(MAX_DELAY_STEPS - 1);
        let initial = initial.clamp(-p.limit, p.limit);
        Self {
            p,
            buf: [initial; MAX_DELAY_STEPS],
            head: 0,
            delay_steps,
            target: initial,
            pos: initial,
            rate: 0.0,
            current: p.idle_current,
            temperature: p.ambient,
            fault: None,
            frozen_feedback: initial,
            standby: false,
            rng,
        }
    }

    /// Applies a fault from now on.
    pub fn inject(&mut self, kind: FaultKind) {
        if let FaultKind::FrozenFeedback = kind {
            self.frozen_feedback = self.pos;
        }
        if let FaultKind::Stuck { value } = kind {
            self.pos = value.clamp(-self.p.limit, self.p.limit);
            self.rate = 0.0;
        }
        self.fault = Some(kind);
    }

    /// The active fault.
    pub fn fault(&self) -> Option<FaultKind> {
        self.fault
    }

    /// Enters or leaves STANDBY (hold position, ignore commands).
    pub fn set_standby(&mut self, on: bool) {
        self.standby = on;
    }

    /// One physics step with command `cmd` (rad).
    pub fn step(&mut self, cmd: f64, dt: f64) {
        let p = self.p;
        let cmd = if cmd.is_finite() { cmd } else { self.target };
        let q = if p.quantum > 0.0 {
            (cmd / p.quantum).round() * p.quantum
        } else {
            cmd
        };
        self.buf[self.head] = q;
        let delayed = self.buf[(self.head + MAX_DELAY_STEPS - self.delay_steps) % MAX_DELAY_STEPS];
        self.head = (self.head + 1) % MAX_DELAY_STEPS;
        if (delayed - self.target).abs() > p.deadband && !self.standby {
            self.target = delayed;
        }
        let mut slew = p.slew_rate();
        let mut target = self.target.clamp(-p.limit, p.limit);
        match self.fault {
            Some(FaultKind::Stuck { .. }) | Some(FaultKind::Dropout) => {
                self.rate = 0.0;
                self.update_thermal(cmd, dt);
                return;
            }
            Some(FaultKind::HardOver { direction }) => target = direction.signum() * p.limit,
            Some(FaultKind::SlewLoss { factor }) => slew *= factor,
            _ => {}
        }
        let desired = if p.tau > 0.0 {
            (target - self.pos) / p.tau
        } else {
            (target - self.pos) / dt
        };
        self.rate = desired.clamp(-slew, slew);
        let new = (self.pos + self.rate * dt).clamp(-p.limit, p.limit);
        self.rate = (new - self.pos) / dt;
        self.pos = new;
        self.update_thermal(cmd, dt);
    }

    fn update_thermal(&mut self, cmd: f64, dt: f64) {
        let p = self.p;
        let err = if self.standby {
            0.0
        } else {
            (cmd.clamp(-p.limit, p.limit) - self.pos).abs()
        };
        self.current = p.idle_current
            + p.current_per_rate * self.rate.abs()
            + p.current_per_error * err.min(0.5);
        let t_eq = p.ambient + p.heating * self.current * self.current;
        self.temperature += (t_eq - self.temperature) * dt / p.thermal_tau;
    }

    /// The current the servo draws (A), without measurement noise.
    pub fn current(&self) -> f64 {
        self.current
    }

    /// The true surface position (rad).
    pub fn position(&self) -> f64 {
        self.pos
    }

    /// The aerodynamically effective deflection (rad).
    pub fn effective_position(&self) -> f64 {
        match self.fault {
            Some(FaultKind::LossOfEffectiveness { factor }) => self.pos * factor,
            _ => self.pos,
        }
    }

    /// A feedback sample (draws noise).
    pub fn feedback(&mut self) -> ServoFeedback {
        let p = self.p;
        let pos = match self.fault {
            Some(FaultKind::FrozenFeedback) => self.frozen_feedback,
            _ => self.pos + p.feedback_noise * self.rng.normal(),
        };
        let mut s = 0;
        if self.rate.abs() > 1f64.to_radians() {
            s |= status::MOVING;
        }
        if self.pos.abs() >= p.limit - 1e-9 {
            s |= status::AT_LIMIT;
        }
        if self.temperature > 70.0 {
            s |= status::OVERTEMP;
        }
        if self.current > 2.0 {
            s |= status::OVERCURRENT;
        }
        if self.standby {
            s |= status::STANDBY;
        }
        ServoFeedback {
            position: pos,
            current: self.current,
            temperature: self.temperature,
            status: s,
            valid: !matches!(self.fault, Some(FaultKind::Dropout)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    fn servo() -> Servo {
        Servo::new(ServoParams::default(), DT, 0.0, Rng::new(1))
    }

    #[test]
    fn slew_is_limited_to_600_deg_per_s() {
        let mut s = servo();
        for _ in 0..20 {
            s.step(0.5, DT);
        }
        // 20 ms at 600 °/s = 12°, minus the 2 ms delay = 10.8°
        let moved = s.position().to_degrees();
        assert!(moved <= 12.0 + 1e-9 && moved > 9.0, "{moved}");
        let mut max_rate: f64 = 0.0;
        let mut last = s.position();
        for _ in 0..200 {
            s.step(0.5, DT);
            max_rate = max_rate.max((s.position() - last).abs() / DT);
            last = s.position();
        }
        assert!(
            max_rate <= 600f64.to_radians() * (1.0 + 1e-9),
            "{}",
            max_rate.to_degrees()
        );
        assert!((s.position() - 0.5).abs() < 1e-3);
    }

    #[test]
    fn small_steps_follow_first_order_lag() {
        let mut s = servo();
        let step = 1f64.to_radians(); // below the slew limit: pure lag
        let d = s.delay_steps;
        for _ in 0..(d + 20) {
            s.step(step, DT);
        }
        // after one time constant (20 ms) ≈ 63 %
        let frac = s.position() / step;
        assert!((frac - 0.632).abs() < 0.03, "{frac}");
    }

    #[test]
    fn limits_and_deadband() {
        let mut s = servo();
        for _ in 0..1000 {
            s.step(1.0, DT);
        }
        assert!((s.position() - 30f64.to_radians()).abs() < 1e-12);
        assert!(s.feedback().status & status::AT_LIMIT != 0);
        let mut t = servo();
        for _ in 0..100 {
            t.step(0.05f64.to_radians(), DT);
        }
        assert_eq!(t.position(), 0.0, "inside the deadband");
    }

    #[test]
    fn stuck_surface_holds_its_angle_whatever_commanded() {
        let mut s = servo();
        s.inject(FaultKind::Stuck {
            value: 5f64.to_radians(),
        });
        for k in 0..5000 {
            s.step(if k % 2 == 0 { 0.5 } else { -0.5 }, DT);
            assert_eq!(s.position(), 5f64.to_radians());
        }
        assert!(s.feedback().current > 1.0, "stalled servo draws current");
    }

    #[test]
    fn faults_behave_as_documented() {
        let mut h = servo();
        h.inject(FaultKind::HardOver { direction: -1.0 });
        for _ in 0..500 {
            h.step(0.3, DT);
        }
        assert!((h.position() + 30f64.to_radians()).abs() < 1e-6);

        let mut f = servo();
        f.inject(FaultKind::FrozenFeedback);
        for _ in 0..500 {
            f.step(0.3, DT);
        }
        assert!((f.position() - 0.3).abs() < 1e-3);
        assert_eq!(f.feedback().position, 0.0);

        let mut d = servo();
        d.inject(FaultKind::Dropout);
        d.step(0.3, DT);
        assert_eq!(d.position(), 0.0);
        assert!(!d.feedback().valid);

        let mut e = servo();
        e.inject(FaultKind::LossOfEffectiveness { factor: 0.5 });
        for _ in 0..500 {
            e.step(0.3, DT);
        }
        assert!((e.effective_position() - 0.5 * e.position()).abs() < 1e-12);

        let mut sl = servo();
        sl.inject(FaultKind::SlewLoss { factor: 0.1 });
        for _ in 0..102 {
            sl.step(0.5, DT);
        }
        assert!(
            sl.position() <= (600f64 * 0.1 * 0.1).to_radians() + 1e-9
                && sl.position() > 5f64.to_radians(),
            "{}",
            sl.position().to_degrees()
        );
    }

    #[test]
    fn current_and_temperature_rise_with_slewing() {
        let mut s = servo();
        let idle = s.feedback();
        for k in 0..20_000 {
            s.step(if (k / 100) % 2 == 0 { 0.4 } else { -0.4 }, DT);
        }
        let busy = s.feedback();
        assert!(busy.temperature > idle.temperature + 1.0);
    }
}
