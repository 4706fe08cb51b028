//! # ridegym-study
//!
//! The paper's suspension study (sections 3-4, Algorithm 1, Tables 2-5) on ridegym's vehicle,
//! and the reproduction [`report`] folder; the only baselines crate that draws plots and writes
//! CSV.
//!
//!
//! [`run_study`] does, in order:
//! 1. the optimal Latin hypercube ([`ridegym_optim::doe::optimal_lhs`], ESE on phi_10) of
//!    `n_samples` samples over Table 2's ranges of `k_f` (front torsion-bar stiffness,
//!    N m/rad), `c_f`, `c_r` (front and rear damper coefficients, N s/m), each factor on
//!    `n_samples` equally spaced levels (40 for the paper's 40 samples: Table 2's levels);
//! 2. one simulation per sample (and one at the initial suspension), the constant-speed
//!    driver (zero commanded acceleration: the paper's method A) at `speed_kmh`, in parallel
//!    on a rayon pool of `threads` threads; the responses are the acceleration peak over each
//!    bump (m/s^2), their mean, and the mean displacement peak z_c (m);
//! 3. for every response the linear (eq. 6) and full quadratic (eq. 7) response surfaces,
//!    both with all terms and with the terms chosen by two-at-a-time replacement on PRESS;
//! 4. for each displacement limit (the paper's `0.05 + 0.003` m, and the extra limits of
//!    [`SuspensionStudy::extra_z_limits`]): NLPQL on the quadratic surrogates of the mean peak
//!    (objective) and z_c (constraint) with analytic gradients, from the `n_starts` best
//!    samples (lowest simulated mean peak) and the centre of the box; and the
//!    `levels^3` full factorial on the same surrogates;
//! 5. the `levels^3` full factorial on the true simulation (optional), and the true
//!    simulation at every optimum.
//!
//! Results are deterministic: every simulation is a pure function of its point, results are
//! collected in input order, and nothing random depends on the thread count, so 1 and 2
//! threads give identical [`StudyResult`]s apart from [`StudyResult::timings`].
//!
//! Our model's responses need not behave like the paper's: the report says whether the
//! displacement constraint binds at each optimum, instead of moving the limit silently. On
//! ridegym's paper vehicle at 25 km/h the mean acceleration peak and z_c both grow with c_r
//! (and, weakly, with k_f), where the paper reports opposing trends; z_c stays within about
//! 0.026-0.034 m over the whole box, so the paper's 0.053 m limit never binds and the optimum
//! sits on the bounds. The default extra limit, 0.85 times the initial z_c (about 0.025 m),
//! is one that does bind, to exercise the constrained optimisation.

#![warn(missing_docs)]

mod output;
pub mod pareto;
pub mod report;
pub mod robust;
pub mod robust_file;
mod robust_output;
pub mod scenarios;
mod surrogate;

pub use output::write_study_report;
pub use robust_output::write_robust_report;
pub use surrogate::{
    PredictedPoint, StartRun, SurrogateOptimum, grid_search_surrogate, optimize_surrogate,
};

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::Serialize;
use thiserror::Error;

use ridegym_core::road::Road;
use ridegym_core::sim::{Integrator, SimSettings, Simulation};
use ridegym_core::vehicle::VehicleConfig;
use ridegym_optim::OptimError;
use ridegym_optim::doe::{
    DesignMetrics, EseOptions, EseReport, Factor, full_factorial, optimal_lhs, paper_factors,
};
use ridegym_optim::rsm::{
    FitDiagnostics, RsmModel, SelectionMethod, SelectionOptions, linear_terms, quadratic_terms,
    select_terms,
};

/// Vehicle-file paths of the three design variables, in factor order (k_f, c_f, c_r).
pub const PARAMETER_PATHS: [&str; 3] = [
    "front.torsion_bar_stiffness_n_m_per_rad",
    "front.damper_n_s_per_m",
    "rear.damper_n_s_per_m",
];

/// The paper's displacement limit `z_0 + epsilon = 0.05 + 0.003` m (Algorithm 1).
pub const PAPER_Z_LIMIT_M: f64 = 0.053;

/// The paper's Table 5: (method, k_f N m/rad, c_f N s/m, c_r N s/m).
pub const PAPER_TABLE5: [(&str, f64, f64, f64); 3] = [
    ("Initial parameters", 4901.0, 4400.0, 7400.0),
    ("NLPQL method", 4607.0, 4270.0, 5800.0),
    ("Full-factor method", 4550.0, 4200.0, 5800.0),
];

