//! The zenoh session every telemetry user opens: peer mode, multicast
//! scouting always off, and only the endpoints asked for.

use crate::error::GatewayError;

/// Builds the zenoh configuration: peer mode, no multicast scouting (also
/// when a configuration file enables it: endpoints are always explicit),
/// and exactly the given endpoints. With no `listen` endpoint the session
/// listens nowhere (zenoh's own default would listen on every interface),
/// unless a configuration file names its own.
pub fn zenoh_config(
    config_file: Option<&std::path::Path>,
    listen: &[String],
    connect: &[String],
) -> Result<zenoh::Config, GatewayError> {
    let mut c = match config_file {
        Some(p) => zenoh::Config::from_file(p)
            .map_err(|e| GatewayError::zenoh(format!("config {}", p.display()), e, ""))?,
        None => zenoh::Config::default(),
    };
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    c.insert_json5("mode", "\"peer\"")
        .map_err(|e| GatewayError::zenoh("config", e, ""))?;
    c.insert_json5("scouting/multicast/enabled", "false")
        .map_err(|e| GatewayError::zenoh("config", e, ""))?;
    if !listen.is_empty() || config_file.is_none() {
        c.insert_json5("listen/endpoints", &list(listen))
            .map_err(|e| GatewayError::zenoh("config", e, ""))?;
    }
    if !connect.is_empty() {
        c.insert_json5("connect/endpoints", &list(connect))
            .map_err(|e| GatewayError::zenoh("config", e, ""))?;
    }
    Ok(c)
}
