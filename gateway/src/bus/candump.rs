//! CAN traffic logs in `candump -L` format (`(sec.usec) iface ID#DATA`,
//! replayable with `canplayer -I FILE`): writing and parsing lines.
//! Replaying a log into metrics is [`crate::sim::replay`].

use std::fmt::Write as _;
use std::path::Path;

use dbc::Frame;

use crate::bus::port::RxFrame;
use crate::error::GatewayError;

/// Appends one `candump -L` line for `f` on interface `iface`.
pub fn append_line(s: &mut String, f: &RxFrame, iface: &str) {
    let t = f.time.max(0.0);
    let sec = t.floor() as u64;
    let usec = ((t - t.floor()) * 1e6).round().min(999_999.0) as u64;
    let _ = writeln!(s, "({sec:010}.{usec:06}) {iface} {}", f.frame);
}

/// Writes frames as a candump log on interface `iface`.
pub fn write(path: &Path, frames: &[RxFrame], iface: &str) -> Result<(), GatewayError> {
    let mut s = String::with_capacity(frames.len() * 40);
    for f in frames {
        append_line(&mut s, f, iface);
    }
    std::fs::write(path, s).map_err(|e| GatewayError::io(path, "write", e))
}

/// How one candump line was read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LogLine {
    /// A classic data frame.
    Frame(RxFrame),
    /// A line without a frame (blank or a comment).
    Nothing,
    /// An error frame (`candump -e`: the ID carries CAN_ERR_FLAG).
    ErrorFrame,
    /// A CAN FD frame (`ID##FLAGS DATA`).
    FdFrame,
    /// A remote frame (`ID#R`).
    RemoteFrame,
}

/// Reads one candump line (`n` is its 1-based number, for errors).
pub fn parse_line(line: &str, file: &str, n: usize) -> Result<LogLine, GatewayError> {
    let l = line.trim();
    if l.is_empty() || l.starts_with('#') {
        return Ok(LogLine::Nothing);
    }
    let bad = |message: String| GatewayError::LogSyntax {
        file: file.to_string(),
        line: n,
        message,
    };
    let t = l
        .strip_prefix('(')
        .and_then(|r| r.split_once(')'))
        .and_then(|(ts, _)| ts.parse::<f64>().ok())
        .filter(|t| t.is_finite())
        .ok_or_else(|| bad(format!("expected `(sec.usec) iface ID#DATA`, got `{l}`")))?;
    if let Some((id, data)) = l.split_whitespace().find_map(|t| t.split_once('#')) {
        if data.starts_with('#') {
            return Ok(LogLine::FdFrame);
        }
        if data.starts_with(['R', 'r']) {
            return Ok(LogLine::RemoteFrame);
        }
        // CAN_ERR_FLAG (0x20000000) in an 8-digit ID marks an error frame.
        if id.len() == 8 && u32::from_str_radix(id, 16).is_ok_and(|v| v & 0x2000_0000 != 0) {
            return Ok(LogLine::ErrorFrame);
        }
    }
    let frame = Frame::parse(l).map_err(|e| bad(e.to_string()))?;
    Ok(LogLine::Frame(RxFrame { frame, time: t }))
}

/// Parses a whole candump log; an unparseable line is an error naming it.
/// Error, CAN FD and remote frames are left out.
pub fn parse(text: &str, file: &str) -> Result<Vec<RxFrame>, GatewayError> {
    let mut v = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if let LogLine::Frame(f) = parse_line(line, file, n + 1)? {
            v.push(f);
        }
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_fd_and_remote_lines_are_classified_not_fatal() {
        let l = |s: &str| parse_line(s, "t", 1).expect(s);
        assert_eq!(
            l("(1.0) vcan0 20000004#0000000000000000"),
            LogLine::ErrorFrame
        );
        assert_eq!(l("(1.0) vcan0 123##1DEADBEEF"), LogLine::FdFrame);
        assert_eq!(l("(1.0) vcan0 123#R"), LogLine::RemoteFrame);
        assert_eq!(l("  "), LogLine::Nothing);
        assert!(matches!(l("(1.0) vcan0 123#DEAD"), LogLine::Frame(_)));
        assert!(parse_line("(1.0) vcan0 12#00", "t", 7).is_err());
        assert!(parse_line("(nan) vcan0 123#00", "t", 7).is_err());
    }

    #[test]
    fn log_round_trips() {
        let frames = vec![
            RxFrame {
                frame: Frame::new(0x110, false, &[1, 2, 3, 4, 5, 6, 7, 8]),
                time: 12.345678,
            },
            RxFrame {
                frame: Frame::new(0x1ABC_DEF0, true, &[0xFF]),
                time: 13.0,
            },
        ];
        let dir = std::env::temp_dir().join(format!("hil-candump-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join("t.candump");
        write(&path, &frames, "vcan0").expect("write");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(
            text.lines().next(),
            Some("(0000000012.345678) vcan0 110#0102030405060708")
        );
        let back = parse(&text, "t.candump").expect("parse");
        assert_eq!(back.len(), 2);
        assert_eq!(back[0].frame, frames[0].frame);
        assert_eq!(back[1].frame, frames[1].frame);
        assert!((back[0].time - 12.345678).abs() < 1e-9);
        let e = parse("(1.0) vcan0 123#0\n", "x")
            .expect_err("odd hex")
            .to_string();
        assert!(e.contains("x:1"), "{e}");
    }
}