/// The paper's Table 4: (response, linear R2, linear R2adj, quadratic R2, quadratic R2adj).
pub const PAPER_TABLE4: [(&str, f64, f64, f64, f64); 7] = [
    ("First peak", 0.999, 0.999, 0.999, 0.998),
    ("Second peak", 0.994, 0.994, 0.999, 0.998),
    ("Third peak", 0.973, 0.970, 0.999, 0.998),
    ("Fourth peak", 0.537, 0.484, 0.960, 0.942),
    ("Fifth peak", 0.890, 0.878, 0.995, 0.992),
    ("Average peak", 0.981, 0.979, 0.999, 0.998),
    ("Average displacement", 0.999, 0.999, 0.999, 0.999),
];

/// Bad options, or a step of the study that could not be done.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StudyError {
    /// An option out of its allowed range.
    #[error("invalid option `{name}` = {value} (allowed: {allowed})")]
    InvalidOption {
        /// Option name.
        name: String,
        /// Value given, as text.
        value: String,
        /// Allowed values, as text.
        allowed: String,
    },
    /// Too few samples for the full quadratic surface with a residual degree of freedom.
    #[error(
        "{samples} samples cannot fit the {terms}-term quadratic response surface with a \
         residual degree of freedom: at least {needed} are needed"
    )]
    TooFewSamples {
        /// Samples requested.
        samples: usize,
        /// Terms of the full quadratic surface.
        terms: usize,
        /// Smallest allowed sample count.
        needed: usize,
    },
    /// The design of experiments failed.
    #[error("design of experiments: {0}")]
    Design(OptimError),
    /// A response surface could not be fitted (e.g. a rank-deficient design matrix).
    #[error("response `{response}`, {model} surface: {source}")]
    Fit {
        /// Response name.
        response: String,
        /// Which model (`linear`, `quadratic`, ...).
        model: String,
        /// The fit's error.
        source: Box<OptimError>,
    },
    /// A simulation failed or gave unusable responses.
    #[error("simulation at k_f = {k_f} N m/rad, c_f = {c_f} N s/m, c_r = {c_r} N s/m: {message}")]
    Simulation {
        /// k_f, N m/rad.
        k_f: f64,
        /// c_f, N s/m.
        c_f: f64,
        /// c_r, N s/m.
        c_r: f64,
        /// What went wrong.
        message: String,
    },
    /// NLPQL rejected the problem.
    #[error("NLPQL: {0}")]
    Nlpql(OptimError),
    /// The thread pool could not be built.
    #[error("thread pool: {0}")]
    ThreadPool(String),
    /// Writing a report file failed.
    #[error("writing {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        message: String,
    },
}

impl StudyError {
    fn fit(response: &str, model: &str, source: OptimError) -> Self {
        StudyError::Fit {
            response: response.into(),
            model: model.into(),
            source: Box::new(source),
        }
    }
    fn invalid(name: &str, value: impl ToString, allowed: &str) -> Self {
        StudyError::InvalidOption {
            name: name.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

/// A displacement limit for the constraint `z_c <= limit`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum ZLimit {
    /// A fixed limit, m.
    Absolute(f64),
    /// `factor` times the true z_c of the initial suspension (dimensionless factor).
    RelativeToInitial(f64),
}

impl ZLimit {
    fn resolve(&self, initial_z_c: f64) -> f64 {
        match *self {
            ZLimit::Absolute(m) => m,
            ZLimit::RelativeToInitial(f) => f * initial_z_c,
        }
    }
    /// A one-line description, e.g. `z_c <= 0.0530 m`.
    pub fn label(&self) -> String {
        match *self {
            ZLimit::Absolute(m) => format!("z_c <= {m:.4} m"),
            ZLimit::RelativeToInitial(f) => format!("z_c <= {f} x initial z_c"),
        }
    }
    fn validate(&self, name: &str) -> Result<(), StudyError> {
        let v = match *self {
            ZLimit::Absolute(v) | ZLimit::RelativeToInitial(v) => v,
        };
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(StudyError::invalid(name, v, "finite, > 0"))
        }
    }
}

/// Which quadratic surfaces NLPQL and the surrogate grid search use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub enum SurrogateTerms {
    /// The terms chosen by two-at-a-time replacement (the paper's method).
    #[default]
    TwoAtATime,
    /// All ten terms of eq. (7).
    Full,
}

