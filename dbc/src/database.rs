//! A DBC loaded at run time and compiled to a codec: every signal's bit
//! layout precomputed, messages indexed by ID and by name. Decoding and
//! encoding a frame allocate nothing.
//!
//! Out-of-range values are **clamped and flagged** on encode rather than
//! rejected: a saturated actuator command is the safe behaviour on a bus
//! that must keep flying, and the flag lets the sender count it.

use std::path::Path;

use serde::Serialize;

use crate::e2e::{Crc8Variant, E2eLayout};
use crate::error::DbcError;
use crate::frame::Frame;
use crate::id_index::IdIndex;
use crate::signal::{ByteOrder, Mux, Signal, ValueKind, layout};

/// A compiled message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Message {
    /// Name.
    pub name: String,
    /// CAN ID (without the extended flag).
    pub id: u32,
    /// 29-bit ID.
    pub extended: bool,
    /// Data length in bytes.
    pub dlc: usize,
    /// Transmitting node.
    pub transmitter: Option<String>,
    /// Cycle time (`GenMsgCycleTime`, ms); None for event messages.
    pub cycle_ms: Option<f64>,
    /// Comment (`CM_ BO_`).
    pub comment: String,
    /// Signals, in DBC order.
    pub signals: Vec<Signal>,
    /// E2E protection, when the message has `E2E_DataID` and a
    /// `*_CRC` / `*_Counter` signal pair.
    pub e2e: Option<E2eLayout>,
    mux_switch: Option<usize>,
}

/// What an encode did besides writing the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EncodeReport {
    /// Bit i set: signal i was clamped to its range.
    pub clamped: u64,
}

impl Message {
    /// Index of a signal by name.
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    /// A signal by name.
    pub fn signal(&self, name: &str) -> Option<&Signal> {
        self.signals.iter().find(|s| s.name == name)
    }

    fn check_len(&self, got: usize) -> Result<(), DbcError> {
        if got != self.dlc {
            return Err(DbcError::WrongLength {
                message: self.name.clone(),
                id: self.id,
                expected: self.dlc,
                got,
            });
        }
        Ok(())
    }

    /// Decodes `data` into `out[i]` = physical value of signal i. Signals
    /// of another multiplexor value decode as NaN. No allocation.
    pub fn decode(&self, data: &[u8], out: &mut [f64]) -> Result<(), DbcError> {
        self.check_len(data.len())?;
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        let (le, be) = (u64::from_le_bytes(buf), u64::from_be_bytes(buf));
        let mux_value = self
            .mux_switch
            .map(|i| self.signals[i].raw_from_words(le, be));
        for (s, o) in self.signals.iter().zip(out.iter_mut()) {
            *o = match s.mux {
                Mux::When(v) if Some(v) != mux_value => f64::NAN,
                _ => s.to_physical(s.raw_from_words(le, be)),
            };
        }
        Ok(())
    }

    /// The raw bits of signal `i` (e.g. a counter) in `data`.
    pub fn raw(&self, data: &[u8], i: usize) -> Option<u64> {
        let s = self.signals.get(i)?;
        let mut buf = [0u8; 8];
        let n = data.len().min(8);
        buf[..n].copy_from_slice(&data[..n]);
        Some(s.raw(&buf))
    }

