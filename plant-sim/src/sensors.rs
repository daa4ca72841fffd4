//! Sensors at their own rates: IMU (gyro, accelerometer; noise and turn-on
//! bias), AHRS (attitude and bias-corrected rates, noisy), air data (IAS,
//! TAS from a noisy differential pressure), barometric altitude and GNSS
//! (position with a Gauss–Markov error, velocity; with a delay).

use serde::{Deserialize, Serialize};

use crate::error::{PlantError, check};
use crate::rng::Rng;

/// Sea-level standard density for IAS (kg/m³).
pub const RHO0: f64 = 1.225;

/// Rates and noise levels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorParams {
    /// IMU rate (Hz).
    pub imu_hz: f64,
    /// AHRS output rate (Hz).
    pub ahrs_hz: f64,
    /// Air-data rate (Hz).
    pub air_hz: f64,
    /// Barometer rate (Hz).
    pub baro_hz: f64,
    /// GNSS rate (Hz), 5–10 typical.
    pub gnss_hz: f64,
    /// GNSS delay (s).
    pub gnss_delay: f64,
    /// Gyro white noise σ per sample (rad/s).
    pub gyro_noise: f64,
    /// Gyro turn-on bias σ (rad/s).
    pub gyro_bias: f64,
    /// Accelerometer noise σ (m/s²).
    pub accel_noise: f64,
    /// Accelerometer turn-on bias σ (m/s²).
    pub accel_bias: f64,
    /// AHRS attitude noise σ (rad).
    pub ahrs_angle_noise: f64,
    /// AHRS rate noise σ (rad/s).
    pub ahrs_rate_noise: f64,
    /// Differential-pressure noise σ (Pa).
    pub diff_pressure_noise: f64,
    /// Barometric altitude noise σ (m).
    pub baro_noise: f64,
    /// GNSS horizontal position Gauss–Markov σ (m).
    pub gnss_pos_noise: f64,
    /// GNSS vertical position σ (m).
    pub gnss_alt_noise: f64,
    /// GNSS position error correlation time (s).
    pub gnss_tau: f64,
    /// GNSS velocity noise σ (m/s).
    pub gnss_vel_noise: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            imu_hz: 250.0,
            ahrs_hz: 250.0,
            air_hz: 50.0,
            baro_hz: 50.0,
            gnss_hz: 10.0,
            gnss_delay: 0.1,
            gyro_noise: 0.0054,
            gyro_bias: 0.0087,
            accel_noise: 0.063,
            accel_bias: 0.196,
            ahrs_angle_noise: 0.1f64.to_radians(),
            ahrs_rate_noise: 0.002,
            diff_pressure_noise: 2.0,
            baro_noise: 0.1,
            gnss_pos_noise: 0.3,
            gnss_alt_noise: 0.5,
            gnss_tau: 60.0,
            gnss_vel_noise: 0.05,
        }
    }
}

impl SensorParams {
    /// Perfect sensors at the default rates (for tests and validation).
    pub fn noiseless() -> Self {
        Self {
            gyro_noise: 0.0,
            gyro_bias: 0.0,
            accel_noise: 0.0,
            accel_bias: 0.0,
            ahrs_angle_noise: 0.0,
            ahrs_rate_noise: 0.0,
            diff_pressure_noise: 0.0,
            baro_noise: 0.0,
            gnss_pos_noise: 0.0,
            gnss_alt_noise: 0.0,
            gnss_vel_noise: 0.0,
            ..Self::default()
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), PlantError> {
        for (f, v) in [
            ("sensors.imu_hz", self.imu_hz),
            ("sensors.ahrs_hz", self.ahrs_hz),
            ("sensors.air_hz", self.air_hz),
            ("sensors.baro_hz", self.baro_hz),
            ("sensors.gnss_hz", self.gnss_hz),
        ] {
            check(
                f,
                v,
                v > 0.0 && v <= 10_000.0,
                "rate must be in (0, 10000] Hz",
            )?;
        }
        check(
            "sensors.gnss_delay",
            self.gnss_delay,
            (0.0..=1.0).contains(&self.gnss_delay),
            "must be in 0..1 s",
        )?;
        check(
            "sensors.gnss_tau",
            self.gnss_tau,
            self.gnss_tau > 0.0,
            "must be > 0",
        )?;
        for (f, v) in [
            ("sensors.gyro_noise", self.gyro_noise),
            ("sensors.gyro_bias", self.gyro_bias),
            ("sensors.accel_noise", self.accel_noise),
            ("sensors.accel_bias", self.accel_bias),
            ("sensors.ahrs_angle_noise", self.ahrs_angle_noise),
            ("sensors.ahrs_rate_noise", self.ahrs_rate_noise),
            ("sensors.diff_pressure_noise", self.diff_pressure_noise),
            ("sensors.baro_noise", self.baro_noise),
            ("sensors.gnss_pos_noise", self.gnss_pos_noise),
            ("sensors.gnss_alt_noise", self.gnss_alt_noise),
            ("sensors.gnss_vel_noise", self.gnss_vel_noise),
        ] {
            check(f, v, v >= 0.0, "noise must be ≥ 0")?;
        }
        Ok(())
    }
}

/// IMU sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ImuSample {
    /// Gyro (rad/s).
    pub gyro: [f64; 3],
    /// Specific force (m/s²).
    pub accel: [f64; 3],
}