/// Options of [`run_study`].
#[derive(Debug, Clone)]
pub struct SuspensionStudy {
    /// Seed of the optimal Latin hypercube.
    pub seed: u64,
    /// Samples of the Latin hypercube (the paper: 40), at least 11.
    pub n_samples: usize,
    /// Initial (and, with the constant-speed driver, nominal) speed, km/h (the paper: 25).
    pub speed_kmh: f64,
    /// Integration step, s (default 1 ms).
    pub physics_step_s: f64,
    /// The fixed-step integrator (default RK4; the CLI's default is Heun).
    pub integrator: Integrator,
    /// Simulated-time limit of each run, s.
    pub time_limit_s: f64,
    /// The vehicle; its k_f, c_f, c_r are the initial suspension.
    pub vehicle: VehicleConfig,
    /// The road.
    pub road: Road,
    /// The design variables with their bounds (default: the paper's Table 2); their
    /// `levels` are replaced by `n_samples` for the Latin hypercube.
    pub factors: Vec<Factor>,
    /// Levels per factor of the full factorials (the paper: 10), at least 2.
    pub full_factorial_levels: usize,
    /// Whether to run the full factorial on the true simulation too (`levels^3` runs).
    pub true_full_factorial: bool,
    /// Threads of the simulation pool; `None`: rayon's default (one per CPU).
    pub threads: Option<usize>,
    /// The paper's displacement constraint (default 0.053 m).
    pub z_limit: ZLimit,
    /// Further displacement limits to optimise for (default: 0.85 x the initial z_c, a limit
    /// that binds on our model where the paper's does not; see the module documentation).
    pub extra_z_limits: Vec<ZLimit>,
    /// NLPQL starts taken from the best samples (plus the centre of the box).
    pub n_starts: usize,
    /// Quadratic surrogate used for the optimisation.
    pub surrogate_terms: SurrogateTerms,
    /// Options of the ESE optimisation of the Latin hypercube.
    pub ese: EseOptions,
}

impl Default for SuspensionStudy {
    fn default() -> Self {
        Self {
            seed: 2024,
            n_samples: 40,
            speed_kmh: 25.0,
            physics_step_s: 1e-3,
            integrator: Integrator::Rk4,
            time_limit_s: 60.0,
            vehicle: VehicleConfig::paper_default(),
            road: Road::paper_default(),
            factors: paper_factors(),
            full_factorial_levels: 10,
            true_full_factorial: true,
            threads: None,
            z_limit: ZLimit::Absolute(PAPER_Z_LIMIT_M),
            extra_z_limits: vec![ZLimit::RelativeToInitial(0.85)],
            n_starts: 5,
            surrogate_terms: SurrogateTerms::TwoAtATime,
            ese: EseOptions::default(),
        }
    }
}

/// Smallest sample count: the 10 terms of the full quadratic in 3 factors plus one residual
/// degree of freedom (so that R2adj is defined).
pub const MIN_SAMPLES: usize = 11;

impl SuspensionStudy {
    /// Checks every option; the error names it and its allowed range.
    pub fn validate(&self) -> Result<(), StudyError> {
        if self.factors.len() != 3 {
            return Err(StudyError::invalid(
                "factors",
                self.factors.len(),
                "3 factors (k_f, c_f, c_r)",
            ));
        }
        for f in &self.factors {
            f.validate().map_err(StudyError::Design)?;
        }
        let terms = quadratic_terms(self.factors.len()).len();
        if self.n_samples < terms + 1 {
            return Err(StudyError::TooFewSamples {
                samples: self.n_samples,
                terms,
                needed: terms + 1,
            });
        }
        if self.n_samples > 10_000 {
            return Err(StudyError::invalid(
                "n_samples",
                self.n_samples,
                "11..=10000",
            ));
        }
        if !(self.speed_kmh.is_finite() && self.speed_kmh > 0.0 && self.speed_kmh <= 144.0) {
            return Err(StudyError::invalid("speed_kmh", self.speed_kmh, "(0, 144]"));
        }
        if !(self.time_limit_s.is_finite() && self.time_limit_s > 0.0) {
            return Err(StudyError::invalid(
                "time_limit_s",
                self.time_limit_s,
                "finite, > 0",
            ));
        }
        self.settings().validate().map_err(|e| {
            StudyError::invalid("physics_step_s", self.physics_step_s, &e.to_string())
        })?;
        if !(2..=100).contains(&self.full_factorial_levels) {
            return Err(StudyError::invalid(
                "full_factorial_levels",
                self.full_factorial_levels,
                "2..=100",
            ));
        }
        if self.threads == Some(0) {
            return Err(StudyError::invalid(
                "threads",
                0,
                ">= 1 (or unset for all CPUs)",
            ));
        }
        if self.n_starts == 0 || self.n_starts > self.n_samples {
            return Err(StudyError::invalid(
                "n_starts",
                self.n_starts,
                "1..=n_samples",
            ));
        }
        if self.road.bumps().is_empty() {
            return Err(StudyError::invalid(
                "road",
                "no bumps",
                "a road with at least one bump (the responses are peaks over bumps)",
            ));
        }
        self.z_limit.validate("z_limit")?;
        for z in &self.extra_z_limits {
            z.validate("extra_z_limits")?;
        }
        // The vehicle must accept the box's bounds.
        let mut v = self.vehicle.clone();
        for (k, path) in PARAMETER_PATHS.iter().enumerate() {
            for x in [self.factors[k].lower, self.factors[k].upper] {
                v.set(path, x)
                    .map_err(|e| StudyError::invalid(&self.factors[k].name, x, &e.to_string()))?;
            }
        }
        Ok(())
    }

