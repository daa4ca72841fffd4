//! The flight battery as the gateway sees it, what PX4's `battery_status`
//! reports: voltage and current (the bus channels `battery.voltage` and
//! `battery.current` of a power module; on DroneCAN the ESC's status, its
//! supply voltage and input current), the charge drawn (the current counted
//! over time), the charge left and the warning level.
//!
//! The charge left follows the outline of PX4's battery estimate, simpler:
//! the state of charge of the load-compensated cell voltage (filtered over
//! 1 s), linear between `BAT1_V_EMPTY` and `BAT1_V_CHARGED`, taken once
//! when the battery is first heard; from then on that start less the
//! charge drawn over the capacity, because under load the voltage of a
//! LiPo says little. (PX4 also keeps blending the voltage estimate in;
//! this does not, so a wrong start stays wrong by as much.) Without a
//! current the filtered voltage estimate alone is reported. The warning
//! only rises, as PX4's does. A battery not heard for [`STALE_AFTER`] is
//! disconnected. Pure arithmetic on fixed state: it runs in the control
//! loop.

use dbc::Channel;
use serde::{Deserialize, Serialize};

use crate::bus::codec::ChannelValues;

/// What the gateway is told about the pack (the profile's `[battery]`)
/// and PX4's estimator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryConfig {
    /// Cells in series (`BAT1_N_CELLS`).
    pub cells: u8,
    /// Capacity (mAh, `BAT1_CAPACITY`).
    pub capacity_mah: f64,
    /// Internal resistance per cell (Ω, `BAT1_R_INTERNAL`).
    pub r_internal: f64,
    /// Empty cell voltage (V, `BAT1_V_EMPTY`, PX4's LiPo default 3.6 V).
    pub v_empty: f64,
    /// Full cell voltage (V, `BAT1_V_CHARGED`, PX4's LiPo default 4.05 V).
    pub v_charged: f64,
    /// Low, critical and emergency levels of the charge left
    /// (`BAT_LOW_THR` 0.15, `BAT_CRIT_THR` 0.07, `BAT_EMERGEN_THR` 0.05).
    pub thresholds: [f64; 3],
    /// Where the current comes from.
    pub source: Source,
}

/// Where the battery's figures come from (PX4's `battery_status.source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Source {
    /// A power module: `battery.voltage` and `battery.current`
    /// (SOURCE_POWER_MODULE, 0).
    #[default]
    PowerModule,
    /// The ESC's telemetry: its supply voltage and input current, which
    /// leave out the servos and the avionics (SOURCE_ESCS, 2).
    Escs,
}

impl Source {
    /// PX4's value.
    pub fn px4(self) -> u8 {
        match self {
            Source::PowerModule => 0,
            Source::Escs => 2,
        }
    }
}

impl BatteryConfig {
    /// The battery of `profile`'s airframe: its `[battery]`, measured by a
    /// power module on a DBC bus, by the ESC's telemetry on DroneCAN.
    pub fn of_profile(profile: &crate::profile::Profile) -> Self {
        let source = match profile.bus {
            crate::profile::Bus::Dbc(_) => Source::PowerModule,
            crate::profile::Bus::DroneCan(_) => Source::Escs,
        };
        Self::of_pack(&profile.spec.battery, source)
    }

    /// PX4's LiPo defaults for a pack of `p`'s cells, capacity and
    /// resistance, measured by `source`.
    pub fn of_pack(p: &plant_sim::battery::BatteryParams, source: Source) -> Self {
        Self {
            cells: p.cells,
            capacity_mah: p.capacity_mah,
            r_internal: p.r_internal,
            v_empty: 3.6,
            v_charged: 4.05,
            thresholds: [0.15, 0.07, 0.05],
            source,
        }
    }
}

/// PX4's `battery_status.warning` values.
pub mod warning {
    /// WARNING_NONE.
    pub const NONE: u8 = 0;
    /// WARNING_LOW.
    pub const LOW: u8 = 1;
    /// WARNING_CRITICAL.
    pub const CRITICAL: u8 = 2;
    /// WARNING_EMERGENCY.
    pub const EMERGENCY: u8 = 3;
}

