//! The crate's single error type.

use thiserror::Error;

/// Everything that can go wrong loading a DBC, a bus map, or coding a frame.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DbcError {
    /// The DBC text does not parse.
    #[error("{file}:{line}:{column}: DBC syntax error: {message}")]
    Syntax {
        /// File name (or `<string>`).
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser expected.
        message: String,
    },
    /// The DBC parses but a construct is not valid.
    #[error("{file}: {message}")]
    Invalid {
        /// File name.
        file: String,
        /// What is wrong.
        message: String,
    },
    /// A signal's bit layout is impossible.
    #[error("message {message}: signal {signal}: {reason}")]
    Layout {
        /// Message name.
        message: String,
        /// Signal name.
        signal: String,
        /// What is wrong (overlap, beyond the DLC, …).
        reason: String,
    },
    /// A file cannot be read.
    #[error("cannot read {path}")]
    Io {
        /// The path.
        path: String,
        /// The operating system's error.
        #[source]
        source: IoError,
    },
    /// No message with this ID.
    #[error("unknown CAN ID 0x{id:X}{}", if *.extended { " (extended)" } else { "" })]
    UnknownId {
        /// The ID.
        id: u32,
        /// Extended frame.
        extended: bool,
    },
    /// No message with this name.
    #[error("unknown message `{0}`")]
    UnknownMessage(String),
    /// No signal with this name in the message.
    #[error("message {message} has no signal `{signal}`")]
    UnknownSignal {
        /// Message.
        message: String,
        /// Signal.
        signal: String,
    },
    /// A frame's length does not match the message's DLC.
    #[error("message {message} (0x{id:X}) needs {expected} data bytes, got {got}")]
    WrongLength {
        /// Message name.
        message: String,
        /// CAN ID.
        id: u32,
        /// DLC of the message.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// A value is not finite.
    #[error("signal {signal}: value {value} is not finite")]
    NotFinite {
        /// Signal.
        signal: String,
        /// Value.
        value: f64,
    },
    /// A value is out of its signal's range (with `--strict`), or beyond
    /// what the signal's type can hold at all (a float32 overflow).
    #[error("signal {signal}: {reason}")]
    OutOfRange {
        /// Signal.
        signal: String,
        /// Value.
        value: f64,
        /// What the limit is.
        reason: String,
    },
    /// A frame text (candump syntax) is malformed.
    #[error(
        "bad frame `{text}`: {reason} (expected ID#HEX, e.g. 123#DEADBEEF or 1ABCDEF0#00, or a candump -L line)"
    )]
    FrameSyntax {
        /// The text.
        text: String,
        /// What is wrong.
        reason: String,
    },
    /// The bus map is invalid.
    #[error("bus map {file}: {message}")]
    BusMap {
        /// File.
        file: String,
        /// What is wrong (names the channel, message, signal or unit).
        message: String,
    },
}

/// An I/O error kept as a cause: shared so the error stays `Clone`, and
/// compared by kind and message.
#[derive(Debug, Clone)]
pub struct IoError(pub std::sync::Arc<std::io::Error>);

impl From<std::io::Error> for IoError {
    fn from(e: std::io::Error) -> Self {
        Self(std::sync::Arc::new(e))
    }
}

impl std::fmt::Display for IoError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for IoError {
    // Transparent: the I/O error's own cause, not the I/O error again
    // (its message is this one's Display).
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

impl PartialEq for IoError {
    fn eq(&self, other: &Self) -> bool {
        self.0.kind() == other.0.kind() && self.0.to_string() == other.0.to_string()
    }
}