    fn settings(&self) -> SimSettings {
        SimSettings {
            physics_step_s: self.physics_step_s,
            initial_speed_m_per_s: self.speed_kmh / 3.6,
            integrator: self.integrator,
            ..SimSettings::default()
        }
    }

    /// The study's optimal Latin hypercube: `n_samples` samples, each factor on `n_samples`
    /// equally spaced levels over its bounds (Table 2's 40 levels for 40 samples).
    pub fn design(&self) -> Result<ridegym_optim::doe::EseResult, StudyError> {
        self.validate()?;
        let factors: Vec<Factor> = self
            .factors
            .iter()
            .map(|f| Factor::discrete(f.name.clone(), f.lower, f.upper, self.n_samples))
            .collect::<Result<_, _>>()
            .map_err(StudyError::Design)?;
        optimal_lhs(&factors, self.n_samples, &self.ese, self.seed).map_err(StudyError::Design)
    }

    /// The initial suspension (k_f, c_f, c_r) read from the vehicle.
    pub fn initial_point(&self) -> Vec<f64> {
        vec![
            self.vehicle.front.torsion_bar_stiffness_n_m_per_rad,
            self.vehicle.front.damper_n_s_per_m,
            self.vehicle.rear.damper_n_s_per_m,
        ]
    }

    /// Simulates one suspension point `x = (k_f, c_f, c_r)` with the constant-speed driver.
    pub fn simulate(&self, x: &[f64]) -> Result<TrueResponse, StudyError> {
        simulate_point(
            &self.vehicle,
            &self.road,
            &self.settings(),
            self.time_limit_s,
            x,
        )
    }
}

/// The simulated responses at one point.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TrueResponse {
    /// Acceleration peak over each bump, m/s^2.
    pub accel_peaks: Vec<f64>,
    /// Their mean, m/s^2.
    pub mean_accel_peak: f64,
    /// Displacement peak over each bump, m.
    pub displacement_peaks: Vec<f64>,
    /// Their mean z_c, m.
    pub mean_displacement_peak: f64,
}

impl TrueResponse {
    /// The responses in the order of [`StudyResult::response_names`]: the peaks, the mean
    /// peak, the mean displacement peak.
    pub fn responses(&self) -> Vec<f64> {
        let mut r = self.accel_peaks.clone();
        r.push(self.mean_accel_peak);
        r.push(self.mean_displacement_peak);
        r
    }
}