/// The battery in one control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PowerView {
    /// A battery voltage above 2.1 V per cell arrived within
    /// [`STALE_AFTER`].
    pub connected: bool,
    /// Terminal voltage (V; NaN before the first sample).
    pub voltage_v: f64,
    /// Current (A; NaN without a current measurement).
    pub current_a: f64,
    /// Current averaged over about 10 s (A; NaN without one).
    pub current_average_a: f64,
    /// Charge drawn since the first current sample (mAh; NaN without one).
    pub discharged_mah: f64,
    /// Charge left (0..1; NaN before the first voltage).
    pub remaining: f64,
    /// Time to empty at the average current (s; NaN when unknown).
    pub time_remaining_s: f64,
    /// [`warning`] level.
    pub warning: u8,
    /// When the voltage in use arrived (s; −∞ before the first): a new
    /// value is a new sample.
    #[serde(default = "neg_inf")]
    pub sample_t: f64,
}

fn neg_inf() -> f64 {
    f64::NEG_INFINITY
}

impl PowerView {
    /// No battery heard.
    pub const UNKNOWN: PowerView = PowerView {
        connected: false,
        voltage_v: f64::NAN,
        current_a: f64::NAN,
        current_average_a: f64::NAN,
        discharged_mah: f64::NAN,
        remaining: f64::NAN,
        time_remaining_s: f64::NAN,
        warning: warning::NONE,
        sample_t: f64::NEG_INFINITY,
    };
}

impl Default for PowerView {
    fn default() -> Self {
        Self::UNKNOWN
    }
}

/// Time constant of `current_average_a` (s).
const AVERAGE_TAU: f64 = 10.0;
/// Time constant of the voltage behind the voltage estimate (s).
const VOLTAGE_TAU: f64 = 1.0;
/// Longest gap between two current samples that is counted (s): a longer
/// one (a stalled bus) is counted as this long rather than guessed.
const MAX_GAP: f64 = 1.0;
/// A battery not heard for this long is disconnected (s).
pub const STALE_AFTER: f64 = 1.0;
/// Below this voltage per cell nothing is connected (V, as PX4's power
/// modules judge it).
const CONNECTED_CELL_V: f64 = 2.1;

/// The estimator.
#[derive(Debug, Clone, Copy)]
pub struct BatteryMonitor {
    cfg: BatteryConfig,
    current: Channel,
    v_time: f64,
    i_time: f64,
    v_filtered: f64,
    start_soc: Option<f64>,
    view: PowerView,
}

impl BatteryMonitor {
    /// Nothing heard yet.
    pub fn new(cfg: BatteryConfig) -> Self {
        Self {
            cfg,
            current: match cfg.source {
                Source::PowerModule => Channel::BatteryCurrent,
                Source::Escs => Channel::EscCurrent,
            },
            v_time: f64::NEG_INFINITY,
            i_time: f64::NEG_INFINITY,
            v_filtered: f64::NAN,
            start_soc: None,
            view: PowerView::UNKNOWN,
        }
    }

    /// Takes the fresh battery samples of `rx` (channels whose arrival time
    /// moved on since the last call) at `now` (s, the clock of `rx`).
    pub fn update(&mut self, rx: &ChannelValues, now: f64) {
        let ti = rx.time(self.current);
        let i = rx.get(self.current);
        if ti > self.i_time && i.is_finite() {
            let v = &mut self.view;
            if self.i_time.is_finite() && v.current_a.is_finite() {
                let dt = (ti - self.i_time).min(MAX_GAP);
                // trapezoid: A·s → mAh is ÷ 3.6
                v.discharged_mah += 0.5 * (v.current_a + i) * dt / 3.6;
                let a = (dt / AVERAGE_TAU).min(1.0);
                v.current_average_a += a * (i - v.current_average_a);
            } else {
                v.discharged_mah = 0.0;
                v.current_average_a = i;
            }
            v.current_a = i;
            self.i_time = ti;
        }
        let tv = rx.time(Channel::BatteryVoltage);
        let u = rx.get(Channel::BatteryVoltage);
        if tv > self.v_time && u.is_finite() {
            let dt = tv - self.v_time;
            self.v_time = tv;
            let n = f64::from(self.cfg.cells.max(1));
            self.view.voltage_v = u;
            self.view.sample_t = tv;
            self.view.connected = u > CONNECTED_CELL_V * n;
            if self.view.connected {
                self.v_filtered = if self.v_filtered.is_finite() && dt.is_finite() {
                    self.v_filtered + (dt / VOLTAGE_TAU).min(1.0) * (u - self.v_filtered)
                } else {
                    u
                };
                self.estimate();
            }
        }
        if now - self.v_time > STALE_AFTER {
            self.view.connected = false;
        }
    }