/// AHRS sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AhrsSample {
    /// Roll, pitch, yaw (rad).
    pub euler: [f64; 3],
    /// Body rates (rad/s).
    pub rates: [f64; 3],
}

/// Air-data sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AirSample {
    /// Indicated airspeed (m/s).
    pub ias: f64,
    /// True airspeed (m/s).
    pub tas: f64,
}

/// GNSS sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GnssSample {
    /// Position NED (m).
    pub pos: [f64; 3],
    /// Velocity NED (m/s).
    pub vel: [f64; 3],
}

/// Bits of [`SensorOutputs::fresh`].
pub mod fresh {
    /// A new IMU sample.
    pub const IMU: u8 = 1;
    /// A new AHRS sample.
    pub const AHRS: u8 = 2;
    /// A new air-data sample.
    pub const AIR: u8 = 4;
    /// A new baro sample.
    pub const BARO: u8 = 8;
    /// A new GNSS sample.
    pub const GNSS: u8 = 16;
}

/// The latest sample of every sensor.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SensorOutputs {
    /// IMU.
    pub imu: ImuSample,
    /// AHRS.
    pub ahrs: AhrsSample,
    /// Air data.
    pub air: AirSample,
    /// Barometric altitude (m above the field).
    pub baro_altitude: f64,
    /// GNSS.
    pub gnss: GnssSample,
    /// Which samples are new this physics step ([`fresh`] bits).
    pub fresh: u8,
}

/// The truth the sensors measure.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorTruth {
    /// Euler angles (rad).
    pub euler: [f64; 3],
    /// Body rates (rad/s).
    pub rates: [f64; 3],
    /// Specific force (m/s²).
    pub specific_force: [f64; 3],
    /// Airspeed (m/s).
    pub va: f64,
    /// Air density (kg/m³).
    pub rho: f64,
    /// Position NED (m).
    pub pos: [f64; 3],
    /// Velocity NED (m/s).
    pub vel: [f64; 3],
}

const GNSS_BUF: usize = 16;

/// The sensor suite.
#[derive(Debug, Clone)]
pub struct Sensors {
    p: SensorParams,
    periods: [u64; 5],
    /// Steps until each sensor is next due (0: this step): the schedule
    /// `tick % period == 0` without a division per sensor and step.
    countdown: [u64; 5],
    tick: u64,
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
    gm: [f64; 3],
    gnss_buf: [GnssSample; GNSS_BUF],
    gnss_head: usize,
    gnss_delay_samples: usize,
    out: SensorOutputs,
    rng: Rng,
}

impl Sensors {
    /// A sensor suite for physics step `dt`.
    pub fn new(p: SensorParams, dt: f64, mut rng: Rng) -> Self {
        let per = |hz: f64| ((1.0 / (hz * dt)).round() as u64).max(1);
        let gyro_bias = [
            rng.normal() * p.gyro_bias,
            rng.normal() * p.gyro_bias,
            rng.normal() * p.gyro_bias,
        ];
        let accel_bias = [
            rng.normal() * p.accel_bias,
            rng.normal() * p.accel_bias,
            rng.normal() * p.accel_bias,
        ];
        let gnss_delay_samples = ((p.gnss_delay * p.gnss_hz).round() as usize).min(GNSS_BUF - 1);
        Self {
            periods: [
                per(p.imu_hz),
                per(p.ahrs_hz),
                per(p.air_hz),
                per(p.baro_hz),
                per(p.gnss_hz),
            ],
            p,
            countdown: [0; 5],
            tick: 0,
            gyro_bias,
            accel_bias,
            gm: [0.0; 3],
            gnss_buf: [GnssSample::default(); GNSS_BUF],
            gnss_head: 0,
            gnss_delay_samples,
            out: SensorOutputs::default(),
            rng,
        }
    }

