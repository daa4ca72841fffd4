//! `hil dronecan`: decode DroneCAN frames into transfers (JSON), encode a
//! transfer into frames.

use anyhow::{Result, bail};
use gateway::bus::candump::{LogLine, parse_line};
use gateway::bus::dronecan_tool::{self, Decoder, ServicePart};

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
        /// The fields as JSON, e.g. '{"commands":[{"actuator_id":1,"command_type":1,"command_value":0.1}]}'.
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
            let frames =
                dronecan_tool::encode(&type_name, &json, node_id, transfer_id, priority, service)
                    .map_err(anyhow::Error::msg)?;
            for f in frames {
                println!("{f}");
            }
            Ok(())
        }
    }
}

fn decode(frames: Vec<String>) -> Result<()> {
    let mut d = Decoder::new();
    let mut bad_lines = 0usize;
    let mut one = |line: &str, n: usize, label: &str| {
        let parsed = if line.trim_start().starts_with('(') {
            parse_line(line, label, n).map_err(|e| e.to_string())
        } else {
            dbc::Frame::parse(line.trim())
                .map(|frame| {
                    LogLine::Frame(gateway::bus::port::RxFrame {
                        frame,
                        time: n as f64 * 1e-3,
                    })
                })
                .map_err(|e| format!("{label}:{n}: {e}"))
        };
        match parsed {
            Ok(LogLine::Frame(rx)) => match d.push(&rx.frame, rx.time) {
                Some(Ok(v)) => println!("{v}"),
                Some(Err(e)) => eprintln!("{label}:{n}: transfer skipped: {e}"),
                None => {}
            },
            Ok(LogLine::Nothing) => {}
            Ok(_) => eprintln!("{label}:{n}: not a classic data frame; skipped"),
            Err(e) => {
                bad_lines += 1;
                eprintln!("{e}");
            }
        }
    };
    if frames.is_empty() {
        for (n, line) in std::io::stdin().lines().enumerate() {
            let line = line.map_err(|e| anyhow::anyhow!("reading standard input: {e}"))?;
            one(&line, n + 1, "stdin");
        }
    } else {
        for (n, f) in frames.iter().enumerate() {
            one(f, n + 1, "frame");
        }
    }
    if let Some(s) = dronecan_tool::skipped_summary(d.counters(), d.decode_errors()) {
        eprintln!("skipped: {s}");
    }
    if bad_lines > 0 {
        bail!("{bad_lines} line(s) are not frames");
    }
    Ok(())
}
