//! The flight battery: a lithium-polymer pack of `cells` in series,
//! drained by the current the airframe draws (motor, servos, avionics).
//! Its terminal voltage is the open-circuit voltage of its state of
//! charge less the drop across its internal resistance, what a power
//! module on the airframe measures.
//!
//! The motor's supply stays the airframe's `propulsion.v_max` (the
//! Aerosonde model's, a regulated supply): the pack's sag does not feed
//! back into the thrust, so the flight dynamics are the published model's.
//! The ESC draws from the pack the power it gives the motor (its input
//! current is the winding current times the duty cycle over its
//! efficiency); the plant checks that the pack's nominal voltage suits the
//! motor's supply.

use serde::{Deserialize, Serialize};

use crate::error::{PlantError, check};

/// Open-circuit voltage of one LiPo cell (V) at state of charge 0, 0.05,
/// 0.10, … 1.0: the commonly published resting-voltage curve of a LiPo
/// cell (3.27 V empty, 3.82 V at half charge, 4.20 V full).
const LIPO_OCV: [f64; 21] = [
    3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.78, 3.79, 3.80, 3.82, 3.84, 3.85, 3.87, 3.91, 3.95,
    3.98, 4.02, 4.08, 4.11, 4.20,
];

/// Nominal voltage of a LiPo cell (V).
pub const NOMINAL_CELL_VOLTAGE: f64 = 3.7;

/// The open-circuit voltage of one cell at state of charge `soc` (0..1,
/// clamped), interpolated in [`LIPO_OCV`].
pub fn cell_ocv(soc: f64) -> f64 {
    let x = soc.clamp(0.0, 1.0) * (LIPO_OCV.len() - 1) as f64;
    let i = (x.floor() as usize).min(LIPO_OCV.len() - 2);
    let f = x - i as f64;
    LIPO_OCV[i] + f * (LIPO_OCV[i + 1] - LIPO_OCV[i])
}

/// The pack.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BatteryParams {
    /// Cells in series (PX4 `BAT1_N_CELLS`).
    pub cells: u8,
    /// Capacity when full (mAh; PX4 `BAT1_CAPACITY`).
    pub capacity_mah: f64,
    /// Internal resistance per cell (Ω; PX4 `BAT1_R_INTERNAL`).
    pub r_internal: f64,
    /// State of charge at power-up (0..1].
    pub initial_soc: f64,
    /// Current of everything but the motor and the servos: flight
    /// computer, radios, sensors (A).
    pub avionics_current: f64,
    /// The ESC's efficiency (0.5..1]: its input power over the motor's.
    pub esc_efficiency: f64,
}

impl Default for BatteryParams {
    /// A 12-cell 16 Ah pack (44.4 V nominal, the Aerosonde model's motor
    /// supply), 4 mΩ per cell, fully charged, 1 A of avionics, a 95 %
    /// efficient ESC.
    fn default() -> Self {
        Self {
            cells: 12,
            capacity_mah: 16_000.0,
            r_internal: 0.004,
            initial_soc: 1.0,
            avionics_current: 1.0,
            esc_efficiency: 0.95,
        }
    }
}

impl BatteryParams {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), PlantError> {
        check(
            "battery.cells",
            f64::from(self.cells),
            (1..=14).contains(&self.cells),
            "must be 1..14 (PX4's battery_status holds 14 cell voltages)",
        )?;
        check(
            "battery.capacity_mah",
            self.capacity_mah,
            self.capacity_mah > 0.0 && self.capacity_mah <= 65_535.0,
            "must be within (0, 65535] mAh",
        )?;
        check(
            "battery.r_internal",
            self.r_internal,
            (0.0..=0.05).contains(&self.r_internal),
            "must be within 0..0.05 Ω per cell (a LiPo cell has a few mΩ)",
        )?;
        check(
            "battery.initial_soc",
            self.initial_soc,
            self.initial_soc > 0.0 && self.initial_soc <= 1.0,
            "must be within (0, 1]",
        )?;
        check(
            "battery.avionics_current",
            self.avionics_current,
            (0.0..=100.0).contains(&self.avionics_current),
            "must be within 0..100 A",
        )?;
        check(
            "battery.esc_efficiency",
            self.esc_efficiency,
            self.esc_efficiency > 0.5 && self.esc_efficiency <= 1.0,
            "must be within (0.5, 1]",
        )
    }
}

