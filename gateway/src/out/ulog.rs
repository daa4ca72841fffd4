//! PX4 ULog files of a flight's telemetry, written from the public ULog
//! specification (little endian): a 16-byte header (magic `ULog` 0x01 0x12
//! 0x35, version 1, start timestamp in µs), the flag-bits message `B`,
//! `I` info messages, one `F` format per topic, then `A` (add logged
//! message) and `D` (data) messages. A reader of the same specification
//! checks what the writer produced.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::GatewayError;
use crate::record::{FlightRecord, fields};

const MAGIC: [u8; 7] = [0x55, 0x4C, 0x6F, 0x67, 0x01, 0x12, 0x35];

fn msg(out: &mut Vec<u8>, kind: u8, payload: &[u8]) {
    out.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    out.push(kind);
    out.extend_from_slice(payload);
}

fn info(out: &mut Vec<u8>, key: &str, value: &str) {
    let k = format!("char[{}] {key}", value.len());
    let mut p = vec![k.len() as u8];
    p.extend_from_slice(k.as_bytes());
    p.extend_from_slice(value.as_bytes());
    msg(out, b'I', &p);
}

/// The ULog header, info and format messages, and one `A` message per
/// topic ([`fields::ULOG_TOPICS`], fields from [`fields::FIELDS`]):
/// everything before the first data message.
pub fn header(sys_name: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(1024);
    out.extend_from_slice(&MAGIC);
    out.push(1);
    out.extend_from_slice(&0u64.to_le_bytes());
    let mut flags = vec![0u8; 16];
    flags.extend_from_slice(&[0u8; 24]);
    msg(&mut out, b'B', &flags);
    info(&mut out, "sys_name", sys_name);
    info(&mut out, "ver_sw", env!("CARGO_PKG_VERSION"));
    for t in fields::ULOG_TOPICS {
        let mut f = format!("{t}:uint64_t timestamp;");
        for (key, _) in fields::ulog_fields(t) {
            f.push_str(&format!("float {key};"));
        }
        msg(&mut out, b'F', f.as_bytes());
    }
    for (id, t) in fields::ULOG_TOPICS.iter().enumerate() {
        let mut p = vec![0u8];
        p.extend_from_slice(&(id as u16).to_le_bytes());
        p.extend_from_slice(t.as_bytes());
        msg(&mut out, b'A', &p);
    }
    out
}

/// Appends the data messages of one record (one per topic).
pub fn append_sample(out: &mut Vec<u8>, s: &FlightRecord) {
    let ts = (s.t * 1e6).round().max(0.0) as u64;
    for (id, t) in fields::ULOG_TOPICS.iter().enumerate() {
        let mut p = Vec::with_capacity(2 + 8 + 4 * 16);
        p.extend_from_slice(&(id as u16).to_le_bytes());
        p.extend_from_slice(&ts.to_le_bytes());
        for (_, f) in fields::ulog_fields(t) {
            p.extend_from_slice(&((f.get)(s) as f32).to_le_bytes());
        }
        msg(out, b'D', &p);
    }
}

/// Encodes a flight as ULog bytes.
pub fn encode(samples: &[FlightRecord], sys_name: &str) -> Vec<u8> {
    let mut out = header(sys_name);
    out.reserve(samples.len() * 200);
    for s in samples {
        append_sample(&mut out, s);
    }
    out
}

/// Writes a flight's ULog file.
pub fn write(path: &Path, samples: &[FlightRecord], sys_name: &str) -> Result<(), GatewayError> {
    std::fs::write(path, encode(samples, sys_name)).map_err(|e| GatewayError::io(path, "write", e))
}

/// A parsed ULog file (what the reader understood).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ULogFile {
    /// Header timestamp (µs).
    pub start_us: u64,
    /// `I` messages: key → value bytes as text.
    pub info: BTreeMap<String, String>,
    /// Formats: name → fields (type, name).
    pub formats: BTreeMap<String, Vec<(String, String)>>,
    /// Data per message name: rows of field values (timestamp first).
    pub data: BTreeMap<String, Vec<Vec<f64>>>,
}

fn type_size(t: &str) -> Option<usize> {
    Some(match t {
        "int8_t" | "uint8_t" | "bool" | "char" => 1,
        "int16_t" | "uint16_t" => 2,
        "int32_t" | "uint32_t" | "float" => 4,
        "int64_t" | "uint64_t" | "double" => 8,
        _ => return None,
    })
}

