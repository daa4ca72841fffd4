//! `hil dbc`: inspect a DBC, decode and encode frames, compute the bus load.

use std::fmt::Write as _;
use std::path::Path;

use dbc::busload::bus_load;
use dbc::signal::{ByteOrder, Mux, ValueKind};
use dbc::{Crc8Variant, Database, DbcError, Frame};

/// The database at `path`, or the embedded bench database.
pub fn open(path: Option<&Path>) -> Result<Database, DbcError> {
    match path {
        Some(p) => Database::load(p),
        None => dbc::bench_database(),
    }
}

/// `hil dbc show`: messages, signals, cycle times, bus load.
pub fn show(db: &Database) -> String {
    let mut s = String::new();
    for m in &db.messages {
        let _ = writeln!(
            s,
            "0x{:0w$X} {} DLC {} {} from {}{}",
            m.id,
            m.name,
            m.dlc,
            m.cycle_ms
                .map(|c| format!("every {c} ms"))
                .unwrap_or_else(|| "event".into()),
            m.transmitter.as_deref().unwrap_or("?"),
            m.e2e
                .map(|e| format!(", E2E data ID 0x{:04X}", e.data_id))
                .unwrap_or_default(),
            w = if m.extended { 8 } else { 3 }
        );
        for sig in &m.signals {
            let order = match sig.byte_order {
                ByteOrder::LittleEndian => "Intel",
                ByteOrder::BigEndian => "Motorola",
            };
            let kind = match sig.kind {
                ValueKind::Unsigned => "unsigned",
                ValueKind::Signed => "signed",
                ValueKind::Float32 => "f32",
                ValueKind::Float64 => "f64",
            };
            let range = match (sig.min, sig.max) {
                (Some(a), Some(b)) => format!(" [{a}, {b}]"),
                _ => String::new(),
            };
            let mux = match sig.mux {
                Mux::Plain => String::new(),
                Mux::Switch => " (multiplexor)".into(),
                Mux::When(v) => format!(" (when mux = {v})"),
            };
            let _ = writeln!(
                s,
                "    {:<18} bit {:>2}|{:<2} {order} {kind} ×{} +{}{range} {}{mux}",
                sig.name, sig.start, sig.size, sig.factor, sig.offset, sig.unit
            );
        }
    }
    let l = bus_load(db, 1_000_000);
    let _ = writeln!(
        s,
        "worst-case bus load: {:.1} % at 1 Mbit/s, {:.1} % at 500 kbit/s",
        l.load * 100.0,
        l.load * 200.0
    );
    s
}

/// `hil dbc decode FRAME`: one JSON object.
pub fn decode(db: &Database, text: &str) -> Result<String, DbcError> {
    let f = Frame::parse(text)?;
    let (m, values) = db.decode_frame(&f)?;
    let mut signals = serde_json::Map::new();
    for (s, v) in m.signals.iter().zip(values) {
        signals.insert(s.name.clone(), signal_json(s, v));
    }
    let mut o = serde_json::Map::new();
    o.insert("id".into(), serde_json::Value::from(f.id));
    o.insert("message".into(), serde_json::Value::from(m.name.clone()));
    o.insert("signals".into(), serde_json::Value::Object(signals));
    if let Some((counter, ok)) = m.e2e_fields(f.payload(), Crc8Variant::SaeJ1850) {
        o.insert(
            "e2e".into(),
            serde_json::json!({ "counter": counter, "crc_ok": ok }),
        );
    }
    Ok(serde_json::Value::Object(o).to_string())
}

/// A decoded value as JSON: an integer where the signal's factor and
/// offset are integers (counters, CRCs, enumerations, as cantools
/// decodes them), else a number; NaN as null.
fn signal_json(s: &dbc::signal::Signal, v: f64) -> serde_json::Value {
    let integral = s.factor.fract() == 0.0 && s.offset.fract() == 0.0 && v.fract() == 0.0;
    if integral && v.abs() < 9.0e15 {
        return serde_json::Value::from(v as i64);
    }
    // A scaled value to the factor's decimals: -11.04, not -11.040000000000001.
    let decimals = if s.factor > 0.0 && s.factor < 1.0 {
        (-s.factor.log10()).ceil().min(12.0) as i32
    } else {
        0
    };
    let scale = 10f64.powi(decimals);
    let rounded = (v * scale).round() / scale;
    let v = if rounded.is_finite() && (rounded - v).abs() <= s.factor.abs() * 1e-6 {
        rounded
    } else {
        v
    };
    serde_json::Number::from_f64(v)
        .map(serde_json::Value::Number)
        .unwrap_or(serde_json::Value::Null)
}

