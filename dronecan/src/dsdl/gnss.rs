//! `uavcan.equipment.gnss`: the navigation solution.

use serde::{Deserialize, Serialize};

use super::timestamp::Timestamp;
use super::{DsdlField, DsdlType, read_array, read_f32s, write_array, write_f32s};
use crate::bits::{BitReader, BitWriter, sat_i, sat_u};
use crate::bounded::BoundedVec;
use crate::error::DroneCanError;

/// `uavcan.equipment.gnss.ECEFPositionVelocity`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EcefPositionVelocity {
    /// m/s (float32).
    pub velocity_xyz: [f32; 3],
    /// mm (int36).
    pub position_xyz_mm: [i64; 3],
    /// Covariance (float16).
    pub covariance: BoundedVec<f32, 36>,
}

impl DsdlField for EcefPositionVelocity {
    const MIN_BITS: usize = 96 + 108 + 6 + 6;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        write_f32s(w, &self.velocity_xyz);
        for p in self.position_xyz_mm {
            w.write_signed(sat_i(p, 36), 36);
        }
        w.write(0, 6);
        write_array(w, &self.covariance, tao, 16, |w, x, _| w.write_f16(*x));
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        let velocity_xyz = read_f32s::<3>(r)?;
        let mut position_xyz_mm = [0; 3];
        for p in &mut position_xyz_mm {
            *p = r.read_signed(36)?;
        }
        r.skip(6)?;
        Ok(Self {
            velocity_xyz,
            position_xyz_mm,
            covariance: read_array(r, tao, 16, "covariance", |r, _| r.read_f16())?,
        })
    }
}

/// `uavcan.equipment.gnss.Fix2` (1063): position, velocity and fix quality.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Fix2 {
    /// Local time of the fix.
    pub timestamp: Timestamp,
    /// GNSS time of the fix.
    pub gnss_timestamp: Timestamp,
    /// `GNSS_TIME_STANDARD_*` (3 bits).
    pub gnss_time_standard: u8,
    /// Leap seconds (0: unknown).
    pub num_leap_seconds: u8,
    /// Longitude, degrees × 1e8 (int37).
    pub longitude_deg_1e8: i64,
    /// Latitude, degrees × 1e8 (int37).
    pub latitude_deg_1e8: i64,
    /// Height above the ellipsoid, mm (int27).
    pub height_ellipsoid_mm: i32,
    /// Height above mean sea level, mm (int27).
    pub height_msl_mm: i32,
    /// North, east, down velocity, m/s (float32).
    pub ned_velocity: [f32; 3],
    /// Satellites used (6 bits).
    pub sats_used: u8,
    /// `STATUS_*` (2 bits): 3 is a 3D fix.
    pub status: u8,
    /// `MODE_*` (4 bits).
    pub mode: u8,
    /// `SUB_MODE_*` (6 bits).
    pub sub_mode: u8,
    /// Position and velocity covariance (float16).
    pub covariance: BoundedVec<f32, 36>,
    /// Position dilution of precision (float16).
    pub pdop: f32,
    /// The ECEF solution, if the receiver gives one.
    pub ecef_position_velocity: BoundedVec<EcefPositionVelocity, 1>,
}

impl Fix2 {
    /// A 3D fix.
    pub const STATUS_3D_FIX: u8 = 3;
}

impl DsdlType for Fix2 {
    const NAME: &'static str = "uavcan.equipment.gnss.Fix2";
    const ID: u16 = 1063;
    const SIGNATURE: u64 = 0xCA41_E700_0F37_435F;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        self.timestamp.write(w, false);
        self.gnss_timestamp.write(w, false);
        w.write(sat_u(u64::from(self.gnss_time_standard), 3), 3);
        w.write(0, 13);
        w.write(u64::from(self.num_leap_seconds), 8);
        w.write_signed(sat_i(self.longitude_deg_1e8, 37), 37);
        w.write_signed(sat_i(self.latitude_deg_1e8, 37), 37);
        w.write_signed(sat_i(i64::from(self.height_ellipsoid_mm), 27), 27);
        w.write_signed(sat_i(i64::from(self.height_msl_mm), 27), 27);
        write_f32s(w, &self.ned_velocity);
        w.write(sat_u(u64::from(self.sats_used), 6), 6);
        w.write(sat_u(u64::from(self.status), 2), 2);
        w.write(sat_u(u64::from(self.mode), 4), 4);
        w.write(sat_u(u64::from(self.sub_mode), 6), 6);
        write_array(w, &self.covariance, false, 16, |w, x, _| w.write_f16(*x));
        w.write_f16(self.pdop);
        write_array(
            w,
            &self.ecef_position_velocity,
            tao,
            EcefPositionVelocity::MIN_BITS,
            |w, e, t| e.write(w, t),
        );
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        let timestamp = Timestamp::read(r, false)?;
        let gnss_timestamp = Timestamp::read(r, false)?;
        let gnss_time_standard = r.read(3)? as u8;
        r.skip(13)?;
        let num_leap_seconds = r.read(8)? as u8;
        let longitude_deg_1e8 = r.read_signed(37)?;
        let latitude_deg_1e8 = r.read_signed(37)?;
        let height_ellipsoid_mm = r.read_signed(27)? as i32;
        let height_msl_mm = r.read_signed(27)? as i32;
        let ned_velocity = read_f32s::<3>(r)?;
        let sats_used = r.read(6)? as u8;
        let status = r.read(2)? as u8;
        let mode = r.read(4)? as u8;
        let sub_mode = r.read(6)? as u8;
        let covariance = read_array(r, false, 16, "covariance", |r, _| r.read_f16())?;
        let pdop = r.read_f16()?;
        let ecef_position_velocity = read_array(
            r,
            tao,
            EcefPositionVelocity::MIN_BITS,
            "ecef_position_velocity",
            EcefPositionVelocity::read,
        )?;
        Ok(Self {
            timestamp,
            gnss_timestamp,
            gnss_time_standard,
            num_leap_seconds,
            longitude_deg_1e8,
            latitude_deg_1e8,
            height_ellipsoid_mm,
            height_msl_mm,
            ned_velocity,
            sats_used,
            status,
            mode,
            sub_mode,
            covariance,
            pdop,
            ecef_position_velocity,
        })
    }
}
