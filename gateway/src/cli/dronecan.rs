//! `hil dronecan`: decode DroneCAN frames into transfers (JSON), encode a
//! transfer into frames.

use std::io::{BufRead, Read};

use anyhow::{Context, Result, bail};
use gateway::bus::candump::{LogLine, parse_line};
use gateway::bus::dronecan_tool::{self, Decoder, ServicePart};
use gateway::bus::port::RxFrame;

/// `hil dronecan` options.
#[derive(clap::Args, Debug)]
pub struct DroneCanArgs {
    #[command(subcommand)]
    cmd: DroneCanCmd,
}

#[derive(clap::Subcommand, Debug)]
enum DroneCanCmd {
    /// Reassemble and decode frames (ID#DATA with 8-digit IDs, or candump -L lines); prints one JSON object per completed transfer. With no FRAME, reads standard input (`candump -L vcan0 | hil dronecan decode`). Bad CRCs, toggle errors, missing start frames and repeated transfer IDs are skipped and counted on stderr.
    Decode {
        /// The frames; none: read standard input.
        frames: Vec<String>,
    },
    /// Encode TYPE with JSON fields (DSDL names; missing fields are 0 or empty); prints the frames, one ID#DATA line each.
    Encode {
        /// Full DSDL type name, e.g. uavcan.equipment.actuator.ArrayCommand.
        #[arg(value_name = "TYPE")]
        type_name: String,
        /// The fields as a JSON object, e.g. '{"commands":[{"actuator_id":1,"command_type":1,"command_value":0.1}]}'; `-` reads it from standard input. A float may be null (NaN); values beyond a field's bit width are saturated, with a warning; values beyond its type (300 for a uint8) are refused.
        json: String,
        /// Source node ID (1..=127).
        #[arg(long, value_parser = clap::value_parser!(u8).range(1..=127))]
        node_id: u8,
        /// Transfer ID (0..=31).
        #[arg(long, value_parser = clap::value_parser!(u8).range(0..=31))]
        transfer_id: u8,
        /// Priority (0 highest .. 31 lowest).
        #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u8).range(0..=31))]
        priority: u8,
        /// A service request to this node ID (services only).
        #[arg(long, value_name = "DEST", conflicts_with = "response", value_parser = clap::value_parser!(u8).range(1..=127))]
        request: Option<u8>,
        /// A service response to this node ID (services only).
        #[arg(long, value_name = "DEST", value_parser = clap::value_parser!(u8).range(1..=127))]
        response: Option<u8>,
    },
}

/// The longest line read (bytes); a longer one is reported, not echoed.
const MAX_LINE: usize = 4096;

/// Runs `hil dronecan`.
pub fn run(a: DroneCanArgs) -> Result<()> {
    match a.cmd {
        DroneCanCmd::Decode { frames } => decode(frames),
        DroneCanCmd::Encode {
            type_name,
            json,
            node_id,
            transfer_id,
            priority,
            request,
            response,
        } => {
            let service = request
                .map(ServicePart::Request)
                .or(response.map(ServicePart::Response));
            let json = if json == "-" {
                let mut s = String::new();
                Read::take(std::io::stdin(), 1 << 20)
                    .read_to_string(&mut s)
                    .context("reading the JSON fields from standard input")?;
                s
            } else {
                json
            };
            let e =
                dronecan_tool::encode(&type_name, &json, node_id, transfer_id, priority, service)
                    .map_err(anyhow::Error::msg)?;
            for s in &e.saturated {
                eprintln!("warning: {s}");
            }
            for f in e.frames {
                println!("{f}");
            }
            Ok(())
        }
    }
}

/// Decodes one line; returns whether it was a frame (or nothing).
fn decode_line(d: &mut Decoder, line: &str, n: usize, label: &str) -> bool {
    let l = line.trim();
    if l.is_empty() || l.starts_with('#') {
        return true;
    }
    let shown: String = l.chars().take(60).flat_map(char::escape_debug).collect();
    let shown = if l.chars().count() > 60 {
        format!("{shown}…")
    } else {
        shown
    };
    let parsed = if l.starts_with('(') {
        parse_line(l, label, n).map_err(|_| ())
    } else {
        dbc::Frame::parse(l)
            .map(|frame| {
                LogLine::Frame(RxFrame {
                    frame,
                    time: n as f64 * 1e-3,
                })
            })
            .map_err(|_| ())
    };
    match parsed {
        Ok(LogLine::Frame(rx)) => {
            match d.push(&rx.frame, rx.time) {
                Some(Ok(v)) => println!("{v}"),
                Some(Err(e)) => eprintln!("{label}:{n}: transfer skipped: {e}"),
                None => {}
            }
            true
        }
        Ok(LogLine::Nothing) => true,
        Ok(_) => {
            eprintln!("{label}:{n}: not a classic data frame; skipped");
            true
        }
        Err(()) => {
            eprintln!(
                "{label}:{n}: not a frame (expected ID#DATA with an 8-digit ID, or a candump -L line): `{shown}`"
            );
            false
        }
    }
}

fn decode(frames: Vec<String>) -> Result<()> {
    let mut d = Decoder::new();
    let mut bad = 0usize;
    if frames.is_empty() {
        let mut input = std::io::stdin().lock();
        let mut buf = Vec::with_capacity(256);
        let mut n = 0;
        loop {
            buf.clear();
            let got = (&mut input)
                .take(MAX_LINE as u64 + 1)
                .read_until(b'\n', &mut buf)
                .context("reading standard input")?;
            if got == 0 {
                break;
            }
            n += 1;
            if buf.len() > MAX_LINE && buf.last() != Some(&b'\n') {
                // skip the rest of an overlong line
                let mut rest = Vec::new();
                loop {
                    rest.clear();
                    let k = (&mut input).take(1 << 16).read_until(b'\n', &mut rest)?;
                    if k == 0 || rest.last() == Some(&b'\n') {
                        break;
                    }
                }
                eprintln!("stdin:{n}: longer than {MAX_LINE} bytes; skipped");
                bad += 1;
                continue;
            }
            let line = String::from_utf8_lossy(&buf);
            bad += usize::from(!decode_line(&mut d, &line, n, "stdin"));
        }
    } else {
        for (n, f) in frames.iter().enumerate() {
            bad += usize::from(!decode_line(&mut d, f, n + 1, "frame"));
        }
    }
    if let Some(s) = d.skipped_summary() {
        eprintln!("skipped: {s}");
    }
    if bad > 0 {
        bail!("{bad} line(s) are not frames");
    }
    Ok(())
}