    /// Encodes `values[i]` (physical) into a frame. Multiplexed signals are
    /// written only when the switch selects them. For an E2E message the
    /// counter is set to `counter` and the CRC computed last (whatever
    /// `values` holds for them). No allocation.
    pub fn encode(
        &self,
        values: &[f64],
        counter: u8,
        variant: Crc8Variant,
    ) -> Result<(Frame, EncodeReport), DbcError> {
        let mut report = EncodeReport::default();
        let mux_value = match self.mux_switch {
            Some(i) => {
                let v = values.get(i).copied().unwrap_or(0.0);
                Some(
                    self.signals[i]
                        .to_raw(if v.is_finite() { v } else { 0.0 })
                        .0,
                )
            }
            None => None,
        };
        let (mut le, mut be) = (0u64, 0u64);
        let (skip_a, skip_b) = match &self.e2e {
            Some(e) => (e.counter_signal, e.crc_signal),
            None => (usize::MAX, usize::MAX),
        };
        for (i, s) in self.signals.iter().enumerate() {
            if i == skip_a || i == skip_b {
                continue;
            }
            if let Mux::When(v) = s.mux
                && Some(v) != mux_value
            {
                continue;
            }
            let v = values.get(i).copied().unwrap_or(0.0);
            if !v.is_finite() {
                return Err(DbcError::NotFinite {
                    signal: s.name.clone(),
                    value: v,
                });
            }
            let (raw, clamped) = s.to_raw(v);
            if clamped && i < 64 {
                report.clamped |= 1 << i;
            }
            s.or_into_words(raw, &mut le, &mut be);
        }
        if let Some(e) = &self.e2e {
            // the codec owns counter and CRC, whatever `values` held for them
            self.signals[e.counter_signal].or_into_words(u64::from(counter % 15), &mut le, &mut be);
        }
        let mut buf = (le | u64::from_le_bytes(be.to_be_bytes())).to_le_bytes();
        if let Some(e) = &self.e2e {
            let crc = e.crc(variant, &buf[..self.dlc]);
            self.signals[e.crc_signal].put_raw(&mut buf, u64::from(crc));
        }
        Ok((
            Frame {
                id: self.id,
                extended: self.extended,
                len: self.dlc as u8,
                data: buf,
            },
            report,
        ))
    }

    /// For an E2E message: (counter, CRC matches).
    pub fn e2e_fields(&self, data: &[u8], variant: Crc8Variant) -> Option<(u8, bool)> {
        let e = self.e2e.as_ref()?;
        let counter = self.raw(data, e.counter_signal)? as u8;
        let crc = self.raw(data, e.crc_signal)? as u8;
        Some((counter, crc == e.crc(variant, data)))
    }
}

/// A compiled database.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Database {
    /// Messages, in DBC order.
    pub messages: Vec<Message>,
    /// Database comment.
    pub comment: String,
    /// The `VERSION` string (may be empty).
    pub version: String,
    #[serde(skip)]
    by_id: IdIndex,
}

/// The largest DBC or bus-map file read (bytes).
const MAX_FILE: u64 = 64 << 20;

/// Reads a regular file of at most [`MAX_FILE`] bytes: a FIFO or a device
/// could block or never end.
pub(crate) fn read_bounded(path: &Path) -> Result<Vec<u8>, DbcError> {
    let io = |e: std::io::Error| DbcError::Io {
        path: path.display().to_string(),
        source: e.into(),
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(io(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file (a directory, FIFO or device)",
        )));
    }
    if meta.len() > MAX_FILE {
        return Err(io(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "larger than 64 MiB: not a DBC",
        )));
    }
    std::fs::read(path).map_err(io)
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rfind('\n')
        .map(|i| before.len() - i)
        .unwrap_or(before.len() + 1);
    (line, col)
}

