//! `uavcan.equipment.air_data`.

use serde::{Deserialize, Serialize};

use super::DsdlType;
use crate::bits::{BitReader, BitWriter};
use crate::error::DroneCanError;

/// `uavcan.equipment.air_data.TrueAirspeed` (1020).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrueAirspeed {
    /// m/s (float16).
    pub true_airspeed: f32,
    /// (m/s)² (float16).
    pub true_airspeed_variance: f32,
}

impl DsdlType for TrueAirspeed {
    const NAME: &'static str = "uavcan.equipment.air_data.TrueAirspeed";
    const ID: u16 = 1020;
    const SIGNATURE: u64 = 0x306F_69E0_A591_AFAA;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write_f16(self.true_airspeed);
        w.write_f16(self.true_airspeed_variance);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            true_airspeed: r.read_f16()?,
            true_airspeed_variance: r.read_f16()?,
        })
    }
}

/// `uavcan.equipment.air_data.IndicatedAirspeed` (1021).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IndicatedAirspeed {
    /// m/s (float16).
    pub indicated_airspeed: f32,
    /// (m/s)² (float16).
    pub indicated_airspeed_variance: f32,
}

impl DsdlType for IndicatedAirspeed {
    const NAME: &'static str = "uavcan.equipment.air_data.IndicatedAirspeed";
    const ID: u16 = 1021;
    const SIGNATURE: u64 = 0x0A18_92D7_2AB8_945F;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write_f16(self.indicated_airspeed);
        w.write_f16(self.indicated_airspeed_variance);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            indicated_airspeed: r.read_f16()?,
            indicated_airspeed_variance: r.read_f16()?,
        })
    }
}

/// `uavcan.equipment.air_data.StaticPressure` (1028).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StaticPressure {
    /// Pa (float32).
    pub static_pressure: f32,
    /// Pa² (float16).
    pub static_pressure_variance: f32,
}

impl DsdlType for StaticPressure {
    const NAME: &'static str = "uavcan.equipment.air_data.StaticPressure";
    const ID: u16 = 1028;
    const SIGNATURE: u64 = 0xCDC7_C434_12BD_C89A;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write_f32(self.static_pressure);
        w.write_f16(self.static_pressure_variance);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            static_pressure: r.read_f32()?,
            static_pressure_variance: r.read_f16()?,
        })
    }
}
