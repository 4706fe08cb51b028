//! The robust study's file (`ridegym optimize --robust FILE.toml`, `ridegym.robust.run`):
//! distributions, sample counts, statistic, seeds. Every key is optional (defaults: issue
//! 10's distributions, 40 designs x 100 scenarios, 200 held out, the mean); unknown keys, wrong
//! types and out-of-range values are errors naming the key, its value and the allowed range.
//! Paths in it (`simulation.vehicle`, `simulation.road`) are read as given (relative to the
//! working directory).

use std::path::PathBuf;

use serde::Deserialize;

use ridegym_core::env::setting_refusal;
use ridegym_core::road::RoadConfig;
use ridegym_core::sim::Integrator;
use ridegym_core::vehicle::{BUILTIN_VEHICLES, VehicleConfig};

use super::StudyError;
use super::ZLimit;
use super::robust::{RobustStudy, Statistic};
use super::scenarios::{CargoBed, Interval, ScenarioSpace};

/// An integrator spelt as the episode setting `integrator` (`heun`, `rk4`); a bad value gets
/// the setting's own refusal (its allowed values).
pub fn parse_integrator(value: &str) -> Result<Integrator, String> {
    serde_json::from_value(serde_json::Value::String(value.into()))
        .map_err(|_| setting_refusal("integrator", value).to_string())
}

/// A built-in vehicle by name ([`BUILTIN_VEHICLES`]) or a TOML vehicle file.
pub fn load_vehicle(spec: &str) -> Result<VehicleConfig, String> {
    if BUILTIN_VEHICLES.contains(&spec) {
        return VehicleConfig::builtin(spec).map_err(|e| e.to_string());
    }
    let text = std::fs::read_to_string(spec)
        .map_err(|e| format!("cannot read vehicle file {spec}: {e}"))?;
    VehicleConfig::from_toml_str(&text).map_err(|e| format!("{spec}: {e}"))
}

/// The whole file.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustFile {
    /// `"mean"` (default) or `"quantile"`.
    pub statistic: Option<String>,
    /// The quantile, in [0, 1], with `statistic = "quantile"`.
    pub quantile: Option<f64>,
    /// Displacement limit on the statistic of z_c, m (give this or `z_limit_rel`).
    pub z_limit_m: Option<f64>,
    /// The limit as a fraction of the initial suspension's statistic (default 0.85).
    pub z_limit_rel: Option<f64>,
    /// The design.
    #[serde(default)]
    pub design: DesignSection,
    /// The training scenarios.
    #[serde(default)]
    pub scenarios: ScenarioSection,
    /// The held-out scenarios.
    #[serde(default)]
    pub holdout: HoldoutSection,
    /// The Pareto front.
    #[serde(default)]
    pub pareto: ParetoSection,
    /// The simulations.
    #[serde(default)]
    pub simulation: SimulationSection,
    /// Where the payload sits (default: [`CargoBed::default`]).
    pub cargo_bed: Option<CargoBed>,
    /// The held-out confidence intervals.
    #[serde(default)]
    pub bootstrap: BootstrapSection,
}

/// `[design]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignSection {
    /// Seed of the optimal Latin hypercube (default 2024).
    pub seed: Option<u64>,
    /// Suspensions (default 40).
    pub samples: Option<usize>,
    /// NLPQL starts from the best designs (default 5).
    pub nlpql_starts: Option<usize>,
}

/// `[scenarios]`: the ranges (`{ min, max }`) and the training sample.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSection {
    /// Seed of the training scenarios' Latin hypercube (default 1).
    pub seed: Option<u64>,
    /// Training scenarios (default 100).
    pub count: Option<usize>,
    /// Payload range, kg (default 0-1000).
    pub payload_kg: Option<Interval>,
    /// Speed range, km/h (default 15-45).
    pub speed_kmh: Option<Interval>,
    /// Bump height range, m (default 0.04-0.08).
    pub bump_height_m: Option<Interval>,
    /// Tyre stiffness factor range (default 0.8-1.2).
    pub tyre_stiffness_factor: Option<Interval>,
}