fn find_line(text: &str, needle: &str) -> Option<(usize, usize)> {
    text.find(needle).map(|off| line_col(text, off))
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

fn attr_number(v: &can_dbc::AttributeValue) -> Option<f64> {
    match *v {
        can_dbc::AttributeValue::Uint(u) => Some(u as f64),
        can_dbc::AttributeValue::Int(i) => Some(i as f64),
        can_dbc::AttributeValue::Double(d) => Some(d),
        can_dbc::AttributeValue::String(_) => None,
    }
}

impl Database {
    /// Loads and compiles a DBC file.
    pub fn load(path: &Path) -> Result<Self, DbcError> {
        let bytes = read_bounded(path)?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let (line, column) = match std::str::from_utf8(e.as_bytes()) {
                Err(u) => line_col(&String::from_utf8_lossy(&e.as_bytes()[..u.valid_up_to()]), u.valid_up_to()),
                Ok(_) => (1, 1),
            };
            DbcError::Syntax {
                file: path.display().to_string(),
                line,
                column,
                message: "the file is not UTF-8 (convert Windows-1252 files with iconv -f cp1252 -t utf-8)".into(),
            }
        })?;
        Self::from_str_named(&text, &path.display().to_string())
    }

    /// Compiles DBC text; `file` names it in errors.
    pub fn from_str_named(text: &str, file: &str) -> Result<Self, DbcError> {
        let dbc = can_dbc::Dbc::try_from(text).map_err(|e| syntax_error(e, file))?;
        let mut messages = Vec::with_capacity(dbc.messages.len());
        let mut by_id = IdIndex::new();
        for m in &dbc.messages {
            let msg = compile_message(&dbc, m, file)?;
            if !by_id.insert(msg.id, msg.extended, messages.len()) {
                let at = find_line(text, &format!("BO_ {} ", m.id.raw()));
                return Err(DbcError::Invalid {
                    file: file.into(),
                    message: format!(
                        "duplicate message ID 0x{:X} ({}){}",
                        msg.id,
                        m.name,
                        at.map(|(l, _)| format!(" at line {l}")).unwrap_or_default()
                    ),
                });
            }
            messages.push(msg);
        }
        let comment = dbc
            .comments
            .iter()
            .find_map(|c| match c {
                can_dbc::Comment::Plain { comment } => Some(comment.clone()),
                _ => None,
            })
            .unwrap_or_default();
        Ok(Self {
            messages,
            comment,
            version: dbc.version.0.clone(),
            by_id,
        })
    }

    /// The message with this ID.
    pub fn by_id(&self, id: u32, extended: bool) -> Option<&Message> {
        self.by_id.get(id, extended).map(|i| &self.messages[i])
    }

    /// Index of the message with this ID (stable for the database's life).
    #[inline]
    pub fn index_of_id(&self, id: u32, extended: bool) -> Option<usize> {
        self.by_id.get(id, extended)
    }

    /// The message with this name.
    pub fn by_name(&self, name: &str) -> Option<&Message> {
        self.messages.iter().find(|m| m.name == name)
    }

    /// The largest number of signals in one message: the size of a value
    /// buffer that fits every message (0 for an empty database).
    pub fn widest_message(&self) -> usize {
        self.messages
            .iter()
            .map(|m| m.signals.len())
            .max()
            .unwrap_or(0)
    }

    /// Index of the message with this name.
    pub fn index_of_name(&self, name: &str) -> Option<usize> {
        self.messages.iter().position(|m| m.name == name)
    }

    /// Decodes a frame to (message, values) — convenience for tools; it
    /// allocates the value vector.
    pub fn decode_frame(&self, f: &Frame) -> Result<(&Message, Vec<f64>), DbcError> {
        let m = self.by_id(f.id, f.extended).ok_or(DbcError::UnknownId {
            id: f.id,
            extended: f.extended,
        })?;
        let mut v = vec![0.0; m.signals.len()];
        m.decode(f.payload(), &mut v)?;
        Ok((m, v))
    }
}

/// The parser's error as a [`DbcError::Syntax`] with line and column.
fn syntax_error(e: can_dbc::DbcError, file: &str) -> DbcError {
    let (line, column, message) = match e {
        can_dbc::DbcError::Pest(pe) => {
            let (line, column) = match pe.line_col {
                pest::error::LineColLocation::Pos(p) => p,
                pest::error::LineColLocation::Span(p, _) => p,
            };
            (line, column, pe.variant.message().to_string())
        }
        other => (0, 0, other.to_string()),
    };
    DbcError::Syntax {
        file: file.into(),
        line,
        column,
        message,
    }
}

/// Compiles one message: its ID and DLC checked, its signals laid out
/// and checked against each other, its cycle time and E2E layout read.
fn compile_message(
    dbc: &can_dbc::Dbc,
    m: &can_dbc::Message,
    file: &str,
) -> Result<Message, DbcError> {
    let (id, extended) = match m.id {
        can_dbc::MessageId::Standard(i) => (u32::from(i), false),
        can_dbc::MessageId::Extended(i) => (i, true),
    };
    let dlc = m.size as usize;
    if dlc > 8 {
        return Err(DbcError::Invalid {
            file: file.into(),
            message: format!(
                "message {} has DLC {dlc}: only classic CAN (≤ 8 bytes) is supported",
                m.name
            ),
        });
    }
    if !extended && id > 0x7FF {
        return Err(DbcError::Invalid {
            file: file.into(),
            message: format!("message {}: standard ID 0x{id:X} > 0x7FF", m.name),
        });
    }
    let mut signals: Vec<Signal> = Vec::with_capacity(m.signals.len());
    let mut mux_switch = None;
    for s in &m.signals {
        let sig = compile_signal(dbc, m, s, dlc, &signals, mux_switch.is_some())?;
        if sig.mux == Mux::Switch {
            mux_switch = Some(signals.len());
        }
        signals.push(sig);
    }
    if mux_switch.is_none() && signals.iter().any(|s| matches!(s.mux, Mux::When(_))) {
        return Err(DbcError::Invalid {
            file: file.into(),
            message: format!("message {} has multiplexed signals but no switch", m.name),
        });
    }
    let cycle_ms = dbc
        .message_attribute(m.id, "GenMsgCycleTime")
        .and_then(attr_number)
        .filter(|c| *c > 0.0);
    let e2e = e2e_layout(dbc, m, &signals, file)?;
    Ok(Message {
        name: m.name.clone(),
        id,
        extended,
        dlc,
        transmitter: m.transmitter.clone(),
        cycle_ms,
        comment: dbc.message_comment(m.id).unwrap_or_default().to_string(),
        signals,
        e2e,
        mux_switch,
    })
}

