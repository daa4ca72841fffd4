//! The crate's single error type.

use thiserror::Error;

/// Everything that can go wrong when configuring the controller.
///
/// A control step itself never fails: it is total over its inputs (non-finite
/// measurements are guarded inside the loops), so only set-up returns errors.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ControllerError {
    /// A parameter is out of its valid range or not finite.
    #[error("invalid parameter `{field}` = {value}: {reason}")]
    InvalidParam {
        /// Dotted path of the field, e.g. `rate.roll.p`.
        field: String,
        /// The offending value.
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },
    /// A parameter lies outside its range.
    #[error("invalid parameter `{field}` = {value}: must be within [{lo}, {hi}]")]
    OutOfRange {
        /// Dotted path of the field, e.g. `alpha_d`.
        field: String,
        /// The offending value.
        value: f64,
        /// Smallest valid value.
        lo: f64,
        /// Largest valid value.
        hi: f64,
    },
    /// The parameter file is not valid TOML or has unknown/mistyped fields.
    #[error("{0}")]
    Toml(String),
    /// The mission is not flyable as written.
    #[error("mission: {0}")]
    Mission(String),
}
