//! Subcommands of the `ridegym` command line that live in their own files.

pub mod bench;
pub mod evaluate;
pub mod optimize;
pub mod reproduce;
pub mod robust;
pub mod serve;
pub mod simulate;
pub mod video;

use std::path::PathBuf;

use ridegym_core::road::Road;

/// The default of `--integrator` in every study command (simulate, evaluate, optimize,
/// reproduce): Heun meets the accuracy contract (`accuracy_contract_against_rk4_eighth_ms`)
/// with half RK4's evaluations, and its stability check accepts every suspension of the study's
/// box at 1 ms.
pub const DEFAULT_INTEGRATOR: &str = "heun";

/// `--integrator`: the fixed-step method, spelt as the episode setting `integrator`; a bad
/// value gets the setting's own refusal (its allowed values).
pub use ridegym_study::robust_file::parse_integrator;

/// `--physics-schedule`: `fixed` or `obstacle`, spelt as the episode setting
/// `physics_schedule`; a bad value gets the setting's own refusal (its allowed values).
pub fn parse_physics_schedule(value: &str) -> Result<ridegym_core::sim::PhysicsSchedule, String> {
    serde_json::from_value(serde_json::Value::String(value.into()))
        .map_err(|_| ridegym_core::env::setting_refusal("physics_schedule", value).to_string())
}

/// `--vehicle`: a built-in name (paper, paper-realistic-tyre) or a TOML vehicle file.
pub use ridegym_study::robust_file::load_vehicle;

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

#[cfg(test)]
mod tests {
    use super::*;
    use ridegym_core::sim::Integrator;

    #[test]
    fn integrator_flag_takes_the_setting_values_and_names_the_key_otherwise() {
        assert_eq!(parse_integrator("rk4"), Ok(Integrator::Rk4));
        assert_eq!(parse_integrator("heun"), Ok(Integrator::Heun2));
        assert_eq!(parse_integrator(DEFAULT_INTEGRATOR), Ok(Integrator::Heun2));
        for bad in ["euler", "RK4", "bogacki_shampine3", ""] {
            let e = parse_integrator(bad).unwrap_err();
            assert!(
                e.contains("integrator") && e.contains("one of \"rk4\", \"heun\""),
                "{e}"
            );
        }
    }
}