/// Compiles one signal of message `m` (DLC `dlc`): bit layout, value
/// kind, scaling, range, multiplexing, value table and comment, checked
/// to fit the DLC and not to overlap the signals before it.
fn compile_signal(
    dbc: &can_dbc::Dbc,
    m: &can_dbc::Message,
    s: &can_dbc::Signal,
    dlc: usize,
    signals: &[Signal],
    has_switch: bool,
) -> Result<Signal, DbcError> {
    let bad = |reason: String| DbcError::Layout {
        message: m.name.clone(),
        signal: s.name.clone(),
        reason,
    };
    let order = match s.byte_order {
        can_dbc::ByteOrder::LittleEndian => ByteOrder::LittleEndian,
        can_dbc::ByteOrder::BigEndian => ByteOrder::BigEndian,
    };
    let start = u16::try_from(s.start_bit)
        .map_err(|_| bad(format!("start bit {} out of range", s.start_bit)))?;
    let size = u16::try_from(s.size).map_err(|_| bad(format!("size {} out of range", s.size)))?;
    let (shift, mask) = layout(start, size, order)
        .ok_or_else(|| bad(format!("bits {start}|{size} do not fit in a CAN frame")))?;
    let kind = value_kind(dbc, m, s).map_err(|w| {
        bad(format!(
            "a {w}-bit float signal must be {w} bits wide, is {size}"
        ))
    })?;
    if !(s.factor.is_finite() && s.factor != 0.0 && s.offset.is_finite()) {
        return Err(bad(format!(
            "factor {} / offset {} must be finite and the factor non-zero",
            s.factor, s.offset
        )));
    }
    let (lo, hi) = (numeric(&s.min), numeric(&s.max));
    let (min, max) = if lo == 0.0 && hi == 0.0 {
        (None, None)
    } else {
        (Some(lo), Some(hi))
    };
    let mux = match s.multiplexer_indicator {
        can_dbc::MultiplexIndicator::Plain => Mux::Plain,
        can_dbc::MultiplexIndicator::Multiplexor => Mux::Switch,
        can_dbc::MultiplexIndicator::MultiplexedSignal(v) => Mux::When(v),
        can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(_) => {
            return Err(bad("extended (nested) multiplexing is not supported".into()));
        }
    };
    if mux == Mux::Switch && has_switch {
        return Err(bad("a second multiplexor switch in one message".into()));
    }
    let values = dbc
        .value_descriptions_for_signal(m.id, &s.name)
        .map(|v| v.iter().map(|d| (d.id, d.description.clone())).collect())
        .unwrap_or_default();
    let sig = Signal {
        name: s.name.clone(),
        start,
        size,
        byte_order: order,
        kind,
        factor: s.factor,
        offset: s.offset,
        min,
        max,
        unit: s.unit.clone(),
        mux,
        values,
        comment: dbc
            .signal_comment(m.id, &s.name)
            .unwrap_or_default()
            .to_string(),
        shift,
        mask,
        inv_factor: 1.0 / s.factor,
        lo: match (min, max) {
            (Some(a), Some(b)) if a < b => a,
            _ => f64::NEG_INFINITY,
        },
        hi: match (min, max) {
            (Some(a), Some(b)) if a < b => b,
            _ => f64::INFINITY,
        },
    };
    let dlc_mask = if dlc == 8 {
        u64::MAX
    } else {
        (1u64 << (8 * dlc)) - 1
    };
    if sig.occupancy() & !dlc_mask != 0 {
        return Err(bad(format!(
            "bits {start}|{size} reach beyond the DLC of {dlc} bytes"
        )));
    }
    for o in signals {
        let exclusive = matches!((o.mux, sig.mux), (Mux::When(a), Mux::When(b)) if a != b);
        if !exclusive && o.occupancy() & sig.occupancy() != 0 {
            return Err(bad(format!("overlaps signal {}", o.name)));
        }
    }
    Ok(sig)
}

