//! `hil dbc`: inspect the CAN database, decode and encode frames, compute
//! the bus load.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gateway::bus::candump::{LogLine, parse_line};
use gateway::bus::dbc_tool;

/// `hil dbc` options.
#[derive(clap::Args, Debug)]
pub struct DbcArgs {
    /// DBC file (default: the bench database dbc/hil.dbc, embedded).
    #[arg(long, global = true)]
    dbc: Option<PathBuf>,
    #[command(subcommand)]
    cmd: DbcCmd,
}

#[derive(clap::Subcommand, Debug)]
enum DbcCmd {
    /// Messages, signals, cycle times and bus load.
    Show,
    /// Decode ID#HEX (e.g. 123#DEADBEEF, extended IDs with 8 digits) or candump -L lines; prints one JSON object per frame. With no FRAME, reads lines from standard input (`candump -L vcan0 | hil dbc decode`).
    Decode {
        /// The frames; none: read standard input.
        frames: Vec<String>,
    },
    /// Encode MESSAGE SIGNAL=VALUE ...; prints ID#HEX (unset signals 0; counter and CRC filled in unless given). Values outside a signal's range are clamped and reported on stderr.
    Encode {
        /// Message name.
        message: String,
        /// SIGNAL=VALUE assignments (a value may be a value-table name).
        assignments: Vec<String>,
        /// Refuse values outside a signal's range instead of clamping them.
        #[arg(long)]
        strict: bool,
    },
    /// Worst-case bus load from the cycle times, with bit stuffing.
    Busload {
        /// Bit rate in bit/s (classic CAN: 10 000 to 1 000 000; typical 500000 or 1000000).
        #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u32).range(10_000..=1_000_000))]
        bitrate: u32,
    },
}

/// Runs `hil dbc`.
pub fn run(a: DbcArgs) -> Result<()> {
    // A DBC error names its file; the bench database is embedded.
    let db = dbc_tool::open(a.dbc.as_deref()).context("loading the CAN database")?;
    match a.cmd {
        DbcCmd::Show => print!("{}", dbc_tool::show(&db)),
        DbcCmd::Decode { frames } if frames.is_empty() => decode_stdin(&db)?,
        DbcCmd::Decode { frames } => {
            for f in &frames {
                println!("{}", dbc_tool::decode(&db, f)?);
            }
        }
        DbcCmd::Encode {
            message,
            assignments,
            strict,
        } => {
            let (frame, clamped) = dbc_tool::encode(&db, &message, &assignments, strict)?;
            for s in clamped {
                eprintln!("warning: {s} was clamped to its range");
            }
            println!("{frame}");
        }
        DbcCmd::Busload { bitrate } => print!("{}", dbc_tool::busload(&db, bitrate)),
    }
    Ok(())
}

/// Decodes lines from standard input: a bad line is reported and skipped,
/// and the exit status says whether any was bad.
fn decode_stdin(db: &dbc::Database) -> Result<()> {
    let mut bad = 0usize;
    for (n, line) in std::io::stdin().lines().enumerate() {
        let line = line.context("reading standard input")?;
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        if let Ok(LogLine::ErrorFrame | LogLine::FdFrame | LogLine::RemoteFrame) =
            parse_line(&line, "stdin", n + 1)
        {
            eprintln!(
                "stdin:{}: not a classic data frame (error, CAN FD or remote frame); skipped",
                n + 1
            );
            continue;
        }
        match dbc_tool::decode(db, &line) {
            Ok(json) => println!("{json}"),
            Err(e) => {
                bad += 1;
                eprintln!("stdin:{}: {e}", n + 1);
            }
        }
    }
    if bad > 0 {
        bail!("{bad} line(s) could not be decoded");
    }
    Ok(())
}
