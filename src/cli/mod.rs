//! Subcommands of the `ridegym` command line that live in their own files.

pub mod evaluate;
pub mod optimize;
pub mod reproduce;
pub mod serve;
pub mod simulate;

use std::path::PathBuf;

use ridegym_core::road::Road;
use ridegym_core::vehicle::{BUILTIN_VEHICLES, VehicleConfig};

/// `--vehicle`: a built-in name (paper, paper-realistic-tyre) or a TOML vehicle file.
pub fn load_vehicle(spec: &str) -> Result<VehicleConfig, String> {
    if BUILTIN_VEHICLES.contains(&spec) {
        return VehicleConfig::builtin(spec).map_err(|e| e.to_string());
    }
    let text = std::fs::read_to_string(spec)
        .map_err(|e| format!("cannot read vehicle file {spec}: {e}"))?;
    VehicleConfig::from_toml_str(&text).map_err(|e| format!("{spec}: {e}"))
}

/// `--road`: a TOML road file, or the paper's road when none is given.
pub fn load_road(path: &Option<PathBuf>) -> Result<Road, String> {
    match path {
        None => Ok(Road::paper_default()),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| format!("cannot read road file {}: {e}", p.display()))?;
            Road::from_toml_str(&text).map_err(|e| format!("{}: {e}", p.display()))
        }
    }
}