/// The value kind of signal `s`: signed or unsigned, or a float by the
/// `SIG_VALTYPE_` extension. A float whose width is not its type's is an
/// error carrying the width it should have (32 or 64).
fn value_kind(
    dbc: &can_dbc::Dbc,
    m: &can_dbc::Message,
    s: &can_dbc::Signal,
) -> Result<ValueKind, u16> {
    let mut kind = match s.value_type {
        can_dbc::ValueType::Signed => ValueKind::Signed,
        can_dbc::ValueType::Unsigned => ValueKind::Unsigned,
    };
    if let Some(t) = dbc.extended_value_type_for_signal(m.id, &s.name) {
        kind = match t {
            can_dbc::SignalExtendedValueType::IEEEfloat32Bit => ValueKind::Float32,
            can_dbc::SignalExtendedValueType::IEEEdouble64bit => ValueKind::Float64,
            can_dbc::SignalExtendedValueType::SignedOrUnsignedInteger => kind,
        };
    }
    match kind {
        ValueKind::Float32 if s.size != 32 => Err(32),
        ValueKind::Float64 if s.size != 64 => Err(64),
        _ => Ok(kind),
    }
}

/// The E2E layout of message `m`, if it has an `E2E_DataID` attribute:
/// a one-byte `*_CRC` and a 4-bit `*_Counter` signal are then required.
fn e2e_layout(
    dbc: &can_dbc::Dbc,
    m: &can_dbc::Message,
    signals: &[Signal],
    file: &str,
) -> Result<Option<E2eLayout>, DbcError> {
    let e2e = match dbc
        .message_attribute(m.id, "E2E_DataID")
        .and_then(attr_number)
    {
        Some(did) => {
            let crc = signals.iter().position(|s| s.name.ends_with("_CRC"));
            let cnt = signals.iter().position(|s| s.name.ends_with("_Counter"));
            match (crc, cnt) {
                (Some(c), Some(k)) => {
                    let cs = &signals[c];
                    if cs.size != 8
                        || cs.byte_order != ByteOrder::LittleEndian
                        || !cs.start.is_multiple_of(8)
                    {
                        return Err(DbcError::Layout {
                            message: m.name.clone(),
                            signal: cs.name.clone(),
                            reason: "an E2E CRC must be one whole byte".into(),
                        });
                    }
                    if signals[k].size != 4 {
                        return Err(DbcError::Layout {
                            message: m.name.clone(),
                            signal: signals[k].name.clone(),
                            reason: "an E2E counter must be 4 bits".into(),
                        });
                    }
                    if !(0.0..=65535.0).contains(&did) {
                        return Err(DbcError::Invalid {
                            file: file.into(),
                            message: format!("message {}: E2E_DataID {did} is not 16-bit", m.name),
                        });
                    }
                    Some(E2eLayout {
                        data_id: did as u16,
                        crc_byte: usize::from(cs.start / 8),
                        counter_signal: k,
                        crc_signal: c,
                    })
                }
                _ => {
                    return Err(DbcError::Invalid {
                        file: file.into(),
                        message: format!(
                            "message {} has E2E_DataID but no *_CRC and *_Counter signals",
                            m.name
                        ),
                    });
                }
            }
        }
        None => None,
    };
    Ok(e2e)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINI: &str = r#"VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 291 MIXED: 8 A
 SG_ Intel12 : 4|12@1+ (0.5,-10) [-10|2037.5] "m" B
 SG_ Moto16 : 23|16@0- (1,0) [0|0] "" B
 SG_ Flag : 0|1@1+ (1,0) [0|1] "" B
 SG_ F32 : 32|32@1- (1,0) [0|0] "" B

BO_ 2147483905 EXTMUX: 3 A
 SG_ Sel M : 0|2@1+ (1,0) [0|3] "" B
 SG_ A0 m0 : 8|16@1+ (1,0) [0|0] "" B
 SG_ A1 m1 : 8|8@1- (1,0) [0|0] "" B

SIG_VALTYPE_ 291 F32 : 1;
VAL_ 291 Flag 0 "off" 1 "on" ;
"#;

    #[test]
    fn compiles_intel_motorola_float_mux_and_extended() {
        let db = Database::from_str_named(MINI, "mini.dbc").expect("valid");
        let m = db.by_id(291, false).expect("MIXED");
        assert_eq!(m.signal("F32").map(|s| s.kind), Some(ValueKind::Float32));
        assert_eq!(m.signal("Flag").map(|s| s.values.len()), Some(2));
        let (f, rep) = m
            .encode(&[100.0, -2.0, 1.0, 3.25], 0, Crc8Variant::SaeJ1850)
            .expect("encode");
        assert_eq!(rep.clamped, 0);
        let mut out = [0.0; 4];
        m.decode(f.payload(), &mut out).expect("decode");
        assert_eq!(out, [100.0, -2.0, 1.0, 3.25]);
        // Intel12 raw = (100+10)/0.5 = 220 = 0x0DC at bit 4; Moto16 at byte 2..3 = 0xFFFE
        assert_eq!(f.data[0] & 0xF0, 0xC0);
        assert_eq!(f.data[1], 0x0D);
        assert_eq!((f.data[2], f.data[3]), (0xFF, 0xFE));

        let x = db.by_id(0x101, true).expect("extended");
        let (f, _) = x
            .encode(&[1.0, 999.0, -5.0], 0, Crc8Variant::SaeJ1850)
            .expect("encode");
        let mut out = [0.0; 3];
        x.decode(f.payload(), &mut out).expect("decode");
        assert_eq!(out[0], 1.0);
        assert!(out[1].is_nan());
        assert_eq!(out[2], -5.0);
    }

    #[test]
    fn wrong_length_and_unknown_id_are_errors() {
        let db = Database::from_str_named(MINI, "mini.dbc").expect("valid");
        let m = db.by_id(291, false).expect("MIXED");
        let mut out = [0.0; 4];
        assert!(matches!(
            m.decode(&[0; 3], &mut out),
            Err(DbcError::WrongLength {
                expected: 8,
                got: 3,
                ..
            })
        ));
        assert!(matches!(
            db.decode_frame(&Frame::new(0x7FF, false, &[])),
            Err(DbcError::UnknownId { id: 0x7FF, .. })
        ));
    }

    #[test]
    fn syntax_error_has_line_and_column() {
        let bad = MINI.replace("SG_ Flag : 0|1@1+", "SG_ Flag : 0|1@1*");
        match Database::from_str_named(&bad, "bad.dbc") {
            Err(DbcError::Syntax { line, column, .. }) => {
                assert_eq!(line, 12, "line of the bad signal");
                assert!(column > 1);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn overlapping_signals_name_message_and_signal() {
        let bad = MINI.replace("SG_ Flag : 0|1@1+", "SG_ Flag : 4|1@1+");
        let e = Database::from_str_named(&bad, "bad.dbc").expect_err("overlap");
        assert_eq!(
            e,
            DbcError::Layout {
                message: "MIXED".into(),
                signal: "Flag".into(),
                reason: "overlaps signal Intel12".into()
            }
        );
    }

    #[test]
    fn signal_beyond_dlc_names_message_and_signal() {
        let bad = MINI.replace("BO_ 2147483905 EXTMUX: 3 A", "BO_ 2147483905 EXTMUX: 2 A");
        match Database::from_str_named(&bad, "bad.dbc") {
            Err(DbcError::Layout {
                message,
                signal,
                reason,
            }) => {
                assert_eq!((message.as_str(), signal.as_str()), ("EXTMUX", "A0"));
                assert!(reason.contains("beyond the DLC"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn clamping_is_flagged_and_non_finite_rejected() {
        let db = Database::from_str_named(MINI, "mini.dbc").expect("valid");
        let m = db.by_id(291, false).expect("MIXED");
        let (f, rep) = m
            .encode(&[5000.0, 0.0, 0.0, 0.0], 0, Crc8Variant::SaeJ1850)
            .expect("encode");
        assert_eq!(rep.clamped, 1);
        let mut out = [0.0; 4];
        m.decode(f.payload(), &mut out).expect("decode");
        assert_eq!(out[0], 2037.5);
        assert!(matches!(
            m.encode(&[f64::NAN, 0.0, 0.0, 0.0], 0, Crc8Variant::SaeJ1850),
            Err(DbcError::NotFinite { .. })
        ));
    }
}
