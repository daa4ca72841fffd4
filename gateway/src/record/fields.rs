//! The one table of what a flight record logs and publishes: every field
//! with its CSV column, unit, decimals, its ULog topic and its zenoh topic.
//! `timeseries.csv`, `flight.ulg` and the flat zenoh topics (`state`,
//! `setpoints`) are all written from [`FIELDS`]; a field added here
//! appears in each output that names it.
//!
//! "(state)" fields hold [`FlightRecord::state`]: the true state in a
//! lockstep flight, the gateway's measurements in real time.

use std::fmt::Write as _;

use serde_json::{Map, Value, json};

use super::FlightRecord;

/// How a field's value is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A real number, with the field's decimals in the CSV.
    Real,
    /// An integer.
    Integer,
    /// The phase of flight: its name in the CSV and JSON, its number in
    /// the ULog.
    Phase,
    /// The autopilot mode: its name in JSON.
    Mode,
}

/// One logged or published quantity.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Column of `timeseries.csv` (None: not in the CSV).
    pub column: Option<&'static str>,
    /// Decimals in the CSV.
    pub decimals: usize,
    /// How it is written.
    pub kind: Kind,
    /// SI unit ("" for dimensionless).
    pub unit: &'static str,
    /// What it is.
    pub doc: &'static str,
    /// ULog topic and field name (None: not in the ULog).
    pub ulog: Option<(&'static str, &'static str)>,
    /// zenoh topic and JSON key (None: not in a flat zenoh topic).
    pub zenoh: Option<(&'static str, &'static str)>,
    /// Its value in a record.
    pub get: fn(&FlightRecord) -> f64,
}

