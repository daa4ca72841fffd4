//! The crate's single error type.

use thiserror::Error;

/// Errors from loading or configuring the plant.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlantError {
    /// An airframe or plant parameter is missing a physical meaning.
    #[error("invalid parameter `{field}` = {value}: {reason}")]
    InvalidParam {
        /// Dotted field path.
        field: String,
        /// The value found.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// The airframe file is not valid TOML or lacks a field.
    #[error("airframe file {path}: {message}")]
    Toml {
        /// The file (or `<string>`).
        path: String,
        /// The parser's message (names the missing or unknown field).
        message: String,
    },
    /// The airframe file cannot be read.
    #[error("cannot read airframe file {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        message: String,
    },
    /// A fault specification does not follow the grammar.
    #[error("bad fault spec `{spec}`: {reason}\n{grammar}", grammar = crate::faults::FAULT_GRAMMAR)]
    FaultSpec {
        /// The spec as given.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// A wind specification does not follow the grammar.
    #[error("bad wind spec `{spec}`: {reason}\n{grammar}", grammar = crate::wind::WIND_GRAMMAR)]
    WindSpec {
        /// The spec as given.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// The trim solver did not converge.
    #[error("trim did not converge: {0}")]
    Trim(String),
}

pub(crate) fn check(field: &str, v: f64, ok: bool, reason: &'static str) -> Result<(), PlantError> {
    if v.is_finite() && ok {
        Ok(())
    } else {
        Err(PlantError::InvalidParam {
            field: field.into(),
            value: v,
            reason,
        })
    }
}