/// `[holdout]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldoutSection {
    /// Seed (default 2; must differ from `scenarios.seed`).
    pub seed: Option<u64>,
    /// Scenarios (default 200).
    pub count: Option<usize>,
}

/// `[pareto]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParetoSection {
    /// Points of the front (default 8; 0 for none).
    pub points: Option<usize>,
}

/// `[simulation]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSection {
    /// `"heun"` (default) or `"rk4"`.
    pub integrator: Option<String>,
    /// Integration step, s (default 0.001).
    pub physics_step_s: Option<f64>,
    /// Simulated-time limit of a run, s (default 60).
    pub time_limit_s: Option<f64>,
    /// Built-in vehicle name or vehicle file (default `paper`).
    pub vehicle: Option<String>,
    /// Road file (default: the paper's five bumps).
    pub road: Option<PathBuf>,
}

/// `[bootstrap]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BootstrapSection {
    /// Resamples (default 2000).
    pub resamples: Option<usize>,
    /// Seed (default 3).
    pub seed: Option<u64>,
    /// Confidence level (default 0.95).
    pub confidence: Option<f64>,
}

fn invalid(name: &str, value: impl ToString, allowed: &str) -> String {
    StudyError::InvalidOption {
        name: name.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
    .to_string()
}

/// Parses a robust-study file (TOML) into a validated study; `threads` is the CLI's.
pub fn study_of_text(text: &str, threads: Option<usize>) -> Result<RobustStudy, String> {
    let file: RobustFile = toml::from_str(text).map_err(|e| format!("robust study file: {e}"))?;
    study_of_file(&file, threads)
}

/// The study a parsed file describes (validated).
pub fn study_of_file(f: &RobustFile, threads: Option<usize>) -> Result<RobustStudy, String> {
    let d = RobustStudy::default();
    let statistic = match (f.statistic.as_deref(), f.quantile) {
        (None | Some("mean"), None) => Statistic::Mean,
        (Some("mean"), Some(q)) => {
            return Err(invalid(
                "quantile",
                q,
                "no quantile with statistic = \"mean\" (set statistic = \"quantile\")",
            ));
        }
        (Some("quantile"), Some(q)) => Statistic::Quantile(q),
        (Some("quantile"), None) => {
            return Err(invalid(
                "quantile",
                "missing",
                "[0, 1] with statistic = \"quantile\"",
            ));
        }
        (None, Some(q)) => Statistic::Quantile(q),
        (Some(other), _) => return Err(invalid("statistic", other, "\"mean\" or \"quantile\"")),
    };
    let z_limit = match (f.z_limit_m, f.z_limit_rel) {
        (Some(_), Some(_)) => {
            return Err(invalid(
                "z_limit_m",
                "given with z_limit_rel",
                "one of z_limit_m and z_limit_rel",
            ));
        }
        (Some(m), None) => ZLimit::Absolute(m),
        (None, Some(r)) => ZLimit::RelativeToInitial(r),
        (None, None) => d.z_limit,
    };
    let defaults = ScenarioSpace::default();
    let sp = &f.scenarios;
    let space = ScenarioSpace {
        payload_kg: sp.payload_kg.unwrap_or(defaults.payload_kg),
        speed_kmh: sp.speed_kmh.unwrap_or(defaults.speed_kmh),
        bump_height_m: sp.bump_height_m.unwrap_or(defaults.bump_height_m),
        tyre_stiffness_factor: sp
            .tyre_stiffness_factor
            .unwrap_or(defaults.tyre_stiffness_factor),
    };
    let sim = &f.simulation;
    let integrator = match &sim.integrator {
        Some(i) => parse_integrator(i).map_err(|e| format!("simulation.{e}"))?,
        None => d.integrator,
    };
    let vehicle = match &sim.vehicle {
        Some(v) => load_vehicle(v).map_err(|e| format!("simulation.vehicle: {e}"))?,
        None => d.vehicle.clone(),
    };
    let road = match &sim.road {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| format!("simulation.road: cannot read {}: {e}", p.display()))?;
            toml::from_str::<RoadConfig>(&text)
                .map_err(|e| format!("simulation.road: {}: {}", p.display(), e.message().trim()))?
        }
        None => d.road.clone(),
    };
    let study = RobustStudy {
        design_seed: f.design.seed.unwrap_or(d.design_seed),
        n_designs: f.design.samples.unwrap_or(d.n_designs),
        n_starts: f.design.nlpql_starts.unwrap_or(d.n_starts),
        vehicle,
        road,
        bed: f.cargo_bed.unwrap_or(d.bed),
        space,
        n_scenarios: f.scenarios.count.unwrap_or(d.n_scenarios),
        scenario_seed: f.scenarios.seed.unwrap_or(d.scenario_seed),
        n_holdout: f.holdout.count.unwrap_or(d.n_holdout),
        holdout_seed: f.holdout.seed.unwrap_or(d.holdout_seed),
        statistic,
        z_limit,
        pareto_points: f.pareto.points.unwrap_or(d.pareto_points),
        physics_step_s: sim.physics_step_s.unwrap_or(d.physics_step_s),
        integrator,
        time_limit_s: sim.time_limit_s.unwrap_or(d.time_limit_s),
        threads,
        bootstrap_resamples: f.bootstrap.resamples.unwrap_or(d.bootstrap_resamples),
        bootstrap_seed: f.bootstrap.seed.unwrap_or(d.bootstrap_seed),
        confidence: f.bootstrap.confidence.unwrap_or(d.confidence),
        ..d
    };
    study.validate().map_err(|e| e.to_string())?;
    Ok(study)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        study_of_text(text, None).unwrap_err()
    }

    #[test]
    fn an_empty_file_is_the_default_study() {
        let s = study_of_text("", None).unwrap();
        assert_eq!(s.n_designs, 40);
        assert_eq!(s.statistic, Statistic::Mean);
        assert_eq!(s.space, ScenarioSpace::default());
    }

    #[test]
    fn a_bad_robust_file_names_the_key_its_value_and_the_allowed_range() {
        let e = err("[scenarios]\npayload_kg = { min = 0.0, max = 9000.0 }\n");
        assert!(
            e.contains("scenarios.payload_kg.max") && e.contains("9000") && e.contains("[0, 5000]"),
            "{e}"
        );
        let e = err("statistic = \"quantile\"\nquantile = 1.5\n");
        assert!(
            e.contains("`quantile` = 1.5") && e.contains("[0, 1]"),
            "{e}"
        );
        let e = err("statistic = \"median\"\n");
        assert!(
            e.contains("`statistic` = median") && e.contains("\"mean\" or \"quantile\""),
            "{e}"
        );
        let e = err("[design]\nsamples = 5\n");
        assert!(
            e.contains("`design.samples` = 5") && e.contains("11..=10000"),
            "{e}"
        );
        let e = err("[holdout]\nseed = 1\n");
        assert!(e.contains("`holdout.seed` = 1"), "{e}");
        let e = err("z_limit_m = -0.01\n");
        assert!(
            e.contains("`z_limit_m` = -0.01") && e.contains("> 0"),
            "{e}"
        );
        let e = err("[scenarios]\nspeed_kmh = { min = 40.0, max = 20.0 }\n");
        assert!(
            e.contains("scenarios.speed_kmh.max") && e.contains(">= scenarios.speed_kmh.min"),
            "{e}"
        );
        let e = err("[simulation]\nintegrator = \"euler\"\n");
        assert!(
            e.contains("simulation.") && e.contains("integrator") && e.contains("euler"),
            "{e}"
        );
        // Unknown keys and wrong types: toml's message names the key.
        let e = err("[scenarios]\npaylod_kg = { min = 0.0, max = 1.0 }\n");
        assert!(e.contains("paylod_kg"), "{e}");
        let e = err("[design]\nsamples = \"forty\"\n");
        assert!(e.contains("samples") || e.contains("invalid type"), "{e}");
    }
}
