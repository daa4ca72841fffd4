//! The gateway library's one error type. Each variant keeps its cause as
//! a `source`, so `anyhow`'s `{:#}` in the binary prints the whole chain.

use std::path::PathBuf;

use thiserror::Error;

/// Errors of the gateway library.
#[derive(Debug, Error)]
pub enum GatewayError {
    /// The autopilot's parameters or mission were refused.
    #[error(transparent)]
    Controller(#[from] controller::ControllerError),
    /// The plant's configuration was refused.
    #[error(transparent)]
    Plant(#[from] plant_sim::PlantError),
    /// The CAN database or bus map could not be loaded or used.
    #[error(transparent)]
    Dbc(#[from] dbc::DbcError),
    /// A command refused to act, and why (e.g. an actuator test with the
    /// ESC armed).
    #[error("refused: {0}")]
    Refused(String),
    /// An airframe profile or mission file was refused.
    #[error(transparent)]
    Profile(#[from] crate::profile::ProfileError),
    /// A ULog file could not be read.
    #[error(transparent)]
    Ulog(#[from] crate::out::ulog::UlogError),
    /// Reading or writing a file or directory failed.
    #[error("{}: {what}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was being done, e.g. "cannot create it".
        what: &'static str,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A report could not be serialised.
    #[error("{}: cannot serialise the report", path.display())]
    Json {
        /// The file being written.
        path: PathBuf,
        /// serde_json's error.
        #[source]
        source: serde_json::Error,
    },
    /// A plot could not be drawn.
    #[error("{}: cannot draw the plot", path.display())]
    Plot {
        /// The PNG being drawn.
        path: PathBuf,
        /// The drawing backend's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Another `hil` process writes into the same output directory.
    #[error(
        "{}: another hil process is writing here (its lock .hil.lock is held); wait for it or choose another --out",
        path.display()
    )]
    OutDirBusy {
        /// The output directory.
        path: PathBuf,
    },
    /// A CAN interface could not be opened.
    #[error("CAN interface {iface}{hint}")]
    CanOpen {
        /// The interface name, e.g. `vcan0`.
        iface: String,
        /// What a user can do about it, e.g. " does not exist; create …"
        /// (may be empty).
        hint: &'static str,
        /// The socket error.
        #[source]
        source: std::io::Error,
    },
    /// zenoh refused to open a session, a publisher or a subscriber.
    #[error("zenoh {what}{hint}")]
    Zenoh {
        /// What was being opened, e.g. "open" or "publisher hil/sim/state".
        what: String,
        /// What a user can do about it (may be empty).
        hint: &'static str,
        /// zenoh's error.
        #[source]
        source: ZenohCause,
    },
    /// The terminal could not be drawn on.
    #[error("terminal: {source}")]
    Terminal {
        /// The terminal's I/O error.
        #[source]
        source: std::io::Error,
    },
    /// `hil monitor` was started without an interactive terminal.
    #[error(
        "hil monitor needs an interactive terminal (stdin and stdout a TTY); subscribe with a zenoh client instead to record telemetry"
    )]
    NotATerminal,
    /// A thread of the process panicked.
    #[error("the {thread} thread panicked: {message}")]
    ThreadPanicked {
        /// Which thread: "logger", "real-time", "telemetry", "sweep worker" …
        thread: &'static str,
        /// The panic's message.
        message: String,
    },
    /// The real-time thread panicked; its logs and run object were still
    /// written.
    #[error(
        "the real-time thread panicked ({message}); logs flushed and the run object written to {}",
        out.display()
    )]
    RealTimePanic {
        /// The panic's message.
        message: String,
        /// Where the logs are.
        out: PathBuf,
    },
    /// A line of a log could not be parsed.
    #[error("{file}:{line}: {message}")]
    LogSyntax {
        /// The log's name (a path, or "stdin").
        file: String,
        /// The 1-based line number.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
    /// A sweep was stopped (by its stop flag) before every run was flown.
    #[error("stopped after {done} of {total} runs")]
    Stopped {
        /// Runs flown to their end.
        done: usize,
        /// Runs in the sweep.
        total: usize,
    },
    /// A MAVLink endpoint is malformed or its socket cannot be opened.
    #[error("MAVLink endpoint `{url}`: {what}")]
    Mavlink {
        /// The endpoint as given, e.g. `udpout:127.0.0.1:14550`.
        url: String,
        /// What is wrong, with the forms accepted.
        what: String,
        /// The socket's error, if any.
        #[source]
        source: Option<std::io::Error>,
    },
    /// A candump log holds no flight to compute metrics from.
    #[error("replay: {0}")]
    NotAFlight(String),
    /// A Monte Carlo campaign file, or a campaign's output, is invalid.
    #[error("{file}: {}{reason}", if field.is_empty() { String::new() } else { format!("{field}: ") })]
    Campaign {
        /// The campaign file or output directory.
        file: String,
        /// The field, e.g. `draws.mass.normal` (empty for the whole file).
        field: String,
        /// What is wrong, with what is accepted.
        reason: String,
    },
}

impl GatewayError {
    /// An I/O error on `path` while doing `what`.
    pub fn io(path: impl Into<PathBuf>, what: &'static str, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            what,
            source,
        }
    }

    /// A zenoh error while opening `what`; `hint` (may be empty) follows
    /// `what` in the message.
    pub fn zenoh(what: impl Into<String>, source: zenoh::Error, hint: &'static str) -> Self {
        Self::Zenoh {
            what: what.into(),
            hint,
            source: ZenohCause(source),
        }
    }

    /// A thread that panicked, with the message of its panic payload.
    pub fn panicked(thread: &'static str, payload: &(dyn std::any::Any + Send)) -> Self {
        Self::ThreadPanicked {
            thread,
            message: panic_message(payload),
        }
    }
}

/// An error and its causes on one line, `outer: cause: cause`, as
/// `anyhow`'s `{:#}` prints them: for the library's own warnings.
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

/// The message of a panic payload (`&str` or `String`), or "unknown panic".
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// zenoh's error as a cause, its message without the source location
/// zenoh appends (" at /…/lib.rs:62."): that says nothing to a user.
#[derive(Debug)]
pub struct ZenohCause(pub zenoh::Error);

impl std::fmt::Display for ZenohCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let text = self.0.to_string();
        f.write_str(text.find(" at /").map_or(text.as_str(), |i| &text[..i]))
    }
}

impl std::error::Error for ZenohCause {}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each error says its part once: the cause's text comes from the
    /// chain, not repeated in the outer message.
    #[test]
    fn the_chain_names_the_file_what_failed_and_the_os_error_once() {
        let e = GatewayError::io(
            "out/fly",
            "cannot create it",
            std::io::Error::from(std::io::ErrorKind::PermissionDenied),
        );
        let text = chain(&e);
        assert!(text.starts_with("out/fly: cannot create it: "), "{text}");
        assert_eq!(text.matches("ermission denied").count(), 1, "{text}");
        assert!(std::error::Error::source(&e).is_some());
    }

    #[test]
    fn a_panic_payload_gives_its_message() {
        let p: Box<dyn std::any::Any + Send> = Box::new("boom");
        assert_eq!(panic_message(p.as_ref()), "boom");
        let p: Box<dyn std::any::Any + Send> = Box::new(String::from("bang"));
        assert_eq!(
            GatewayError::panicked("logger", p.as_ref()).to_string(),
            "the logger thread panicked: bang"
        );
    }
}