    fn estimate(&mut self) {
        let c = &self.cfg;
        let v = &mut self.view;
        let n = f64::from(c.cells.max(1));
        let load = if v.current_a.is_finite() {
            v.current_a
        } else {
            0.0
        };
        let cell = self.v_filtered / n + load * c.r_internal;
        let by_voltage = ((cell - c.v_empty) / (c.v_charged - c.v_empty)).clamp(0.0, 1.0);
        v.remaining = if v.discharged_mah.is_finite() && c.capacity_mah > 0.0 {
            let start = *self.start_soc.get_or_insert(by_voltage);
            (start - v.discharged_mah / c.capacity_mah).clamp(0.0, 1.0)
        } else {
            by_voltage
        };
        v.time_remaining_s = if v.current_average_a > 0.1 {
            v.remaining * c.capacity_mah * 3.6 / v.current_average_a
        } else {
            f64::NAN
        };
        let [low, crit, emerg] = c.thresholds;
        let level = if v.remaining < emerg {
            warning::EMERGENCY
        } else if v.remaining < crit {
            warning::CRITICAL
        } else if v.remaining < low {
            warning::LOW
        } else {
            warning::NONE
        };
        // a warning only rises (PX4's): a voltage that recovers at low load
        // does not clear it
        v.warning = v.warning.max(level);
    }

    /// The latest estimate.
    pub fn view(&self) -> &PowerView {
        &self.view
    }