/// `hil dbc encode MESSAGE SIGNAL=VALUE ...`: the frame as `ID#HEX`.
/// Unset signals are 0; counter and CRC are filled in unless given. A value
/// may be a value-table name (e.g. `GW_Mode=failsafe`).
///
/// Returns the frame and the names of the signals whose values were
/// clamped to their ranges; with `strict` a clamp is an error instead. A
/// value that a float signal cannot hold at all is always an error.
pub fn encode(
    db: &Database,
    message: &str,
    assignments: &[String],
    strict: bool,
) -> Result<(String, Vec<String>), DbcError> {
    let m = db
        .by_name(message)
        .ok_or_else(|| DbcError::UnknownMessage(message.to_string()))?;
    let mut values = vec![0.0; m.signals.len()];
    let mut counter = 0u8;
    let mut crc: Option<u64> = None;
    let mut e2e_clamped: Vec<String> = Vec::new();
    for a in assignments {
        let (i, v) = assignment(m, a, strict)?;
        if let Some(e) = m.e2e
            && (e.counter_signal == i || e.crc_signal == i)
        {
            let is_counter = e.counter_signal == i;
            let (c, was_clamped) = e2e_value(&m.signals[i].name, v, is_counter, strict)?;
            if was_clamped {
                e2e_clamped.push(m.signals[i].name.clone());
            }
            if is_counter {
                counter = c as u8;
            } else {
                crc = Some(c);
            }
        }
        values[i] = v;
    }
    let (mut f, report) = m.encode(&values, counter, Crc8Variant::SaeJ1850)?;
    if let (Some(c), Some(e)) = (crc, m.e2e) {
        m.signals[e.crc_signal].put_raw(&mut f.data, c);
    }
    let mut clamped: Vec<String> = m
        .signals
        .iter()
        .enumerate()
        .filter(|(i, _)| *i < 64 && report.clamped & (1 << i) != 0)
        .map(|(_, s)| s.name.clone())
        .collect();
    clamped.extend(e2e_clamped);
    if strict && !clamped.is_empty() {
        return Err(DbcError::OutOfRange {
            signal: clamped.join(", "),
            value: f64::NAN,
            reason: "the value does not fit the signal (it would be clamped)".into(),
        });
    }
    Ok((f.to_string(), clamped))
}

/// One `SIGNAL=VALUE` of message `m`: the signal's index and the value
/// (a number or a value-table name). A value a float32 signal cannot hold
/// is an error; so, with `strict`, is one outside the signal's range.
fn assignment(m: &dbc::Message, a: &str, strict: bool) -> Result<(usize, f64), DbcError> {
    let (name, val) = a.split_once('=').ok_or_else(|| DbcError::OutOfRange {
        signal: a.to_string(),
        value: f64::NAN,
        reason: format!("`{a}` is not an assignment: write SIGNAL=VALUE, e.g. {a}=0"),
    })?;
    let i = m
        .signal_index(name)
        .ok_or_else(|| DbcError::UnknownSignal {
            message: m.name.clone(),
            signal: name.to_string(),
        })?;
    let s = &m.signals[i];
    let out_of_range = |value: f64, reason: String| DbcError::OutOfRange {
        signal: name.to_string(),
        value,
        reason,
    };
    let v: f64 = match val.parse() {
        Ok(v) => v,
        Err(_) => match s.values.iter().find(|(_, d)| d == val) {
            Some((raw, _)) => *raw as f64 * s.factor + s.offset,
            None => {
                return Err(out_of_range(
                    f64::NAN,
                    format!("`{val}` is neither a number nor a value-table name"),
                ));
            }
        },
    };
    if s.kind == ValueKind::Float32
        && v.is_finite()
        && ((v - s.offset) / s.factor).abs() > f64::from(f32::MAX)
    {
        return Err(out_of_range(
            v,
            format!("value {v} overflows the float32 signal"),
        ));
    }
    if strict {
        let lo = s.min.unwrap_or(f64::NEG_INFINITY);
        let hi = s.max.unwrap_or(f64::INFINITY);
        if !(lo..=hi).contains(&v) {
            return Err(out_of_range(
                v,
                format!("value {v} is outside the signal's range [{lo}, {hi}]"),
            ));
        }
    }
    Ok((i, v))
}