fn simulate_point(
    vehicle: &VehicleConfig,
    road: &Road,
    settings: &SimSettings,
    time_limit_s: f64,
    x: &[f64],
) -> Result<TrueResponse, StudyError> {
    let err = |message: String| StudyError::Simulation {
        k_f: x.first().copied().unwrap_or(f64::NAN),
        c_f: x.get(1).copied().unwrap_or(f64::NAN),
        c_r: x.get(2).copied().unwrap_or(f64::NAN),
        message,
    };
    if x.len() != 3 {
        return Err(err(format!("expected 3 parameters, got {}", x.len())));
    }
    let mut v = vehicle.clone();
    for (path, &value) in PARAMETER_PATHS.iter().zip(x) {
        v.set(path, value).map_err(|e| err(e.to_string()))?;
    }
    let mut sim = Simulation::new(&v, road, settings).map_err(|e| err(e.to_string()))?;
    // The constant-speed driver: no commanded acceleration (method A).
    let run = sim
        .run(|_| 0.0, 0.1, time_limit_s, 0)
        .map_err(|e| err(e.to_string()))?;
    let s = run.summary;
    if !s.completed {
        return Err(err(format!(
            "the run did not reach the end of the road within {time_limit_s} s"
        )));
    }
    let n = road.bumps().len();
    if n == 0 || s.accel_peaks.len() != n || s.displacement_peaks.len() != n {
        return Err(err(format!(
            "{} acceleration peaks for {n} bumps (a road with bumps is needed)",
            s.accel_peaks.len()
        )));
    }
    let all_finite = s
        .accel_peaks
        .iter()
        .chain(&s.displacement_peaks)
        .chain([&s.mean_accel_peak, &s.mean_displacement_peak])
        .all(|v| v.is_finite());
    if !all_finite {
        return Err(err("non-finite peak".into()));
    }
    Ok(TrueResponse {
        accel_peaks: s.accel_peaks,
        mean_accel_peak: s.mean_accel_peak,
        displacement_peaks: s.displacement_peaks,
        mean_displacement_peak: s.mean_displacement_peak,
    })
}

/// One fitted surface, summarised for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitSummary {
    /// The model (factors, terms, coefficients in the scaled factors).
    pub model: RsmModel,
    /// Term labels, e.g. `k_f*c_r`.
    pub term_labels: Vec<String>,
    /// R2, R2adj, PRESS, predicted R2, RMSE, max error.
    pub diagnostics: FitDiagnostics,
}

impl FitSummary {
    fn new(model: RsmModel) -> Self {
        let names: Vec<&str> = model.factors().iter().map(|f| f.name.as_str()).collect();
        let term_labels = model.terms().iter().map(|t| t.label(&names)).collect();
        let diagnostics = model.diagnostics().clone();
        Self {
            model,
            term_labels,
            diagnostics,
        }
    }
}

/// The four surfaces of one response.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResponseFits {
    /// Response name (e.g. `peak 1`, `mean peak`, `mean displacement`).
    pub response: String,
    /// Linear surface with all terms (eq. 6).
    pub linear: FitSummary,
    /// Full quadratic surface (eq. 7).
    pub quadratic: FitSummary,
    /// Linear candidates, two-at-a-time replacement on PRESS.
    pub linear_selected: FitSummary,
    /// Quadratic candidates, two-at-a-time replacement on PRESS.
    pub quadratic_selected: FitSummary,
}

impl ResponseFits {
    /// The quadratic surface chosen by `terms`.
    pub fn surrogate(&self, terms: SurrogateTerms) -> &RsmModel {
        match terms {
            SurrogateTerms::TwoAtATime => &self.quadratic_selected.model,
            SurrogateTerms::Full => &self.quadratic.model,
        }
    }
}

/// Fits the linear and quadratic surfaces (all terms, and two-at-a-time selection on PRESS)
/// of each response; `responses[r][i]` is response `r` at sample `i` (row `i` of `x`,
/// physical units).
pub fn fit_response_surfaces(
    factors: &[Factor],
    x: &DMatrix<f64>,
    names: &[String],
    responses: &[Vec<f64>],
) -> Result<Vec<ResponseFits>, StudyError> {
    let d = factors.len();
    let (lin, quad) = (linear_terms(d), quadratic_terms(d));
    let sel = SelectionOptions {
        method: SelectionMethod::TwoAtATimeReplacement,
        ..SelectionOptions::default()
    };
    names
        .iter()
        .zip(responses)
        .map(|(name, y)| {
            let fit = |model: &str, terms| {
                RsmModel::fit(factors, x, y, terms).map_err(|e| StudyError::fit(name, model, e))
            };
            let select = |model: &str, terms: &[_]| {
                select_terms(factors, x, y, terms, &sel)
                    .map(|s| s.model)
                    .map_err(|e| StudyError::fit(name, model, e))
            };
            Ok(ResponseFits {
                response: name.clone(),
                linear: FitSummary::new(fit("linear", &lin)?),
                quadratic: FitSummary::new(fit("quadratic", &quad)?),
                linear_selected: FitSummary::new(select("linear two-at-a-time", &lin)?),
                quadratic_selected: FitSummary::new(select("quadratic two-at-a-time", &quad)?),
            })
        })
        .collect()
}

