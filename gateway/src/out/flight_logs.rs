//! Flight logs streamed while flying, so an interrupted or failed flight
//! leaves everything up to its last second on disk: `timeseries.csv`,
//! `flight.ulg` and `flight.candump`, written through buffers that are
//! flushed every second and synced at the end.
//!
//! [`prepare_out_dir`] runs before a flight: it creates the directory,
//! checks that it is writable, and removes the outputs of an earlier run
//! (a symlink planted in their place is removed, never followed). Files
//! are then created with `O_EXCL`, so nothing pre-planted is written
//! through.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::bus::port::RxFrame;
use crate::error::GatewayError;
use crate::out::ulog::{UlogMeta, UlogWriter};
use crate::record::{FlightRecord, fields};

/// The files a flight may write into its output directory.
pub const OUTPUTS: [&str; 11] = [
    "metrics.json",
    "gateway.json",
    "timeseries.csv",
    "flight.ulg",
    "flight.candump",
    "ground_trace.png",
    "attitude.png",
    "rcac_gains.png",
    "surfaces.png",
    "results.json",
    "report.md",
];

fn err(path: &Path, what: &'static str, e: std::io::Error) -> GatewayError {
    GatewayError::io(path, what, e)
}

/// An exclusive lock on an output directory (`DIR/.hil.lock`, flock):
/// a second run with the same `--out` is refused instead of deleting the
/// logs of the flight still writing there. Released when dropped.
#[derive(Debug)]
pub struct OutDirLock {
    _file: File,
}

/// Creates `dir`, takes its lock and checks that it is writable, touching
/// nothing else in it. Keep the returned lock for as long as the run
/// writes into `dir`.
pub fn lock_out_dir(dir: &Path) -> Result<OutDirLock, GatewayError> {
    if std::fs::metadata(dir).is_ok_and(|m| !m.is_dir()) {
        return Err(err(
            dir,
            "exists and is not a directory",
            std::io::Error::other("choose a directory for --out"),
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| err(dir, "cannot create it", e))?;
    let lock_path = dir.join(".hil.lock");
    let file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(&lock_path)
        .map_err(|e| err(dir, "not writable", e))?;
    // std's try_lock is flock(LOCK_EX | LOCK_NB) on Linux: never blocks.
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            return Err(GatewayError::OutDirBusy {
                path: dir.to_path_buf(),
            });
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(err(dir, "cannot lock it", e)),
    }
    let probe = dir.join(format!(".hil-write-test-{}", std::process::id()));
    match OpenOptions::new().write(true).create_new(true).open(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
        }
        Err(e) => return Err(err(dir, "not writable", e)),
    }
    Ok(OutDirLock { _file: file })
}

/// Creates `dir`, takes its lock, checks that it is writable and removes
/// stale outputs of an earlier run, before any flying. Keep the returned
/// lock for as long as the run writes into `dir`.
pub fn prepare_out_dir(dir: &Path) -> Result<OutDirLock, GatewayError> {
    let lock = lock_out_dir(dir)?;
    for name in OUTPUTS {
        let p = dir.join(name);
        // symlink_metadata does not follow a link: a planted symlink is
        // removed itself, its target untouched.
        if let Ok(m) = std::fs::symlink_metadata(&p) {
            if m.is_dir() {
                return Err(err(
                    &p,
                    "is a directory where an output file belongs",
                    std::io::Error::other("move it away or choose another --out"),
                ));
            }
            std::fs::remove_file(&p).map_err(|e| err(&p, "cannot remove this stale output", e))?;
        }
    }
    Ok(lock)
}

/// Creates a new file; fails if anything (a file or a symlink) is there.
pub fn create_new(path: &Path) -> Result<BufWriter<File>, GatewayError> {
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .map(|f| BufWriter::with_capacity(1 << 16, f))
        .map_err(|e| err(path, "cannot create it", e))
}

/// The streaming writers of one flight.
pub struct FlightLogs {
    dir: PathBuf,
    csv: BufWriter<File>,
    ulog: BufWriter<File>,
    ulog_writer: UlogWriter,
    candump: Option<BufWriter<File>>,
    iface: String,
    text: String,
    bytes: Vec<u8>,
    last_flush: Instant,
    /// Records written to the CSV and the ULog.
    pub samples: u64,
    /// Frames written to the candump log.
    pub frames: u64,
}

