//! A classic CAN frame and its candump text form (`ID#HEX`).

use std::fmt;

use crate::error::DbcError;

/// A classic CAN data frame (at most 8 data bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Frame {
    /// 11- or 29-bit identifier.
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Number of data bytes (0..=8).
    pub len: u8,
    /// Data (bytes past `len` are zero).
    pub data: [u8; 8],
}

impl Frame {
    /// A frame with the given bytes (at most 8 are used).
    pub fn new(id: u32, extended: bool, bytes: &[u8]) -> Self {
        let n = bytes.len().min(8);
        let mut data = [0; 8];
        data[..n].copy_from_slice(&bytes[..n]);
        Self {
            id,
            extended,
            len: n as u8,
            data,
        }
    }

    /// The data bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// Parses `ID#HEX` (candump syntax) or a whole `candump -L` line
    /// `(sec.usec) iface ID#HEX`. Three hex digits make a standard ID,
    /// eight an extended one.
    pub fn parse(text: &str) -> Result<Self, DbcError> {
        let bad = |reason: &str| DbcError::FrameSyntax {
            text: text.to_string(),
            reason: reason.to_string(),
        };
        let token = text
            .split_whitespace()
            .find(|t| t.contains('#'))
            .ok_or_else(|| bad("no `#` found"))?;
        let (id_s, data_s) = token.split_once('#').ok_or_else(|| bad("no `#` found"))?;
        if data_s.starts_with('#') {
            return Err(bad("CAN FD frames (##) are not supported"));
        }
        if data_s.starts_with('R') || data_s.starts_with('r') {
            return Err(bad("remote frames (#R) carry no data to decode"));
        }
        let extended = match id_s.len() {
            3 => false,
            8 => true,
            n => {
                return Err(bad(&format!(
                    "the ID must have 3 (standard) or 8 (extended) hex digits, got {n}"
                )));
            }
        };
        // from_str_radix alone would accept a leading `+`.
        if !id_s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad("the ID is not hexadecimal"));
        }
        let id = u32::from_str_radix(id_s, 16).map_err(|_| bad("the ID is not hexadecimal"))?;
        if !extended && id > 0x7FF {
            return Err(bad("a standard ID must be at most 7FF"));
        }
        if extended && id > 0x1FFF_FFFF {
            return Err(bad("an extended ID must be at most 1FFFFFFF"));
        }
        let hex: String = data_s.chars().filter(|c| *c != '.').collect();
        if !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad("the data is not hexadecimal"));
        }
        if !hex.len().is_multiple_of(2) {
            return Err(bad("the data must have an even number of hex digits"));
        }
        if hex.len() > 16 {
            return Err(bad("a classic CAN frame has at most 8 data bytes"));
        }
        let mut data = [0u8; 8];
        for (i, chunk) in hex.as_bytes().chunks(2).enumerate() {
            let s = std::str::from_utf8(chunk).map_err(|_| bad("the data is not hexadecimal"))?;
            data[i] = u8::from_str_radix(s, 16).map_err(|_| bad("the data is not hexadecimal"))?;
        }
        Ok(Self {
            id,
            extended,
            len: (hex.len() / 2) as u8,
            data,
        })
    }
}

impl fmt::Display for Frame {
    /// `ID#HEX`, as candump prints it (3 or 8 ID digits, upper case).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.extended {
            write!(f, "{:08X}#", self.id)?;
        } else {
            write!(f, "{:03X}#", self.id)?;
        }
        for b in self.payload() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_formats_candump_syntax() {
        let f = Frame::parse("123#DEADBEEF").expect("valid");
        assert_eq!(
            (f.id, f.extended, f.payload()),
            (0x123, false, &[0xDE, 0xAD, 0xBE, 0xEF][..])
        );
        assert_eq!(f.to_string(), "123#DEADBEEF");
        let f = Frame::parse("(1436509052.249713) vcan0 1ABCDEF0#0011").expect("valid");
        assert!(f.extended && f.id == 0x1ABC_DEF0 && f.len == 2);
        assert_eq!(f.to_string(), "1ABCDEF0#0011");
        assert_eq!(Frame::parse("7FF#").expect("valid").len, 0);
    }

    #[test]
    fn rejects_malformed_frames() {
        for t in [
            "",
            "123",
            "12#00",
            "800#00",
            "123#0",
            "123#GG",
            "123#001122334455667788",
            "123##1",
            "123#R",
            "2FFFFFFF#00",
        ] {
            let e = Frame::parse(t).expect_err(t).to_string();
            assert!(e.contains("expected ID#HEX"), "{t}: {e}");
        }
    }
}