    /// The configuration.
    pub fn config(&self) -> &BatteryConfig {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> BatteryConfig {
        BatteryConfig::of_pack(
            &plant_sim::battery::BatteryParams::default(),
            Source::PowerModule,
        )
    }

    fn feed(m: &mut BatteryMonitor, rx: &mut ChannelValues, t: f64, v: f64, i: f64) {
        rx.set(Channel::BatteryVoltage, v, t);
        rx.set(Channel::BatteryCurrent, i, t);
        m.update(rx, t);
    }

    #[test]
    fn nothing_heard_is_unknown_and_not_connected() {
        let mut m = BatteryMonitor::new(cfg());
        m.update(&ChannelValues::default(), 10.0);
        assert!(!m.view().connected);
        assert!(m.view().voltage_v.is_nan() && m.view().remaining.is_nan());
    }

    #[test]
    fn the_charge_drawn_is_the_current_counted_over_time() {
        let mut m = BatteryMonitor::new(cfg());
        let mut rx = ChannelValues::default();
        // 36 A for 100 s at 10 Hz: 1000 mAh
        for k in 0..=1000 {
            feed(&mut m, &mut rx, k as f64 * 0.1, 48.0, 36.0);
        }
        let v = *m.view();
        assert!((v.discharged_mah - 1000.0).abs() < 1e-6, "{v:?}");
        assert!((v.current_average_a - 36.0).abs() < 1e-9);
        // the start was judged from the load-compensated voltage: 48 V over
        // 12 cells + 36 A · 4 mΩ = 4.144 V per cell, above BAT1_V_CHARGED
        assert!(
            (v.remaining - (1.0 - 1000.0 / 16_000.0)).abs() < 1e-9,
            "{v:?}"
        );
        let t_left = v.remaining * 16_000.0 * 3.6 / 36.0;
        assert!((v.time_remaining_s - t_left).abs() < 1e-6);
        assert_eq!(v.warning, warning::NONE);
    }

    #[test]
    fn a_stale_sample_is_not_counted_twice() {
        let mut m = BatteryMonitor::new(cfg());
        let mut rx = ChannelValues::default();
        feed(&mut m, &mut rx, 0.0, 48.0, 10.0);
        feed(&mut m, &mut rx, 1.0, 48.0, 10.0);
        let d = m.view().discharged_mah;
        for _ in 0..100 {
            m.update(&rx, 1.0); // the same arrival time: nothing new
        }
        assert_eq!(m.view().discharged_mah, d);
        assert!((d - 10.0 / 3.6).abs() < 1e-9);
    }

    #[test]
    fn a_long_gap_counts_at_most_a_second() {
        let mut m = BatteryMonitor::new(cfg());
        let mut rx = ChannelValues::default();
        feed(&mut m, &mut rx, 0.0, 48.0, 36.0);
        feed(&mut m, &mut rx, 60.0, 48.0, 36.0);
        assert!((m.view().discharged_mah - 10.0).abs() < 1e-9);
    }

    #[test]
    fn without_a_current_the_voltage_alone_decides() {
        let mut m = BatteryMonitor::new(cfg());
        let mut rx = ChannelValues::default();
        // 12 cells at the middle of 3.6..4.05 V
        rx.set(Channel::BatteryVoltage, 12.0 * 3.825, 1.0);
        m.update(&rx, 1.0);
        let v = *m.view();
        assert!(v.connected);
        assert!((v.remaining - 0.5).abs() < 1e-9, "{v:?}");
        assert!(v.current_a.is_nan() && v.discharged_mah.is_nan());
        // a dip filtered over 1 s: 0.1 s of it moves the estimate a tenth
        rx.set(Channel::BatteryVoltage, 12.0 * 3.6, 1.1);
        m.update(&rx, 1.1);
        let r = m.view().remaining;
        assert!((r - 0.45).abs() < 1e-9, "{:?}", m.view());
        for k in 2..40 {
            rx.set(Channel::BatteryVoltage, 12.0 * 3.6, 1.0 + k as f64 * 0.1);
            m.update(&rx, 1.0 + k as f64 * 0.1);
        }
        assert_eq!(m.view().warning, warning::EMERGENCY, "{:?}", m.view());
        // the voltage recovers at rest: the warning stays
        for k in 40..80 {
            rx.set(Channel::BatteryVoltage, 12.0 * 3.9, 1.0 + k as f64 * 0.1);
            m.update(&rx, 1.0 + k as f64 * 0.1);
        }
        assert!(m.view().remaining > 0.6);
        assert_eq!(m.view().warning, warning::EMERGENCY, "only rises");
    }

    #[test]
    fn a_silent_or_dead_battery_is_not_connected() {
        let mut m = BatteryMonitor::new(cfg());
        let mut rx = ChannelValues::default();
        feed(&mut m, &mut rx, 0.0, 48.0, 10.0);
        assert!(m.view().connected);
        m.update(&rx, 0.9);
        assert!(m.view().connected, "within the timeout");
        m.update(&rx, 1.1);
        assert!(!m.view().connected, "not heard for over a second");
        feed(&mut m, &mut rx, 2.0, 0.0, 0.0);
        assert!(!m.view().connected, "0 V is no battery");
        assert_eq!(m.view().sample_t, 2.0);
    }

    #[test]
    fn from_the_escs_the_current_is_the_esc_input_current() {
        let mut m = BatteryMonitor::new(BatteryConfig {
            source: Source::Escs,
            ..cfg()
        });
        let mut rx = ChannelValues::default();
        for k in 0..=100 {
            let t = k as f64 * 0.1;
            rx.set(Channel::BatteryVoltage, 48.0, t);
            rx.set(Channel::EscCurrent, 36.0, t);
            rx.set(Channel::BatteryCurrent, 99.0, t); // not this source's
            m.update(&rx, t);
        }
        assert!(
            (m.view().discharged_mah - 100.0).abs() < 1e-6,
            "{:?}",
            m.view()
        );
        assert_eq!(Source::Escs.px4(), 2);
    }

    #[test]
    fn the_warning_rises_as_the_charge_runs_out() {
        let mut c = cfg();
        c.capacity_mah = 100.0;
        let mut m = BatteryMonitor::new(c);
        let mut rx = ChannelValues::default();
        let mut seen = Vec::new();
        // 36 A drains 100 mAh in 10 s
        for k in 0..=200 {
            feed(&mut m, &mut rx, k as f64 * 0.1, 50.0, 36.0);
            if seen.last() != Some(&m.view().warning) {
                seen.push(m.view().warning);
            }
        }
        assert_eq!(
            seen,
            [
                warning::NONE,
                warning::LOW,
                warning::CRITICAL,
                warning::EMERGENCY
            ]
        );
        assert_eq!(m.view().remaining, 0.0);
    }
}