    /// Samples every sensor that is due at this physics step.
    pub fn step(&mut self, t: &SensorTruth, dt: f64) {
        let p = self.p;
        let mut due_now = [false; 5];
        for ((d, c), period) in due_now
            .iter_mut()
            .zip(&mut self.countdown)
            .zip(self.periods)
        {
            *d = *c == 0;
            *c = if *d { period - 1 } else { *c - 1 };
        }
        let mut fresh_bits = 0;
        let r = &mut self.rng;
        if due_now[0] {
            for i in 0..3 {
                self.out.imu.gyro[i] = t.rates[i] + self.gyro_bias[i] + p.gyro_noise * r.normal();
                self.out.imu.accel[i] =
                    t.specific_force[i] + self.accel_bias[i] + p.accel_noise * r.normal();
            }
            fresh_bits |= fresh::IMU;
        }
        if due_now[1] {
            for i in 0..3 {
                self.out.ahrs.euler[i] = t.euler[i] + p.ahrs_angle_noise * r.normal();
                self.out.ahrs.rates[i] = t.rates[i] + p.ahrs_rate_noise * r.normal();
            }
            fresh_bits |= fresh::AHRS;
        }
        if due_now[2] {
            let qd = (0.5 * t.rho * t.va * t.va + p.diff_pressure_noise * r.normal()).max(0.0);
            self.out.air.ias = (2.0 * qd / RHO0).sqrt();
            self.out.air.tas = (2.0 * qd / t.rho).sqrt();
            fresh_bits |= fresh::AIR;
        }
        if due_now[3] {
            self.out.baro_altitude = -t.pos[2] + p.baro_noise * r.normal();
            fresh_bits |= fresh::BARO;
        }
        if due_now[4] {
            let ts = self.periods[4] as f64 * dt;
            let phi = (-ts / p.gnss_tau).exp();
            let drive = (1.0 - phi * phi).sqrt();
            let sig = [p.gnss_pos_noise, p.gnss_pos_noise, p.gnss_alt_noise];
            for i in 0..3 {
                self.gm[i] = phi * self.gm[i] + drive * sig[i] * r.normal();
            }
            let sample = GnssSample {
                pos: [
                    t.pos[0] + self.gm[0],
                    t.pos[1] + self.gm[1],
                    t.pos[2] + self.gm[2],
                ],
                vel: [
                    t.vel[0] + p.gnss_vel_noise * r.normal(),
                    t.vel[1] + p.gnss_vel_noise * r.normal(),
                    t.vel[2] + p.gnss_vel_noise * r.normal(),
                ],
            };
            if self.tick == 0 {
                self.gnss_buf = [sample; GNSS_BUF];
            }
            self.gnss_buf[self.gnss_head] = sample;
            let idx = (self.gnss_head + GNSS_BUF - self.gnss_delay_samples) % GNSS_BUF;
            self.out.gnss = self.gnss_buf[idx];
            self.gnss_head = (self.gnss_head + 1) % GNSS_BUF;
            fresh_bits |= fresh::GNSS;
        }
        self.out.fresh = fresh_bits;
        self.tick += 1;
    }

    /// The latest samples.
    pub fn outputs(&self) -> &SensorOutputs {
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensors_run_at_their_rates_and_gnss_is_delayed() {
        let dt = 0.001;
        let mut s = Sensors::new(SensorParams::noiseless(), dt, Rng::new(1));
        let mut counts = [0u32; 5];
        let mut first_gnss_change = None;
        for k in 0..1000 {
            let tr = SensorTruth {
                va: 20.0,
                rho: 1.2682,
                pos: [k as f64 * 0.02, 0.0, -20.0],
                ..Default::default()
            };
            s.step(&tr, dt);
            let f = s.outputs().fresh;
            for (i, bit) in [
                fresh::IMU,
                fresh::AHRS,
                fresh::AIR,
                fresh::BARO,
                fresh::GNSS,
            ]
            .iter()
            .enumerate()
            {
                if f & bit != 0 {
                    counts[i] += 1;
                }
            }
            if first_gnss_change.is_none() && s.outputs().gnss.pos[0] > 0.0 {
                first_gnss_change = Some(k);
            }
        }
        assert_eq!(counts, [250, 250, 50, 50, 10]);
        // the 100 ms sample appears at 200 ms (one GNSS period of delay)
        assert_eq!(first_gnss_change, Some(200));
        assert!((s.outputs().baro_altitude - 20.0).abs() < 1e-12);
        assert!(s.outputs().air.ias < s.outputs().air.tas + 1.0);
    }
}