/// A simulated sample: the point and its responses.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampleRecord {
    /// (k_f N m/rad, c_f N s/m, c_r N s/m).
    pub x: Vec<f64>,
    /// The simulated responses.
    pub response: TrueResponse,
}

/// A point checked by the surrogates and by the true simulation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckedPoint {
    /// (k_f N m/rad, c_f N s/m, c_r N s/m).
    pub x: Vec<f64>,
    /// Surrogate's mean acceleration peak, m/s^2.
    pub predicted_mean_peak: f64,
    /// Surrogate's z_c, m.
    pub predicted_z_c: f64,
    /// The true simulation there.
    pub simulated: TrueResponse,
}

/// The optimisation for one displacement limit (one block of our Table 5).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LimitScenario {
    /// How the limit was given.
    pub limit: ZLimit,
    /// Its value, m.
    pub z_limit_m: f64,
    /// NLPQL on the surrogates.
    pub nlpql: SurrogateOptimum,
    /// The NLPQL optimum, simulated.
    pub nlpql_checked: Option<CheckedPoint>,
    /// The best feasible point of the full factorial on the surrogates, simulated.
    pub grid_surrogate: Option<CheckedPoint>,
    /// The best point of the full factorial on the true simulation (true z_c within the
    /// limit), if that was run and any point is feasible.
    pub grid_true: Option<CheckedPoint>,
    /// Whether the true z_c of the initial suspension satisfies this limit.
    pub initial_feasible: bool,
}

/// Wall-clock times of the study's stages, s (not deterministic).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StudyTimings {
    /// Optimal Latin hypercube.
    pub design_s: f64,
    /// Simulations of the samples and the initial point.
    pub samples_s: f64,
    /// Response-surface fits.
    pub fits_s: f64,
    /// NLPQL and the surrogate grid searches, all limits.
    pub optimisation_s: f64,
    /// True full factorial and the simulations at the optima.
    pub checks_s: f64,
    /// Whole study.
    pub total_s: f64,
    /// Number of simulations run.
    pub simulations: usize,
}

/// Everything [`run_study`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyResult {
    /// Seed of the design.
    pub seed: u64,
    /// Speed, km/h.
    pub speed_kmh: f64,
    /// Integration step, s.
    pub physics_step_s: f64,
    /// The integrator.
    pub integrator: Integrator,
    /// Bumps on the road.
    pub n_bumps: usize,
    /// Levels per factor of the full factorials.
    pub full_factorial_levels: usize,
    /// The factors (bounds) with the Latin hypercube's levels.
    pub factors: Vec<Factor>,
    /// Space-filling metrics of the design.
    pub design_metrics: DesignMetrics,
    /// What the ESE run did.
    pub ese: EseReport,
    /// Response names: `peak 1`..`peak n`, `mean peak`, `mean displacement`.
    pub response_names: Vec<String>,
    /// The samples (our Table 3).
    pub samples: Vec<SampleRecord>,
    /// Surfaces of each response (our Table 4).
    pub fits: Vec<ResponseFits>,
    /// Surrogate terms used for the optimisation.
    pub surrogate_terms: SurrogateTerms,
    /// The initial suspension, predicted and simulated.
    pub initial: CheckedPoint,
    /// One optimisation per displacement limit, the paper's first (our Table 5).
    pub scenarios: Vec<LimitScenario>,
    /// The full factorial on the true simulation (empty if not run).
    pub full_factorial_true: Vec<SampleRecord>,
    /// Wall-clock times.
    pub timings: StudyTimings,
}

impl StudyResult {
    /// Index of the mean-peak response in [`StudyResult::response_names`] and `fits`.
    pub fn mean_peak_index(&self) -> usize {
        self.n_bumps
    }
    /// Index of the mean-displacement response.
    pub fn z_c_index(&self) -> usize {
        self.n_bumps + 1
    }
    /// The surrogate of the mean acceleration peak (m/s^2).
    pub fn objective_model(&self) -> &RsmModel {
        self.fits[self.mean_peak_index()].surrogate(self.surrogate_terms)
    }
    /// The surrogate of z_c (m).
    pub fn constraint_model(&self) -> &RsmModel {
        self.fits[self.z_c_index()].surrogate(self.surrogate_terms)
    }
    /// The optimum for the paper's limit: the NLPQL point simulated, if one was found.
    pub fn optimum(&self) -> Option<&CheckedPoint> {
        self.scenarios
            .first()
            .and_then(|s| s.nlpql_checked.as_ref())
    }
}