impl FlightLogs {
    /// Creates the logs in `dir` (prepared with [`prepare_out_dir`]); the
    /// candump log only when `candump_iface` names the interface to log.
    pub fn create(
        dir: &Path,
        ulog_meta: UlogMeta,
        candump_iface: Option<&str>,
    ) -> Result<Self, GatewayError> {
        let mut csv = create_new(&dir.join("timeseries.csv"))?;
        writeln!(csv, "{}", fields::csv_header())
            .map_err(|e| err(&dir.join("timeseries.csv"), "write", e))?;
        let mut ulog = create_new(&dir.join("flight.ulg"))?;
        let ulog_writer = UlogWriter::new(ulog_meta);
        ulog.write_all(&ulog_writer.header())
            .map_err(|e| err(&dir.join("flight.ulg"), "write", e))?;
        let candump = match candump_iface {
            Some(_) => Some(create_new(&dir.join("flight.candump"))?),
            None => None,
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            csv,
            ulog,
            ulog_writer,
            candump,
            iface: candump_iface.unwrap_or("vcan0").to_string(),
            text: String::with_capacity(4096),
            bytes: Vec::with_capacity(4096),
            last_flush: Instant::now(),
            samples: 0,
            frames: 0,
        })
    }

    /// Appends one sample to the CSV and the ULog (every topic).
    pub fn sample(&mut self, s: &FlightRecord) -> Result<(), GatewayError> {
        self.step(s, true)
    }

    /// One control step of a flight streamed at the control rate: the
    /// ULog's control-rate topics every step; with `sample` (the record
    /// rate) the CSV row and the ULog's other topics too.
    pub fn step(&mut self, s: &FlightRecord, sample: bool) -> Result<(), GatewayError> {
        if sample {
            self.text.clear();
            fields::csv_row(&mut self.text, s);
            self.csv
                .write_all(self.text.as_bytes())
                .map_err(|e| err(&self.dir.join("timeseries.csv"), "write", e))?;
        }
        self.bytes.clear();
        self.ulog_writer.step(&mut self.bytes, s, sample);
        self.ulog
            .write_all(&self.bytes)
            .map_err(|e| err(&self.dir.join("flight.ulg"), "write", e))?;
        if !sample {
            return Ok(());
        }
        self.samples += 1;
        self.flush_if_due()
    }

    /// Appends frames to the candump log (if there is one).
    pub fn frames(&mut self, frames: &[RxFrame]) -> Result<(), GatewayError> {
        let Some(c) = self.candump.as_mut() else {
            return Ok(());
        };
        self.text.clear();
        for f in frames {
            crate::bus::candump::append_line(&mut self.text, f, &self.iface);
        }
        c.write_all(self.text.as_bytes())
            .map_err(|e| err(&self.dir.join("flight.candump"), "write", e))?;
        self.frames += frames.len() as u64;
        Ok(())
    }

    /// Flushes the buffers if a second has passed since the last flush.
    pub fn flush_if_due(&mut self) -> Result<(), GatewayError> {
        if self.last_flush.elapsed() >= Duration::from_secs(1) {
            self.flush()?;
        }
        Ok(())
    }

    /// Flushes every buffer to the kernel.
    pub fn flush(&mut self) -> Result<(), GatewayError> {
        self.last_flush = Instant::now();
        self.csv
            .flush()
            .map_err(|e| err(&self.dir.join("timeseries.csv"), "write", e))?;
        self.ulog
            .flush()
            .map_err(|e| err(&self.dir.join("flight.ulg"), "write", e))?;
        if let Some(c) = self.candump.as_mut() {
            c.flush()
                .map_err(|e| err(&self.dir.join("flight.candump"), "write", e))?;
        }
        Ok(())
    }

    /// Flushes and syncs every file (the end of a flight, also an
    /// interrupted one).
    pub fn finish(mut self) -> Result<(), GatewayError> {
        self.flush()?;
        let sync = |w: &BufWriter<File>, name: &str| {
            w.get_ref()
                .sync_all()
                .map_err(|e| err(&self.dir.join(name), "write", e))
        };
        sync(&self.csv, "timeseries.csv")?;
        sync(&self.ulog, "flight.ulg")?;
        if let Some(c) = &self.candump {
            sync(c, "flight.candump")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_meta() -> UlogMeta {
        let home = controller::GeoPoint {
            lat: 47.0,
            lon: 8.0,
            alt_amsl: 400.0,
        };
        UlogMeta::new("t", home, controller::AutopilotParams::default())
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hil-logs-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn stale_outputs_are_removed_and_symlinks_not_followed() {
        let d = dir("stale");
        let _ = std::fs::create_dir_all(&d);
        let _ = std::fs::write(d.join("metrics.json"), "old");
        let target = d.join("victim");
        let _ = std::fs::write(&target, "precious");
        let _ = std::os::unix::fs::symlink(&target, d.join("timeseries.csv"));
        let lock = prepare_out_dir(&d).expect("prepare");
        let e = prepare_out_dir(&d).expect_err("locked by the first run");
        assert!(matches!(e, GatewayError::OutDirBusy { .. }), "{e}");
        assert!(e.to_string().contains("another hil process"), "{e}");
        assert!(!d.join("metrics.json").exists(), "stale file left");
        assert!(std::fs::symlink_metadata(d.join("timeseries.csv")).is_err());
        let logs = FlightLogs::create(&d, test_meta(), Some("vcan0")).expect("create");
        logs.finish().expect("finish");
        assert_eq!(
            std::fs::read_to_string(&target).unwrap_or_default(),
            "precious"
        );
        drop(lock);
        assert!(prepare_out_dir(&d).is_ok(), "released with its guard");
    }

    #[test]
    fn an_unwritable_directory_is_refused_before_flying() {
        let d = dir("ro");
        let _ = std::fs::create_dir_all(&d);
        let file = d.join("not-a-dir");
        let _ = std::fs::write(&file, "x");
        let e = prepare_out_dir(&file.join("sub")).expect_err("under a file");
        assert!(e.to_string().contains("cannot create"), "{e}");
    }
}