/// A value given for the E2E alive counter (0..14) or CRC (0..255): the
/// integer to put in the frame and whether it had to be clamped (an
/// error with `strict`).
fn e2e_value(name: &str, v: f64, is_counter: bool, strict: bool) -> Result<(u64, bool), DbcError> {
    let (hi, what) = if is_counter {
        (14.0, "the E2E alive counter runs 0..14")
    } else {
        (255.0, "the CRC is one byte, 0..255")
    };
    let r = v.round();
    let clamped = !(0.0..=hi).contains(&r) || r != v;
    if clamped && strict {
        return Err(DbcError::OutOfRange {
            signal: name.to_string(),
            value: v,
            reason: format!("value {v} is not an integer in 0..{hi} ({what})"),
        });
    }
    Ok((r.clamp(0.0, hi) as u64, clamped))
}

/// `hil dbc busload`: the table and the total.
pub fn busload(db: &Database, bitrate: u32) -> String {
    let l = bus_load(db, bitrate);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<16} {:>8} {:>6} {:>10}",
        "message", "rate Hz", "bits", "bit/s"
    );
    for m in &l.messages {
        let _ = writeln!(
            s,
            "{:<16} {:>8.1} {:>6} {:>10.0}",
            m.name, m.rate_hz, m.bits, m.bits_per_s
        );
    }
    if !l.event_messages.is_empty() {
        let _ = writeln!(
            s,
            "not counted (no GenMsgCycleTime): {}",
            l.event_messages.join(", ")
        );
    }
    let _ = writeln!(
        s,
        "worst-case bus load at {} bit/s: {:.1} %",
        bitrate,
        l.load * 100.0
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_prints_the_documented_json() {
        let db = open(None).expect("bench db");
        let frame = encode(&db, "SERVO_CMD_LA", &["LA_PosCmd=-12.5".into()], false)
            .expect("encode")
            .0;
        let json: serde_json::Value =
            serde_json::from_str(&decode(&db, &frame).expect("decode")).expect("json");
        assert_eq!(json["id"], 256);
        assert_eq!(json["message"], "SERVO_CMD_LA");
        assert_eq!(json["signals"]["LA_PosCmd"], -12.5);
        assert_eq!(json["e2e"]["crc_ok"], true);
        // Counter and CRC are integers in the JSON, not 66.0.
        let counter = &json["signals"]["LA_Counter"];
        assert!(counter.is_u64(), "counter {counter}");
        let crc = &json["signals"]["LA_CRC"];
        assert!(crc.is_u64(), "crc {crc}");
        assert_eq!(json["e2e"]["counter"], *counter);
        // A scaled value prints to its factor's decimals.
        let f = encode(&db, "SERVO_CMD_LA", &["LA_PosCmd=-11.04".into()], false)
            .expect("encode")
            .0;
        let j: serde_json::Value =
            serde_json::from_str(&decode(&db, &f).expect("decode")).expect("json");
        assert_eq!(j["signals"]["LA_PosCmd"].to_string(), "-11.04");
        let line = format!("(1436509052.249713) vcan0 {frame}");
        assert_eq!(
            decode(&db, &line).expect("candump line"),
            decode(&db, &frame).expect("frame")
        );
    }

    #[test]
    fn errors_are_clear() {
        let db = open(None).expect("bench db");
        assert!(
            decode(&db, "7FE#00")
                .expect_err("unknown")
                .to_string()
                .contains("unknown CAN ID 0x7FE")
        );
        assert!(
            decode(&db, "100#00")
                .expect_err("short")
                .to_string()
                .contains("needs 4 data bytes, got 1")
        );
        assert!(encode(&db, "NOPE", &[], false).is_err());
        assert!(
            encode(&db, "SERVO_CMD_LA", &["Nope=1".into()], false)
                .expect_err("signal")
                .to_string()
                .contains("Nope")
        );
    }

    #[test]
    fn given_counter_and_crc_are_kept_and_value_tables_work() {
        let db = open(None).expect("bench db");
        let f = encode(
            &db,
            "SERVO_CMD_LA",
            &["LA_Counter=9".into(), "LA_CRC=0".into()],
            false,
        )
        .expect("encode")
        .0;
        assert!(f.starts_with("100#0009"), "{f}");
        let g = encode(&db, "GW_STATUS", &["GW_Mode=failsafe".into()], false)
            .expect("encode")
            .0;
        let json: serde_json::Value =
            serde_json::from_str(&decode(&db, &g).expect("decode")).expect("json");
        assert_eq!(json["signals"]["GW_Mode"], 2.0);
    }

    /// Out-of-range values are clamped and reported; `strict` refuses them.
    #[test]
    fn clamped_signals_are_reported_and_strict_refuses_them() {
        let db = open(None).expect("bench db");
        let (f, clamped) =
            encode(&db, "SERVO_CMD_LA", &["LA_PosCmd=45".into()], false).expect("encode");
        assert_eq!(clamped, vec!["LA_PosCmd".to_string()]);
        let json: serde_json::Value =
            serde_json::from_str(&decode(&db, &f).expect("decode")).expect("json");
        assert_eq!(json["signals"]["LA_PosCmd"], 30.0);
        let e = encode(&db, "SERVO_CMD_LA", &["LA_PosCmd=45".into()], true)
            .expect_err("strict")
            .to_string();
        assert!(e.contains("LA_PosCmd") && e.contains("range"), "{e}");
        assert!(
            encode(&db, "SERVO_CMD_LA", &["LA_PosCmd=12".into()], true)
                .expect("in range")
                .1
                .is_empty()
        );
    }

    /// Counter and CRC values out of their ranges are clamped and reported
    /// (they used to wrap silently), and refused with `strict`.
    #[test]
    fn e2e_fields_out_of_range_are_clamped_and_reported() {
        let db = open(None).expect("bench db");
        let (f, clamped) =
            encode(&db, "SERVO_CMD_LA", &["LA_Counter=99".into()], false).expect("encode");
        assert_eq!(clamped, vec!["LA_Counter".to_string()]);
        let json: serde_json::Value =
            serde_json::from_str(&decode(&db, &f).expect("decode")).expect("json");
        assert_eq!(json["e2e"]["counter"], 14);
        assert!(encode(&db, "SERVO_CMD_LA", &["LA_CRC=300".into()], true).is_err());
        assert!(encode(&db, "SERVO_CMD_LA", &["LA_Counter=-1".into()], true).is_err());
    }

    /// A value a float32 signal cannot hold is an error, not +inf.
    #[test]
    fn a_float32_overflow_is_an_error() {
        let text = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A B\n\nBO_ 291 F: 4 A\n SG_ F32 : 0|32@1- (1,0) [0|0] \"\" B\n\nSIG_VALTYPE_ 291 F32 : 1;\n";
        let db = Database::from_str_named(text, "float.dbc").expect("float dbc");
        let e = encode(&db, "F", &["F32=1e39".into()], false)
            .expect_err("overflow")
            .to_string();
        assert!(e.contains("float32"), "{e}");
        assert!(encode(&db, "F", &["F32=3.5".into()], false).is_ok());
    }

    /// `u32::from_str_radix` accepts a leading `+`; frame syntax must not.
    #[test]
    fn a_plus_sign_is_not_hexadecimal() {
        let db = open(None).expect("bench db");
        for bad in ["+10#00000000", "100#+1000000", "100#0000+000"] {
            assert!(decode(&db, bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn show_and_busload_list_every_message() {
        let db = open(None).expect("bench db");
        let s = show(&db);
        for m in &db.messages {
            assert!(s.contains(&m.name));
        }
        assert!(busload(&db, 500_000).contains("55.1 %"));
        assert!(busload(&db, 1_000_000).contains("27.5 %"));
    }
}