/// Counts finished simulations for a `progress(done, total)` callback (called from the worker
/// threads).
struct Progress<'a> {
    done: AtomicUsize,
    total: usize,
    report: &'a (dyn Fn(usize, usize) + Sync),
}

impl<'a> Progress<'a> {
    fn new(total: usize, report: &'a (dyn Fn(usize, usize) + Sync)) -> Self {
        Self {
            done: AtomicUsize::new(0),
            total,
            report,
        }
    }
    fn tick(&self) {
        let n = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        (self.report)(n.min(self.total), self.total);
    }
}

/// Simulates every item in parallel (on the current rayon pool), results in input order,
/// each counted in `progress`.
fn simulate_each<T: Sync>(
    items: &[T],
    progress: &Progress<'_>,
    simulate: impl Fn(&T) -> Result<TrueResponse, StudyError> + Sync,
) -> Result<Vec<TrueResponse>, StudyError> {
    items
        .par_iter()
        .map(|item| {
            let r = simulate(item);
            progress.tick();
            r
        })
        .collect()
}

/// Runs `f` on a rayon pool of `threads` threads (`None`: one per CPU); returns its value and
/// the pool's size.
fn in_pool<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> Result<T, StudyError> + Send,
) -> Result<(T, usize), StudyError> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        builder = builder.num_threads(t);
    }
    let pool = builder
        .build()
        .map_err(|e| StudyError::ThreadPool(e.to_string()))?;
    Ok((pool.install(f)?, pool.current_num_threads()))
}

