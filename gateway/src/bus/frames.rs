//! Typed frames of the bench DBC that are not channel values: the
//! gateway's status and setpoints, the plant's status. Each message's
//! signals are looked up by name once ([`Layout`]); encoding and decoding
//! then index plain arrays, without allocating.

use dbc::{Database, DbcError};

/// Where `N` named signals of one message sit: the message's index in the
/// database and each signal's index in the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout<const N: usize> {
    /// The message's index in the database.
    pub message: usize,
    /// The signals' indices in the message, in the order they were named.
    pub signals: [usize; N],
}

impl<const N: usize> Layout<N> {
    /// Looks up `message` and its signals `names` in `db`.
    pub fn find(db: &Database, message: &str, names: [&str; N]) -> Result<Self, DbcError> {
        let m = db
            .index_of_name(message)
            .ok_or_else(|| DbcError::UnknownMessage(message.into()))?;
        let mut signals = [0usize; N];
        for (slot, name) in signals.iter_mut().zip(names) {
            *slot = db.messages[m]
                .signal_index(name)
                .ok_or_else(|| DbcError::UnknownSignal {
                    message: message.into(),
                    signal: name.into(),
                })?;
        }
        Ok(Self {
            message: m,
            signals,
        })
    }

    /// Writes `values` into a message's value array (every other signal 0).
    pub fn fill(&self, scratch: &mut [f64], values: [f64; N]) {
        scratch.iter_mut().for_each(|x| *x = 0.0);
        for (i, v) in self.signals.iter().zip(values) {
            scratch[*i] = v;
        }
    }

    /// The named signals of a decoded value array.
    pub fn read(&self, decoded: &[f64]) -> [f64; N] {
        self.signals.map(|i| decoded[i])
    }
}

/// The signals a HIL session adds to the status frames (bench DBC 2.1),
/// each optional: an older DBC without them still flies, without HIL.
pub mod hil {
    use super::Layout;
    use dbc::Database;

    /// The throttle the autopilot asked for, which a hardware ESC does not
    /// get (0..1).
    pub const SIM_THROTTLE: (&str, &str) = ("GW_SETPOINTS", "GWS_Throttle");
    /// Hardware servos whose feedback stopped (bits).
    pub const HW_SILENT: (&str, &str) = ("PLANT_STATUS", "PS_HwSilent");
    /// The gateway is armed: a hardware ESC's simulated motor may run.
    pub const GW_ARMED: (&str, &str) = ("GW_STATUS", "GW_Armed");
    /// The plant runs a HIL bench.
    pub const PLANT_HIL: (&str, &str) = ("PLANT_STATUS", "PS_Hil");
    /// Every signal a HIL session needs.
    pub const ALL: [(&str, &str); 4] = [SIM_THROTTLE, HW_SILENT, GW_ARMED, PLANT_HIL];

    /// The layout of one of these signals in `db`, if it has it.
    pub fn layout(db: &Database, (message, signal): (&str, &str)) -> Option<Layout<1>> {
        Layout::find(db, message, [signal]).ok()
    }
}

/// The plant's status (`PLANT_STATUS`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantStatus {
    /// Plant sim time (s).
    pub sim_time: f64,
    /// Channels with an active fault (bits).
    pub active_faults: u8,
    /// The plant has crashed.
    pub crashed: bool,
    /// In ground contact.
    pub on_ground: bool,
    /// Servos in standby after a command timeout (bits).
    pub standby: u8,
    /// Hardware servos whose feedback stopped (bits; `PS_HwSilent`, not
    /// one of [`PlantStatus::SIGNALS`]: older DBCs lack it).
    pub hw_silent: u8,
    /// The plant runs a HIL bench (`PS_Hil`; `None` without the signal or
    /// before the first status).
    pub hil: Option<bool>,
}

impl PlantStatus {
    /// The message.
    pub const MESSAGE: &'static str = "PLANT_STATUS";
    /// Its signals, in field order.
    pub const SIGNALS: [&'static str; 5] = [
        "PS_SimTime",
        "PS_ActiveFaults",
        "PS_Crashed",
        "PS_OnGround",
        "PS_Standby",
    ];

    /// Its layout in `db`.
    pub fn layout(db: &Database) -> Result<Layout<5>, DbcError> {
        Layout::find(db, Self::MESSAGE, Self::SIGNALS)
    }

    /// Signal values, in [`Self::SIGNALS`] order.
    pub fn values(&self) -> [f64; 5] {
        [
            self.sim_time,
            f64::from(self.active_faults),
            f64::from(u8::from(self.crashed)),
            f64::from(u8::from(self.on_ground)),
            f64::from(self.standby),
        ]
    }

