//! `hil params`: the default autopilot parameters as TOML.

use anyhow::Result;
use controller::AutopilotParams;

/// Prints the defaults (a starting point for `--params`).
pub fn run() -> Result<()> {
    print!("{}", AutopilotParams::default().to_toml_string()?);
    Ok(())
}
