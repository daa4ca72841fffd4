//! The gateway library's error type.

use thiserror::Error;

/// Errors of the gateway library.
#[derive(Debug, Error)]
pub enum GatewayError {
    /// Controller configuration.
    #[error(transparent)]
    Controller(#[from] controller::ControllerError),
    /// Plant configuration.
    #[error(transparent)]
    Plant(#[from] plant_sim::PlantError),
    /// CAN database or bus map.
    #[error(transparent)]
    Dbc(#[from] dbc::DbcError),
    /// Writing outputs.
    #[error("{path}: {message}")]
    Output {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
}