fn read_value(t: &str, b: &[u8]) -> f64 {
    let a = |n: usize| -> [u8; 8] {
        let mut x = [0u8; 8];
        x[..n].copy_from_slice(&b[..n]);
        x
    };
    match t {
        "int8_t" => f64::from(b[0] as i8),
        "uint8_t" | "bool" | "char" => f64::from(b[0]),
        "int16_t" => f64::from(i16::from_le_bytes([b[0], b[1]])),
        "uint16_t" => f64::from(u16::from_le_bytes([b[0], b[1]])),
        "int32_t" => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        "uint32_t" => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        "float" => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        "int64_t" => i64::from_le_bytes(a(8)) as f64,
        "uint64_t" => u64::from_le_bytes(a(8)) as f64,
        "double" => f64::from_le_bytes(a(8)),
        _ => f64::NAN,
    }
}

/// Why ULog bytes could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("ULog: {message}")]
pub struct UlogError {
    /// What is wrong, e.g. "not a ULog file (bad magic)".
    pub message: String,
}

/// Parses ULog bytes (scalar fields; arrays and nested types are rejected).
pub fn parse(bytes: &[u8]) -> Result<ULogFile, UlogError> {
    parse_messages(bytes).map_err(|message| UlogError { message })
}

fn parse_messages(bytes: &[u8]) -> Result<ULogFile, String> {
    if bytes.len() < 16 || bytes[..7] != MAGIC {
        return Err("not a ULog file (bad magic)".into());
    }
    let mut f = ULogFile {
        start_us: u64::from_le_bytes(bytes[8..16].try_into().map_err(|_| "short header")?),
        ..Default::default()
    };
    let mut subs: BTreeMap<u16, String> = BTreeMap::new();
    let mut i = 16;
    let mut first = true;
    while i + 3 <= bytes.len() {
        let size = u16::from_le_bytes([bytes[i], bytes[i + 1]]) as usize;
        let kind = bytes[i + 2];
        let p = bytes
            .get(i + 3..i + 3 + size)
            .ok_or_else(|| format!("message at byte {i} runs past the end"))?;
        if first && kind != b'B' {
            return Err("the flag-bits message must follow the header".into());
        }
        first = false;
        match kind {
            b'B' => {
                if p.len() < 40 {
                    return Err("short flag bits".into());
                }
                if p[8..16].iter().any(|b| *b != 0) {
                    return Err("unknown incompatible flags".into());
                }
            }
            b'I' => {
                let kl = *p.first().ok_or("empty info")? as usize;
                let key = std::str::from_utf8(p.get(1..1 + kl).ok_or("short info key")?)
                    .map_err(|e| e.to_string())?;
                let name = key.split_once(' ').map(|x| x.1).unwrap_or(key).to_string();
                f.info
                    .insert(name, String::from_utf8_lossy(&p[1 + kl..]).into_owned());
            }
            b'F' => {
                let s = std::str::from_utf8(p).map_err(|e| e.to_string())?;
                let (name, rest) = s.split_once(':').ok_or("format without ':'")?;
                let mut fields = Vec::new();
                for fd in rest.split(';').filter(|x| !x.is_empty()) {
                    let (t, n) = fd
                        .split_once(' ')
                        .ok_or_else(|| format!("bad field `{fd}`"))?;
                    if type_size(t).is_none() {
                        return Err(format!("unsupported type `{t}`"));
                    }
                    fields.push((t.to_string(), n.to_string()));
                }
                if fields.first().map(|x| (x.0.as_str(), x.1.as_str()))
                    != Some(("uint64_t", "timestamp"))
                {
                    return Err(format!(
                        "{name}: the first field must be uint64_t timestamp"
                    ));
                }
                f.formats.insert(name.to_string(), fields);
            }
            b'A' => {
                let id = u16::from_le_bytes([
                    *p.get(1).ok_or("short add")?,
                    *p.get(2).ok_or("short add")?,
                ]);
                let name = String::from_utf8_lossy(&p[3..]).into_owned();
                if !f.formats.contains_key(&name) {
                    return Err(format!("subscription to `{name}` without a format"));
                }
                subs.insert(id, name);
            }
            b'D' => {
                let id = u16::from_le_bytes([
                    *p.first().ok_or("short data")?,
                    *p.get(1).ok_or("short data")?,
                ]);
                let name = subs
                    .get(&id)
                    .ok_or_else(|| format!("data for unknown msg_id {id}"))?;
                let fields = &f.formats[name];
                let mut row = Vec::with_capacity(fields.len());
                let mut o = 2;
                for (t, _) in fields {
                    let n = type_size(t).unwrap_or(0);
                    let b = p
                        .get(o..o + n)
                        .ok_or_else(|| format!("{name}: data shorter than its format"))?;
                    row.push(read_value(t, b));
                    o += n;
                }
                f.data.entry(name.clone()).or_default().push(row);
            }
            _ => {} // other message types are skipped, as the spec allows
        }
        i += 3 + size;
    }
    Ok(f)
}