    /// From decoded signal values.
    pub fn from_values(v: [f64; 5]) -> Self {
        Self {
            sim_time: v[0],
            active_faults: v[1] as u8,
            crashed: v[2] > 0.5,
            on_ground: v[3] > 0.5,
            standby: v[4] as u8,
            hw_silent: 0,
            hil: None,
        }
    }
}

/// The gateway's status (`GW_STATUS`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GatewayStatus {
    /// 0 mission, 1 stabilized, 2 failsafe.
    pub mode: u8,
    /// The actuator path is armed.
    pub armed: bool,
    /// The failsafe cause (0: none).
    pub failsafe_cause: u8,
    /// Which adaptive laws are on (bits: pitch angle, roll angle, p, q, r).
    pub rcac_enabled: u8,
    /// Phase of flight.
    pub phase: u8,
    /// Surfaces flagged by the actuator monitor (bits, bus order).
    pub faulty_surfaces: u8,
    /// Overruns of the control loop (saturates at 65535).
    pub loop_overruns: u64,
    /// E2E errors received (saturates at 65535).
    pub e2e_errors: u64,
}

impl GatewayStatus {
    /// The message.
    pub const MESSAGE: &'static str = "GW_STATUS";
    /// Its signals, in field order.
    pub const SIGNALS: [&'static str; 8] = [
        "GW_Mode",
        "GW_Armed",
        "GW_FailsafeCause",
        "GW_RcacEnabled",
        "GW_Phase",
        "GW_FaultySurfaces",
        "GW_LoopOverruns",
        "GW_E2eErrors",
    ];

    /// Its layout in `db`.
    pub fn layout(db: &Database) -> Result<Layout<8>, DbcError> {
        Layout::find(db, Self::MESSAGE, Self::SIGNALS)
    }

    /// Signal values, in [`Self::SIGNALS`] order.
    pub fn values(&self) -> [f64; 8] {
        [
            f64::from(self.mode),
            f64::from(u8::from(self.armed)),
            f64::from(self.failsafe_cause),
            f64::from(self.rcac_enabled),
            f64::from(self.phase),
            f64::from(self.faulty_surfaces),
            self.loop_overruns.min(65_535) as f64,
            self.e2e_errors.min(65_535) as f64,
        ]
    }
}

/// The gateway's attitude setpoints and mission state (`GW_SETPOINTS`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GatewaySetpoints {
    /// Bank setpoint (rad).
    pub roll_sp: f64,
    /// Elevation setpoint (rad).
    pub pitch_sp: f64,
    /// Mission leg (saturates at 15).
    pub leg: u8,
    /// Phase of flight.
    pub phase: u8,
}

impl GatewaySetpoints {
    /// The message.
    pub const MESSAGE: &'static str = "GW_SETPOINTS";
    /// Its signals, in field order.
    pub const SIGNALS: [&'static str; 4] = ["GWS_RollSp", "GWS_PitchSp", "GWS_Leg", "GWS_Phase"];

    /// Its layout in `db`.
    pub fn layout(db: &Database) -> Result<Layout<4>, DbcError> {
        Layout::find(db, Self::MESSAGE, Self::SIGNALS)
    }

    /// Signal values, in [`Self::SIGNALS`] order.
    pub fn values(&self) -> [f64; 4] {
        [
            self.roll_sp,
            self.pitch_sp,
            f64::from(self.leg.min(15)),
            f64::from(self.phase),
        ]
    }

    /// From decoded signal values.
    pub fn from_values(v: [f64; 4]) -> Self {
        Self {
            roll_sp: v[0],
            pitch_sp: v[1],
            leg: v[2] as u8,
            phase: v[3] as u8,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bench_database_has_every_typed_frame() {
        let db = dbc::bench_database().expect("bench db");
        let ps = PlantStatus::layout(&db).expect("PLANT_STATUS");
        GatewayStatus::layout(&db).expect("GW_STATUS");
        GatewaySetpoints::layout(&db).expect("GW_SETPOINTS");
        let status = PlantStatus {
            sim_time: 12.5,
            active_faults: 0b101,
            crashed: false,
            on_ground: true,
            standby: 0b10,
            hw_silent: 0,
            hil: None,
        };
        let mut scratch = vec![9.0; db.messages[ps.message].signals.len()];
        ps.fill(&mut scratch, status.values());
        assert_eq!(PlantStatus::from_values(ps.read(&scratch)), status);
        let e = Layout::find(&db, "PLANT_STATUS", ["PS_Nope"]).expect_err("no such signal");
        assert!(e.to_string().contains("PS_Nope"), "{e}");
    }
}
