//! `uavcan.equipment.ahrs`: attitude, rates and accelerations.

use serde::{Deserialize, Serialize};

use super::timestamp::Timestamp;
use super::{
    DsdlField, DsdlType, read_array, read_f16s, read_f32s, write_array, write_f16s, write_f32s,
};
use crate::bits::{BitReader, BitWriter};
use crate::bounded::BoundedVec;
use crate::error::DroneCanError;

/// `uavcan.equipment.ahrs.Solution` (1000): the AHRS output, body frame
/// (forward, right, down) relative to NED.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Solution {
    /// When it was valid.
    pub timestamp: Timestamp,
    /// Attitude quaternion x, y, z, w (float16).
    pub orientation_xyzw: [f32; 4],
    /// Covariance (float16).
    pub orientation_covariance: BoundedVec<f32, 9>,
    /// rad/s (float16).
    pub angular_velocity: [f32; 3],
    /// Covariance (float16).
    pub angular_velocity_covariance: BoundedVec<f32, 9>,
    /// m/s² (float16).
    pub linear_acceleration: [f32; 3],
    /// Covariance (float16).
    pub linear_acceleration_covariance: BoundedVec<f32, 9>,
}

impl DsdlType for Solution {
    const NAME: &'static str = "uavcan.equipment.ahrs.Solution";
    const ID: u16 = 1000;
    const SIGNATURE: u64 = 0x72A6_3A3C_6F41_FA9B;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        let f16 = |w: &mut BitWriter, x: &f32, _| w.write_f16(*x);
        self.timestamp.write(w, false);
        write_f16s(w, &self.orientation_xyzw);
        w.write(0, 4);
        write_array(w, &self.orientation_covariance, false, 16, f16);
        write_f16s(w, &self.angular_velocity);
        w.write(0, 4);
        write_array(w, &self.angular_velocity_covariance, false, 16, f16);
        write_f16s(w, &self.linear_acceleration);
        write_array(w, &self.linear_acceleration_covariance, tao, 16, f16);
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        let f16 = |r: &mut BitReader<'_>, _| r.read_f16();
        let timestamp = Timestamp::read(r, false)?;
        let orientation_xyzw = read_f16s::<4>(r)?;
        r.skip(4)?;
        let orientation_covariance = read_array(r, false, 16, "orientation_covariance", f16)?;
        let angular_velocity = read_f16s::<3>(r)?;
        r.skip(4)?;
        let angular_velocity_covariance =
            read_array(r, false, 16, "angular_velocity_covariance", f16)?;
        let linear_acceleration = read_f16s::<3>(r)?;
        let linear_acceleration_covariance =
            read_array(r, tao, 16, "linear_acceleration_covariance", f16)?;
        Ok(Self {
            timestamp,
            orientation_xyzw,
            orientation_covariance,
            angular_velocity,
            angular_velocity_covariance,
            linear_acceleration,
            linear_acceleration_covariance,
        })
    }
}

/// `uavcan.equipment.ahrs.RawIMU` (1003): raw gyro and accelerometer.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RawImu {
    /// When it was sampled.
    pub timestamp: Timestamp,
    /// s (float32).
    pub integration_interval: f32,
    /// rad/s (float16).
    pub rate_gyro_latest: [f32; 3],
    /// rad (float32).
    pub rate_gyro_integral: [f32; 3],
    /// m/s² (float16).
    pub accelerometer_latest: [f32; 3],
    /// m/s (float32).
    pub accelerometer_integral: [f32; 3],
    /// Covariance (float16).
    pub covariance: BoundedVec<f32, 36>,
}

impl DsdlType for RawImu {
    const NAME: &'static str = "uavcan.equipment.ahrs.RawIMU";
    const ID: u16 = 1003;
    const SIGNATURE: u64 = 0x8280_632C_40E5_74B5;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        self.timestamp.write(w, false);
        w.write_f32(self.integration_interval);
        write_f16s(w, &self.rate_gyro_latest);
        write_f32s(w, &self.rate_gyro_integral);
        write_f16s(w, &self.accelerometer_latest);
        write_f32s(w, &self.accelerometer_integral);
        write_array(w, &self.covariance, tao, 16, |w, x, _| w.write_f16(*x));
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            timestamp: Timestamp::read(r, false)?,
            integration_interval: r.read_f32()?,
            rate_gyro_latest: read_f16s::<3>(r)?,
            rate_gyro_integral: read_f32s::<3>(r)?,
            accelerometer_latest: read_f16s::<3>(r)?,
            accelerometer_integral: read_f32s::<3>(r)?,
            covariance: read_array(r, tao, 16, "covariance", |r, _| r.read_f16())?,
        })
    }
}