/// Runs the whole study (see the module documentation). `progress(done, total)` is called
/// after every simulation, from the worker threads.
pub fn run_study(
    study: &SuspensionStudy,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<StudyResult, StudyError> {
    study.validate()?;
    in_pool(study.threads, || run_in_pool(study, progress)).map(|(r, _)| r)
}

fn run_in_pool(
    study: &SuspensionStudy,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<StudyResult, StudyError> {
    let t0 = Instant::now();
    let mut timings = StudyTimings::default();
    let n = study.n_samples;
    let levels = study.full_factorial_levels;
    let n_limits = 1 + study.extra_z_limits.len();
    let grid_runs = if study.true_full_factorial {
        levels.pow(3)
    } else {
        0
    };
    let total = n + 1 + grid_runs + 2 * n_limits;
    let counter = Progress::new(total, progress);
    let settings = study.settings();
    let simulate = |x: &Vec<f64>| {
        simulate_point(
            &study.vehicle,
            &study.road,
            &settings,
            study.time_limit_s,
            x,
        )
    };

    // 1. Design over n levels per factor.
    let ese = study.design()?;
    let design = ese.design;
    let factors = design.factors().to_vec();
    timings.design_s = t0.elapsed().as_secs_f64();

    // 2. Samples and the initial point in one parallel batch.
    let t = Instant::now();
    let mut points = design.rows();
    points.push(study.initial_point());
    let mut sims = simulate_each(&points, &counter, simulate)?;
    let initial_sim = sims
        .pop()
        .ok_or_else(|| StudyError::invalid("n_samples", 0, ">= 11"))?;
    points.pop();
    let n_bumps = study.road.bumps().len();
    let samples: Vec<SampleRecord> = points
        .into_iter()
        .zip(sims)
        .map(|(x, response)| SampleRecord { x, response })
        .collect();
    timings.samples_s = t.elapsed().as_secs_f64();

    // 3. Surfaces.
    let t = Instant::now();
    let mut response_names: Vec<String> = (1..=n_bumps).map(|k| format!("peak {k}")).collect();
    response_names.push("mean peak".into());
    response_names.push("mean displacement".into());
    let responses: Vec<Vec<f64>> = (0..response_names.len())
        .map(|r| samples.iter().map(|s| s.response.responses()[r]).collect())
        .collect();
    let fits = fit_response_surfaces(&factors, design.points(), &response_names, &responses)?;
    timings.fits_s = t.elapsed().as_secs_f64();
    let objective = fits[n_bumps].surrogate(study.surrogate_terms).clone();
    let constraint = fits[n_bumps + 1].surrogate(study.surrogate_terms).clone();
    let predict = |x: &[f64]| -> Result<(f64, f64), StudyError> {
        Ok((
            objective
                .predict(x)
                .map_err(|e| StudyError::fit("mean peak", "predict", e))?,
            constraint
                .predict(x)
                .map_err(|e| StudyError::fit("mean displacement", "predict", e))?,
        ))
    };

    // 4. Optimisation for each limit. Starts: the best samples by simulated mean peak (ties
    // by index, so the order is deterministic) and the centre of the box.
    let t = Instant::now();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| {
        samples[a]
            .response
            .mean_accel_peak
            .total_cmp(&samples[b].response.mean_accel_peak)
            .then(a.cmp(&b))
    });
    let mut starts: Vec<Vec<f64>> = order[..study.n_starts]
        .iter()
        .map(|&i| samples[i].x.clone())
        .collect();
    starts.push(factors.iter().map(|f| 0.5 * (f.lower + f.upper)).collect());
    let limits: Vec<ZLimit> = std::iter::once(study.z_limit)
        .chain(study.extra_z_limits.iter().copied())
        .collect();
    let z0 = initial_sim.mean_displacement_peak;
    let mut optima = Vec::with_capacity(limits.len());
    for limit in &limits {
        let z_limit = limit.resolve(z0);
        let nlpql = optimize_surrogate(&objective, &constraint, z_limit, &starts)?;
        let grid = grid_search_surrogate(&objective, &constraint, z_limit, levels)?;
        optima.push((*limit, z_limit, nlpql, grid));
    }
    timings.optimisation_s = t.elapsed().as_secs_f64();

    // 5. True simulations: the full factorial and every optimum, one parallel batch.
    let t = Instant::now();
    let grid_points = if study.true_full_factorial {
        full_factorial(&factors, &[levels; 3])
            .map_err(StudyError::Design)?
            .rows()
    } else {
        Vec::new()
    };
    let mut check_points = grid_points.clone();
    for (_, _, nlpql, grid) in &optima {
        for p in [nlpql.best.as_ref(), grid.as_ref()].into_iter().flatten() {
            check_points.push(p.x.clone());
        }
    }
    let mut checked = simulate_each(&check_points, &counter, simulate)?.into_iter();
    let full_factorial_true: Vec<SampleRecord> = grid_points
        .into_iter()
        .zip(checked.by_ref())
        .map(|(x, response)| SampleRecord { x, response })
        .collect();
    let check = |p: &PredictedPoint, sim: TrueResponse| CheckedPoint {
        x: p.x.clone(),
        predicted_mean_peak: p.predicted_objective,
        predicted_z_c: p.predicted_constraint,
        simulated: sim,
    };
    let mut scenarios = Vec::with_capacity(optima.len());
    for (limit, z_limit, nlpql, grid) in optima {
        let nlpql_checked = match &nlpql.best {
            Some(p) => checked.next().map(|s| check(p, s)),
            None => None,
        };
        let grid_surrogate = match &grid {
            Some(p) => checked.next().map(|s| check(p, s)),
            None => None,
        };
        let grid_true = full_factorial_true
            .iter()
            .filter(|s| s.response.mean_displacement_peak <= z_limit)
            .min_by(|a, b| {
                a.response
                    .mean_accel_peak
                    .total_cmp(&b.response.mean_accel_peak)
            })
            .map(|s| -> Result<CheckedPoint, StudyError> {
                let (f, z) = predict(&s.x)?;
                Ok(CheckedPoint {
                    x: s.x.clone(),
                    predicted_mean_peak: f,
                    predicted_z_c: z,
                    simulated: s.response.clone(),
                })
            })
            .transpose()?;
        scenarios.push(LimitScenario {
            limit,
            z_limit_m: z_limit,
            nlpql,
            nlpql_checked,
            grid_surrogate,
            grid_true,
            initial_feasible: z0 <= z_limit,
        });
    }
    progress(total, total);
    timings.checks_s = t.elapsed().as_secs_f64();
    let initial_x = study.initial_point();
    let (f0, zc0) = predict(&initial_x)?;
    timings.total_s = t0.elapsed().as_secs_f64();
    timings.simulations = n + 1 + check_points.len();
    Ok(StudyResult {
        seed: study.seed,
        speed_kmh: study.speed_kmh,
        physics_step_s: study.physics_step_s,
        integrator: study.integrator,
        n_bumps,
        full_factorial_levels: levels,
        design_metrics: design.metrics(),
        factors,
        ese: ese.report,
        response_names,
        samples,
        fits,
        surrogate_terms: study.surrogate_terms,
        initial: CheckedPoint {
            x: initial_x,
            predicted_mean_peak: f0,
            predicted_z_c: zc0,
            simulated: initial_sim,
        },
        scenarios,
        full_factorial_true,
        timings,
    })
}