/// The pack's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Battery {
    p: BatteryParams,
    soc: f64,
    current: f64,
}

impl Battery {
    /// A pack at its initial state of charge, drawing nothing yet.
    pub fn new(p: BatteryParams) -> Self {
        Self {
            p,
            soc: p.initial_soc,
            current: 0.0,
        }
    }

    /// Draws `current` (A, ≥ 0) for `dt` seconds.
    pub fn step(&mut self, current: f64, dt: f64) {
        self.current = current.max(0.0);
        self.soc = (self.soc - self.current * dt / (self.p.capacity_mah * 3.6)).max(0.0);
    }

    /// State of charge (0..1).
    pub fn soc(&self) -> f64 {
        self.soc
    }

    /// The current drawn in the last step (A).
    pub fn current(&self) -> f64 {
        self.current
    }

    /// Terminal voltage under the last step's current (V).
    pub fn voltage(&self) -> f64 {
        let n = f64::from(self.p.cells);
        (n * (cell_ocv(self.soc) - self.current * self.p.r_internal)).max(0.0)
    }

    /// The pack's parameters.
    pub fn params(&self) -> &BatteryParams {
        &self.p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ocv_curve_is_monotonic_and_spans_a_lipo_cell() {
        assert!((cell_ocv(0.0) - 3.27).abs() < 1e-12);
        assert!((cell_ocv(1.0) - 4.20).abs() < 1e-12);
        assert!((cell_ocv(0.5) - 3.82).abs() < 1e-12);
        let mut last = 0.0;
        for k in 0..=1000 {
            let v = cell_ocv(k as f64 / 1000.0);
            assert!(v >= last, "OCV falls at soc {}", k as f64 / 1000.0);
            last = v;
        }
        assert_eq!(cell_ocv(-1.0), cell_ocv(0.0));
        assert_eq!(cell_ocv(2.0), cell_ocv(1.0));
    }

    #[test]
    fn charge_drawn_is_the_integral_of_the_current() {
        let mut b = Battery::new(BatteryParams::default());
        // 16 A for an hour at 1 kHz: one amp-hour per amp, 16 Ah = the pack
        for _ in 0..3_600_000 / 10 {
            b.step(16.0, 0.01);
        }
        assert!(b.soc().abs() < 1e-9, "soc {}", b.soc());
        b.step(10.0, 1.0);
        assert_eq!(b.soc(), 0.0, "never below empty");
    }

    #[test]
    fn the_terminal_voltage_sags_by_the_current_through_the_resistance() {
        let mut b = Battery::new(BatteryParams::default());
        b.step(0.0, 0.0);
        assert!((b.voltage() - 12.0 * 4.20).abs() < 1e-9);
        b.step(50.0, 0.0);
        assert!((b.voltage() - 12.0 * (4.20 - 50.0 * 0.004)).abs() < 1e-9);
        b.step(-5.0, 0.0);
        assert_eq!(b.current(), 0.0, "no charging from the airframe");
    }

    #[test]
    fn a_pack_out_of_range_is_refused_with_its_field() {
        let ok = BatteryParams::default();
        assert!(ok.validate().is_ok());
        for (bad, field) in [
            (BatteryParams { cells: 0, ..ok }, "battery.cells"),
            (BatteryParams { cells: 15, ..ok }, "battery.cells"),
            (
                BatteryParams {
                    capacity_mah: 0.0,
                    ..ok
                },
                "battery.capacity_mah",
            ),
            (
                BatteryParams {
                    r_internal: f64::NAN,
                    ..ok
                },
                "battery.r_internal",
            ),
            (
                BatteryParams {
                    initial_soc: 0.0,
                    ..ok
                },
                "battery.initial_soc",
            ),
        ] {
            let e = bad.validate().expect_err(field).to_string();
            assert!(e.contains(field), "{e}");
        }
    }
}