/// Every field, in CSV column order (fields outside the CSV last).
pub static FIELDS: &[Field] = &[
    Field {
        column: Some("t"),
        decimals: 3,
        kind: Kind::Real,
        unit: "s",
        doc: "time",
        ulog: None,
        zenoh: None,
        get: |r| r.t,
    },
    Field {
        column: Some("phase"),
        decimals: 0,
        kind: Kind::Phase,
        unit: "",
        doc: "phase of flight",
        ulog: Some(("hil_status", "phase")),
        zenoh: Some(("setpoints", "phase")),
        get: |r| f64::from(r.telemetry.phase as u8),
    },
    Field {
        column: Some("leg"),
        decimals: 0,
        kind: Kind::Integer,
        unit: "",
        doc: "mission leg",
        ulog: Some(("hil_status", "leg")),
        zenoh: Some(("setpoints", "leg")),
        get: |r| f64::from(r.telemetry.leg),
    },
    Field {
        column: Some("north"),
        decimals: 3,
        kind: Kind::Real,
        unit: "m",
        doc: "position north (state)",
        ulog: None,
        zenoh: Some(("state", "north")),
        get: |r| r.state().pos[0],
    },
    Field {
        column: Some("east"),
        decimals: 3,
        kind: Kind::Real,
        unit: "m",
        doc: "position east (state)",
        ulog: None,
        zenoh: Some(("state", "east")),
        get: |r| r.state().pos[1],
    },
    Field {
        column: Some("alt"),
        decimals: 3,
        kind: Kind::Real,
        unit: "m",
        doc: "altitude above the field (state)",
        ulog: None,
        zenoh: Some(("state", "altitude")),
        get: |r| r.state().pos[2],
    },
    Field {
        column: Some("va"),
        decimals: 3,
        kind: Kind::Real,
        unit: "m/s",
        doc: "true airspeed (state)",
        ulog: None,
        zenoh: Some(("state", "airspeed")),
        get: |r| r.state().airspeed,
    },
    Field {
        column: Some("roll"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "bank (state)",
        ulog: None,
        zenoh: Some(("state", "roll")),
        get: |r| r.state().roll,
    },
    Field {
        column: Some("roll_sp"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "bank setpoint",
        ulog: None,
        zenoh: Some(("setpoints", "roll_sp")),
        get: |r| r.telemetry.roll_sp,
    },
    Field {
        column: Some("pitch"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "elevation (state)",
        ulog: None,
        zenoh: Some(("state", "pitch")),
        get: |r| r.state().pitch,
    },
    Field {
        column: Some("pitch_sp"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "elevation setpoint",
        ulog: None,
        zenoh: Some(("setpoints", "pitch_sp")),
        get: |r| r.telemetry.pitch_sp,
    },
    Field {
        column: Some("yaw"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "yaw, from north (state)",
        ulog: None,
        zenoh: Some(("state", "yaw")),
        get: |r| r.state().yaw,
    },
    Field {
        column: Some("p"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "roll rate (measured)",
        ulog: None,
        zenoh: Some(("state", "p")),
        get: |r| r.telemetry.rates.p,
    },
    Field {
        column: Some("p_sp"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "roll-rate setpoint",
        ulog: None,
        zenoh: Some(("setpoints", "p_sp")),
        get: |r| r.telemetry.rate_sp.p,
    },
    Field {
        column: Some("q"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "pitch rate (measured)",
        ulog: None,
        zenoh: Some(("state", "q")),
        get: |r| r.telemetry.rates.q,
    },
    Field {
        column: Some("q_sp"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "pitch-rate setpoint",
        ulog: None,
        zenoh: Some(("setpoints", "q_sp")),
        get: |r| r.telemetry.rate_sp.q,
    },
    Field {
        column: Some("r"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "yaw rate (measured)",
        ulog: None,
        zenoh: Some(("state", "r")),
        get: |r| r.telemetry.rates.r,
    },
    Field {
        column: Some("r_sp"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "yaw-rate setpoint",
        ulog: None,
        zenoh: Some(("setpoints", "r_sp")),
        get: |r| r.telemetry.rate_sp.r,
    },
    Field {
        column: Some("theta_roll"),
        decimals: 6,
        kind: Kind::Real,
        unit: "1/s",
        doc: "θ of u_Φ",
        ulog: Some(("rcac_status", "theta_roll")),
        zenoh: None,
        get: |r| r.telemetry.rcac_roll.theta[0],
    },
    Field {
        column: Some("theta_pitch"),
        decimals: 6,
        kind: Kind::Real,
        unit: "1/s",
        doc: "θ of u_Θ",
        ulog: Some(("rcac_status", "theta_pitch")),
        zenoh: None,
        get: |r| r.telemetry.rcac_pitch.theta[0],
    },
    Field {
        column: Some("u_roll"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "u_Φ",
        ulog: Some(("rcac_status", "u_roll")),
        zenoh: None,
        get: |r| r.telemetry.rcac_roll.u,
    },
    Field {
        column: Some("u_pitch"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "u_Θ",
        ulog: Some(("rcac_status", "u_pitch")),
        zenoh: None,
        get: |r| r.telemetry.rcac_pitch.u,
    },
    Field {
        column: Some("u_p"),
        decimals: 5,
        kind: Kind::Real,
        unit: "",
        doc: "u_ω roll",
        ulog: Some(("rcac_status", "u_p")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[0].u,
    },
    Field {
        column: Some("u_q"),
        decimals: 5,
        kind: Kind::Real,
        unit: "",
        doc: "u_ω pitch",
        ulog: Some(("rcac_status", "u_q")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[1].u,
    },
    Field {
        column: Some("u_r"),
        decimals: 5,
        kind: Kind::Real,
        unit: "",
        doc: "u_ω yaw",
        ulog: Some(("rcac_status", "u_r")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[2].u,
    },
    Field {
        column: Some("k_roll"),
        decimals: 4,
        kind: Kind::Real,
        unit: "1/s",
        doc: "fixed bank gain",
        ulog: Some(("rcac_status", "k_roll")),
        zenoh: None,
        get: |r| r.telemetry.k_roll,
    },
    Field {
        column: Some("k_pitch"),
        decimals: 4,
        kind: Kind::Real,
        unit: "1/s",
        doc: "fixed elevation gain",
        ulog: Some(("rcac_status", "k_pitch")),
        zenoh: None,
        get: |r| r.telemetry.k_pitch,
    },
    Field {
        column: Some("cmd_la"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "left aileron command",
        ulog: Some(("hil_servos", "cmd_left_aileron")),
        zenoh: None,
        get: |r| r.telemetry.actuators.left_aileron,
    },
    Field {
        column: Some("cmd_ra"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "right aileron command",
        ulog: Some(("hil_servos", "cmd_right_aileron")),
        zenoh: None,
        get: |r| r.telemetry.actuators.right_aileron,
    },
    Field {
        column: Some("cmd_el"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "elevator command",
        ulog: Some(("hil_servos", "cmd_elevator")),
        zenoh: None,
        get: |r| r.telemetry.actuators.elevator,
    },
    Field {
        column: Some("cmd_ru"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "rudder command",
        ulog: Some(("hil_servos", "cmd_rudder")),
        zenoh: None,
        get: |r| r.telemetry.actuators.rudder,
    },
    Field {
        column: Some("throttle"),
        decimals: 4,
        kind: Kind::Real,
        unit: "",
        doc: "throttle command (0..1)",
        ulog: Some(("hil_servos", "throttle")),
        zenoh: None,
        get: |r| r.telemetry.actuators.throttle,
    },
    Field {
        column: Some("pos_la"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "left aileron position (state)",
        ulog: Some(("hil_servos", "pos_left_aileron")),
        zenoh: None,
        get: |r| r.state().surfaces[0],
    },
    Field {
        column: Some("pos_ra"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "right aileron position (state)",
        ulog: Some(("hil_servos", "pos_right_aileron")),
        zenoh: None,
        get: |r| r.state().surfaces[1],
    },
    Field {
        column: Some("pos_el"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "elevator position (state)",
        ulog: Some(("hil_servos", "pos_elevator")),
        zenoh: None,
        get: |r| r.state().surfaces[2],
    },
    Field {
        column: Some("pos_ru"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad",
        doc: "rudder position (state)",
        ulog: Some(("hil_servos", "pos_rudder")),
        zenoh: None,
        get: |r| r.state().surfaces[3],
    },
    Field {
        column: Some("path_error"),
        decimals: 3,
        kind: Kind::Real,
        unit: "m",
        doc: "distance to the path",
        ulog: Some(("hil_status", "path_error")),
        zenoh: Some(("state", "path_error")),
        get: |r| r.path_error,
    },
    Field {
        column: Some("theta_p_e"),
        decimals: 6,
        kind: Kind::Real,
        unit: "",
        doc: "θ of u_ω,p on the rate error",
        ulog: Some(("rcac_status", "theta_p_e")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[0].theta[0],
    },
    Field {
        column: Some("theta_p_g"),
        decimals: 6,
        kind: Kind::Real,
        unit: "",
        doc: "θ of u_ω,p on γ",
        ulog: Some(("rcac_status", "theta_p_g")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[0].theta[1],
    },
    Field {
        column: Some("theta_q_e"),
        decimals: 6,
        kind: Kind::Real,
        unit: "",
        doc: "θ of u_ω,q on the rate error",
        ulog: Some(("rcac_status", "theta_q_e")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[1].theta[0],
    },
    Field {
        column: Some("theta_q_g"),
        decimals: 6,
        kind: Kind::Real,
        unit: "",
        doc: "θ of u_ω,q on γ",
        ulog: Some(("rcac_status", "theta_q_g")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[1].theta[1],
    },
    Field {
        column: Some("theta_r_e"),
        decimals: 6,
        kind: Kind::Real,
        unit: "",
        doc: "θ of u_ω,r on the rate error",
        ulog: Some(("rcac_status", "theta_r_e")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[2].theta[0],
    },
    Field {
        column: Some("theta_r_g"),
        decimals: 6,
        kind: Kind::Real,
        unit: "",
        doc: "θ of u_ω,r on γ",
        ulog: Some(("rcac_status", "theta_r_g")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[2].theta[1],
    },
    Field {
        column: Some("trace_p_roll_rate"),
        decimals: 4,
        kind: Kind::Real,
        unit: "",
        doc: "trace P of u_ω,p",
        ulog: Some(("rcac_status", "trace_p_roll_rate")),
        zenoh: None,
        get: |r| r.telemetry.rcac_rate[0].trace_p,
    },
    Field {
        column: Some("trace_p_roll"),
        decimals: 4,
        kind: Kind::Real,
        unit: "",
        doc: "trace P of u_Φ",
        ulog: Some(("rcac_status", "trace_p_roll")),
        zenoh: None,
        get: |r| r.telemetry.rcac_roll.trace_p,
    },
    Field {
        column: Some("trace_p_pitch"),
        decimals: 4,
        kind: Kind::Real,
        unit: "",
        doc: "trace P of u_Θ",
        ulog: Some(("rcac_status", "trace_p_pitch")),
        zenoh: None,
        get: |r| r.telemetry.rcac_pitch.trace_p,
    },
    Field {
        column: Some("p_true"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "true roll rate (NaN without a simulator)",
        ulog: None,
        zenoh: None,
        get: |r| r.true_rates()[0],
    },
    Field {
        column: Some("q_true"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "true pitch rate",
        ulog: None,
        zenoh: None,
        get: |r| r.true_rates()[1],
    },
    Field {
        column: Some("r_true"),
        decimals: 5,
        kind: Kind::Real,
        unit: "rad/s",
        doc: "true yaw rate",
        ulog: None,
        zenoh: None,
        get: |r| r.true_rates()[2],
    },
    Field {
        column: None,
        decimals: 0,
        kind: Kind::Real,
        unit: "m",
        doc: "altitude setpoint",
        ulog: Some(("hil_status", "altitude_sp")),
        zenoh: Some(("setpoints", "altitude_sp")),
        get: |r| r.telemetry.altitude_sp,
    },
    Field {
        column: None,
        decimals: 0,
        kind: Kind::Real,
        unit: "m/s",
        doc: "airspeed setpoint",
        ulog: Some(("hil_status", "airspeed_sp")),
        zenoh: Some(("setpoints", "airspeed_sp")),
        get: |r| r.telemetry.airspeed_sp,
    },
    Field {
        column: None,
        decimals: 0,
        kind: Kind::Mode,
        unit: "",
        doc: "autopilot mode",
        ulog: None,
        zenoh: Some(("setpoints", "mode")),
        get: |r| r.telemetry.mode as u8 as f64,
    },
];

/// This project's own ULog topics (after PX4's, see [`crate::out::ulog`]),
/// in the order their formats are written.
pub const ULOG_TOPICS: [&str; 3] = ["rcac_status", "hil_status", "hil_servos"];

/// The fields of ULog topic `topic`, in table order, with their names.
pub fn ulog_fields(topic: &str) -> impl Iterator<Item = (&'static str, &'static Field)> + '_ {
    FIELDS
        .iter()
        .filter_map(move |f| f.ulog.filter(|(t, _)| *t == topic).map(|(_, k)| (k, f)))
}

/// A column's name in `timeseries.csv`: the field's column and its unit
/// (`roll_rad`, `va_m_s`, `p_rad_s`, `k_roll_per_s`; dimensionless
/// columns bare).
pub fn csv_column(f: &Field) -> Option<String> {
    let c = f.column?;
    Some(match f.unit {
        "" => c.to_string(),
        "1/s" => format!("{c}_per_s"),
        u => format!("{c}_{}", u.replace('/', "_")),
    })
}

/// The header line of `timeseries.csv` (no newline).
pub fn csv_header() -> String {
    let cols: Vec<String> = FIELDS.iter().filter_map(csv_column).collect();
    cols.join(",")
}

/// Appends one `timeseries.csv` row (with its newline).
pub fn csv_row(out: &mut String, r: &FlightRecord) {
    let mut first = true;
    for f in FIELDS.iter().filter(|f| f.column.is_some()) {
        if !first {
            out.push(',');
        }
        first = false;
        let v = (f.get)(r);
        let _ = match f.kind {
            Kind::Real => write!(out, "{:.*}", f.decimals, v),
            Kind::Integer => write!(out, "{}", v as i64),
            Kind::Phase => write!(out, "{}", name_of(&json!(r.telemetry.phase))),
            Kind::Mode => write!(out, "{}", name_of(&json!(r.telemetry.mode))),
        };
    }
    out.push('\n');
}

fn name_of(v: &Value) -> &str {
    v.as_str().unwrap_or_default()
}

/// The JSON body of flat zenoh topic `topic` (empty when no field names
/// it).
pub fn zenoh_body(topic: &str, r: &FlightRecord) -> Map<String, Value> {
    let mut m = Map::new();
    for f in FIELDS {
        let Some((t, key)) = f.zenoh else { continue };
        if t != topic {
            continue;
        }
        let v = match f.kind {
            Kind::Real => json!((f.get)(r)),
            Kind::Integer => json!((f.get)(r) as i64),
            Kind::Phase => json!(r.telemetry.phase),
            Kind::Mode => json!(r.telemetry.mode),
        };
        m.insert(key.to_string(), v);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_columns_carry_their_units_and_the_yaw() {
        let h = csv_header();
        let cols: Vec<&str> = h.split(',').collect();
        for c in [
            "t_s", "phase", "leg", "north_m", "va_m_s", "roll_rad", "yaw_rad", "p_rad_s",
        ] {
            assert!(cols.contains(&c), "{c} in {h}");
        }
        assert!(cols.contains(&"k_roll_per_s"), "{h}");
        assert!(!cols.iter().any(|c| c.contains('/')), "{h}");
    }

    #[test]
    fn every_output_name_is_unique_and_every_ulog_topic_listed() {
        let mut cols: Vec<&str> = FIELDS.iter().filter_map(|f| f.column).collect();
        let n = cols.len();
        cols.sort_unstable();
        cols.dedup();
        assert_eq!(cols.len(), n, "duplicate CSV column");
        for f in FIELDS {
            if let Some((t, _)) = f.ulog {
                assert!(ULOG_TOPICS.contains(&t), "{t} not in ULOG_TOPICS");
            }
        }
        for t in ULOG_TOPICS {
            let mut keys: Vec<&str> = ulog_fields(t).map(|(k, _)| k).collect();
            let n = keys.len();
            keys.sort_unstable();
            keys.dedup();
            assert_eq!(keys.len(), n, "duplicate field in {t}");
            assert!(n > 0, "{t} is empty");
        }
    }
}
