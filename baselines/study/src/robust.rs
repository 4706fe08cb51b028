//! Robust suspension optimisation: the paper's LHS + RSM + NLPQL study (Algorithm 1) with the
//! responses replaced by their statistic over uncertain operating [`Scenario`]s (the paper's
//! future work, "parameter uncertainty"; issue 10 item 5), and the accel-versus-displacement
//! Pareto front by an epsilon-constraint sweep (item 6; see [`super::pareto`]).
//!
//! [`run_robust`] does, in order:
//! 1. the optimal Latin hypercube of `n_designs` suspensions (k_f, c_f, c_r), as the
//!    deterministic study's;
//! 2. `n_scenarios` scenarios by a seeded Latin hypercube over the [`ScenarioSpace`], and a
//!    fresh held-out set of `n_holdout` from another seed;
//! 3. every design on every training scenario (common random numbers: the same scenarios for
//!    every design, so differences between designs are not sampling noise), and every design
//!    on the nominal scenario (the paper's deterministic study on the same designs);
//! 4. for each design the chosen [`Statistic`] (mean, or a quantile) over the scenarios of the
//!    mean acceleration peak and, separately, of the mean displacement peak z_c;
//! 5. the quadratic response surfaces of those two statistics over the design (and of the
//!    nominal responses), and NLPQL on them: `min stat(peak)` s.t. `stat(z_c) <= limit`;
//! 6. the true simulation of the initial suspension, the paper's Table 5 NLPQL point, the
//!    deterministic optimum and the robust one on the training scenarios and on the held-out
//!    set; the held-out loss of the deterministic optimum against the robust one with a paired
//!    bootstrap confidence interval;
//! 7. the Pareto front (surrogate, then each point simulated on the training scenarios).
//!
//! Why a surrogate over the design of the scenario statistic, not over design x scenario: with
//! common random numbers the statistic is a deterministic, smooth function of the three design
//! variables, which the quadratic RSM fits with the same 10 terms as the paper's; a quantile
//! of a design x scenario surrogate would need its own Monte Carlo on the surrogate, and a
//! quadratic in 7 variables (36 terms) cannot follow the responses over a 3:1 speed range and
//! a payload that changes the sprung mass by 45 %. The report gives the surfaces' R2, R2adj
//! and predicted R2 (leave-one-out, from PRESS) so the fit can be judged.
//!
//! Results are deterministic: every simulation is a pure function of its inputs, results are
//! collected in input order, and the bootstrap is seeded, so the thread count changes only
//! the timings.

use std::time::Instant;

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use ridegym_core::road::{Road, RoadConfig};
use ridegym_core::sim::{Integrator, SimSettings};
use ridegym_core::vehicle::VehicleConfig;
use ridegym_optim::doe::{EseOptions, Factor, optimal_lhs, paper_factors};

use super::pareto::{ParetoPoint, epsilon_sweep};
use super::scenarios::{CargoBed, Scenario, ScenarioSpace};
use super::{
    PAPER_TABLE5, PARAMETER_PATHS, Progress, ResponseFits, StudyError, SurrogateOptimum,
    SurrogateTerms, TrueResponse, ZLimit, fit_response_surfaces, in_pool, optimize_surrogate,
    simulate_point,
};

/// What is minimised, and constrained, over the scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Statistic {
    /// The expected value (sample mean over the scenarios).
    Mean,
    /// The `q`-quantile, `0 <= q <= 1` (linear interpolation between order statistics, as
    /// numpy's default).
    Quantile(f64),
}

impl Statistic {
    /// The statistic of `values` (NaN for an empty slice).
    pub fn of(&self, values: &[f64]) -> f64 {
        match *self {
            Statistic::Mean => values.iter().sum::<f64>() / values.len() as f64,
            Statistic::Quantile(q) => quantile(values, q),
        }
    }
    /// `mean` or `q0.9`-style label.
    pub fn label(&self) -> String {
        match *self {
            Statistic::Mean => "mean".into(),
            Statistic::Quantile(q) => format!("{q} quantile"),
        }
    }
    fn validate(&self) -> Result<(), StudyError> {
        match *self {
            Statistic::Mean => Ok(()),
            Statistic::Quantile(q) if (0.0..=1.0).contains(&q) => Ok(()),
            Statistic::Quantile(q) => Err(StudyError::invalid("quantile", q, "[0, 1]")),
        }
    }
}

/// The `q`-quantile of `values` by linear interpolation between the order statistics at
/// positions `q (n - 1)` (Hyndman and Fan's type 7, numpy's and R's default). NaN for an
/// empty slice.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    let t = pos - lo as f64;
    if t == 0.0 {
        v[lo]
    } else {
        v[lo] + t * (v[hi] - v[lo])
    }
}

/// Options of [`run_robust`].
#[derive(Debug, Clone)]
pub struct RobustStudy {
    /// Seed of the design's optimal Latin hypercube.
    pub design_seed: u64,
    /// Design points (suspensions), at least 11 (the quadratic's 10 terms plus one).
    pub n_designs: usize,
    /// The design variables with their bounds (default: the paper's Table 2).
    pub factors: Vec<Factor>,
    /// The vehicle (its k_f, c_f, c_r are the initial suspension).
    pub vehicle: VehicleConfig,
    /// The road; its bump heights are set by each scenario.
    pub road: RoadConfig,
    /// Where the payload sits.
    pub bed: CargoBed,
    /// The uncertain quantities.
    pub space: ScenarioSpace,
    /// Training scenarios (every design is simulated on each).
    pub n_scenarios: usize,
    /// Seed of the training scenarios.
    pub scenario_seed: u64,
    /// Held-out scenarios of the verification (a fresh Latin hypercube), at least 2.
    pub n_holdout: usize,
    /// Seed of the held-out scenarios (must differ from `scenario_seed`).
    pub holdout_seed: u64,
    /// The statistic of the objective and of the displacement constraint.
    pub statistic: Statistic,
    /// The displacement limit on the statistic of z_c; relative limits are relative to the
    /// initial suspension's statistic (robust) or nominal z_c (deterministic).
    pub z_limit: ZLimit,
    /// Points of the Pareto front (0: none).
    pub pareto_points: usize,
    /// Integration step, s.
    pub physics_step_s: f64,
    /// The integrator.
    pub integrator: Integrator,
    /// Simulated-time limit of each run, s.
    pub time_limit_s: f64,
    /// Threads of the simulation pool; `None`: one per CPU.
    pub threads: Option<usize>,
    /// NLPQL starts taken from the best designs (plus the centre of the box).
    pub n_starts: usize,
    /// Quadratic surrogate terms.
    pub surrogate_terms: SurrogateTerms,
    /// Options of the ESE optimisation of the design.
    pub ese: EseOptions,
    /// Bootstrap resamples of the held-out confidence intervals.
    pub bootstrap_resamples: usize,
    /// Seed of the bootstrap.
    pub bootstrap_seed: u64,
    /// Confidence level of the intervals, e.g. 0.95.
    pub confidence: f64,
}

impl Default for RobustStudy {
    fn default() -> Self {
        Self {
            design_seed: 2024,
            n_designs: 40,
            factors: paper_factors(),
            vehicle: VehicleConfig::paper_default(),
            road: RoadConfig::paper_default(),
            bed: CargoBed::default(),
            space: ScenarioSpace::default(),
            n_scenarios: 100,
            scenario_seed: 1,
            n_holdout: 200,
            holdout_seed: 2,
            statistic: Statistic::Mean,
            z_limit: ZLimit::RelativeToInitial(0.85),
            pareto_points: 8,
            physics_step_s: 1e-3,
            integrator: Integrator::Heun2,
            time_limit_s: 60.0,
            threads: None,
            n_starts: 5,
            surrogate_terms: SurrogateTerms::TwoAtATime,
            ese: EseOptions::default(),
            bootstrap_resamples: 2000,
            bootstrap_seed: 3,
            confidence: 0.95,
        }
    }
}

impl RobustStudy {
    /// Checks every option; the error names it and its allowed range.
    pub fn validate(&self) -> Result<(), StudyError> {
        let needed = super::MIN_SAMPLES;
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
        if !(needed..=10_000).contains(&self.n_designs) {
            return Err(StudyError::invalid(
                "design.samples",
                self.n_designs,
                &format!("{needed}..=10000"),
            ));
        }
        if !(1..=100_000).contains(&self.n_scenarios) {
            return Err(StudyError::invalid(
                "scenarios.count",
                self.n_scenarios,
                "1..=100000",
            ));
        }
        if !(2..=100_000).contains(&self.n_holdout) {
            return Err(StudyError::invalid(
                "holdout.count",
                self.n_holdout,
                "2..=100000",
            ));
        }
        if self.holdout_seed == self.scenario_seed {
            return Err(StudyError::invalid(
                "holdout.seed",
                self.holdout_seed,
                "a seed other than scenarios.seed (the held-out set must be fresh)",
            ));
        }
        self.statistic.validate()?;
        self.z_limit.validate(match self.z_limit {
            ZLimit::Absolute(_) => "z_limit_m",
            ZLimit::RelativeToInitial(_) => "z_limit_rel",
        })?;
        if self.pareto_points > 100 {
            return Err(StudyError::invalid(
                "pareto.points",
                self.pareto_points,
                "0..=100",
            ));
        }
        if self.pareto_points == 1 {
            return Err(StudyError::invalid(
                "pareto.points",
                1,
                "0 (none) or 2..=100",
            ));
        }
        if !(self.time_limit_s.is_finite() && self.time_limit_s > 0.0) {
            return Err(StudyError::invalid(
                "simulation.time_limit_s",
                self.time_limit_s,
                "finite, > 0",
            ));
        }
        self.simulation()
            .settings(&Scenario::NOMINAL)
            .validate()
            .map_err(|e| {
                StudyError::invalid(
                    "simulation.physics_step_s",
                    self.physics_step_s,
                    &e.to_string(),
                )
            })?;
        if self.threads == Some(0) {
            return Err(StudyError::invalid(
                "threads",
                0,
                ">= 1 (or unset for all CPUs)",
            ));
        }
        if self.n_starts == 0 || self.n_starts > self.n_designs {
            return Err(StudyError::invalid(
                "design.nlpql_starts",
                self.n_starts,
                "1..=design.samples",
            ));
        }
        if !(100..=1_000_000).contains(&self.bootstrap_resamples) {
            return Err(StudyError::invalid(
                "bootstrap.resamples",
                self.bootstrap_resamples,
                "100..=1000000",
            ));
        }
        if !(self.confidence > 0.5 && self.confidence < 1.0) {
            return Err(StudyError::invalid(
                "bootstrap.confidence",
                self.confidence,
                "(0.5, 1)",
            ));
        }
        self.bed.validate("cargo_bed")?;
        self.space.validate("scenarios.")?;
        let road = Road::from_config(&self.road)
            .map_err(|e| StudyError::invalid("road", "file", &e.to_string()))?;
        if road.bumps().is_empty() {
            return Err(StudyError::invalid(
                "road",
                "no bumps",
                "a road with at least one bump (the responses are peaks over bumps)",
            ));
        }
        // The ends of every range must give a valid vehicle and road.
        let s = &self.space;
        for payload in [s.payload_kg.min, s.payload_kg.max] {
            for tyre in [s.tyre_stiffness_factor.min, s.tyre_stiffness_factor.max] {
                let sc = Scenario {
                    payload_kg: payload,
                    tyre_stiffness_factor: tyre,
                    ..Scenario::NOMINAL
                };
                sc.vehicle(&self.vehicle, &self.bed).map_err(|e| {
                    StudyError::invalid(
                        "scenarios",
                        format!("payload {payload} kg, tyre factor {tyre}"),
                        &format!("scenarios the vehicle accepts ({e})"),
                    )
                })?;
            }
        }
        for h in [s.bump_height_m.min, s.bump_height_m.max] {
            let sc = Scenario {
                bump_height_m: h,
                ..Scenario::NOMINAL
            };
            Road::from_config(&sc.road(&self.road))
                .map_err(|e| StudyError::invalid("scenarios.bump_height_m", h, &e.to_string()))?;
        }
        let mut v = self.vehicle.clone();
        for (k, path) in PARAMETER_PATHS.iter().enumerate() {
            for x in [self.factors[k].lower, self.factors[k].upper] {
                v.set(path, x)
                    .map_err(|e| StudyError::invalid(&self.factors[k].name, x, &e.to_string()))?;
            }
        }
        Ok(())
    }

    /// What every simulation of the study shares (for [`RobustSimulation::simulate_wave`]).
    pub fn simulation(&self) -> RobustSimulation {
        RobustSimulation {
            vehicle: self.vehicle.clone(),
            road: self.road.clone(),
            bed: self.bed,
            physics_step_s: self.physics_step_s,
            integrator: self.integrator,
            time_limit_s: self.time_limit_s,
        }
    }

    /// The initial suspension (k_f, c_f, c_r) read from the vehicle.
    pub fn initial_point(&self) -> Vec<f64> {
        vec![
            self.vehicle.front.torsion_bar_stiffness_n_m_per_rad,
            self.vehicle.front.damper_n_s_per_m,
            self.vehicle.rear.damper_n_s_per_m,
        ]
    }

    /// Simulations [`run_robust`] will run.
    pub fn simulation_count(&self) -> usize {
        let (n, s, h) = (self.n_designs, self.n_scenarios, self.n_holdout);
        // Designs on the training and nominal scenarios, the initial point on both; four
        // checked points on the training and held-out sets (the initial one's training runs
        // are reused); the Pareto points on the training set.
        n * (s + 1) + (s + 1) + 3 * s + 4 * h + self.pareto_points * s
    }
}

/// What every simulation of a robust study shares: the vehicle, the road (its bump heights set
/// by each scenario), where the payload sits, and the integration. Serialisable, so that
/// another process (a Ray task: `ridegym.robust`) runs a [`Wave`]'s simulations bit for bit as
/// this one would (the workspace's `serde_json` has `float_roundtrip`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustSimulation {
    /// The vehicle (its k_f, c_f, c_r are replaced by each task's).
    pub vehicle: VehicleConfig,
    /// The road.
    pub road: RoadConfig,
    /// Where the payload sits.
    pub bed: CargoBed,
    /// Integration step, s.
    pub physics_step_s: f64,
    /// The integrator.
    pub integrator: Integrator,
    /// Simulated-time limit of each run, s.
    pub time_limit_s: f64,
}

/// One wave of the study's independent simulations: task `k` is the suspension
/// `tasks[k].0` (k_f N m/rad, c_f N s/m, c_r N s/m) on the scenario `scenarios[tasks[k].1]`.
/// A study has two: the designs on the training and nominal scenarios, then the checked points
/// and the Pareto front.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wave {
    /// The scenarios the tasks refer to.
    pub scenarios: Vec<Scenario>,
    /// (suspension, scenario index).
    pub tasks: Vec<(Vec<f64>, usize)>,
}

/// One scenario's vehicle, road and settings, built once and shared by every design.
struct Context {
    vehicle: VehicleConfig,
    road: Road,
    settings: SimSettings,
}

impl RobustSimulation {
    fn settings(&self, s: &Scenario) -> SimSettings {
        SimSettings {
            physics_step_s: self.physics_step_s,
            initial_speed_m_per_s: s.speed_kmh / 3.6,
            integrator: self.integrator,
            ..SimSettings::default()
        }
    }

    fn context(&self, s: &Scenario) -> Result<Context, StudyError> {
        Ok(Context {
            vehicle: s.vehicle(&self.vehicle, &self.bed)?,
            road: Road::from_config(&s.road(&self.road))
                .map_err(|e| StudyError::invalid("road", "bump height", &e.to_string()))?,
            settings: self.settings(s),
        })
    }

    /// Simulates every task of `wave` in parallel on the current rayon pool; result `k` is
    /// task `k`'s (a scenario that cannot be built, or a failed run, is an error in its slot).
    pub fn simulate_wave(&self, wave: &Wave) -> Vec<Result<TrueResponse, StudyError>> {
        self.simulate_wave_counted(wave, &|| {})
    }

    fn simulate_wave_counted(
        &self,
        wave: &Wave,
        tick: &(dyn Fn() + Sync),
    ) -> Vec<Result<TrueResponse, StudyError>> {
        // Only the scenarios the tasks use (a Ray task gets a chunk of the wave).
        let mut used = vec![false; wave.scenarios.len()];
        for &(_, c) in &wave.tasks {
            if let Some(u) = used.get_mut(c) {
                *u = true;
            }
        }
        let contexts: Vec<Option<Result<Context, StudyError>>> = wave
            .scenarios
            .par_iter()
            .zip(&used)
            .map(|(s, &u)| u.then(|| self.context(s)))
            .collect();
        wave.tasks
            .par_iter()
            .map(|(x, c)| {
                let r = match contexts.get(*c) {
                    Some(Some(Ok(ctx))) => {
                        simulate_point(&ctx.vehicle, &ctx.road, &ctx.settings, self.time_limit_s, x)
                    }
                    Some(Some(Err(e))) => Err(e.clone()),
                    _ => Err(StudyError::invalid(
                        "scenario index",
                        c,
                        &format!("< {} (the wave's scenarios)", wave.scenarios.len()),
                    )),
                };
                tick();
                r
            })
            .collect()
    }
}

/// The two statistics of a point over a set of scenarios.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioStats {
    /// The statistic of the mean acceleration peak, m/s^2.
    pub mean_peak: f64,
    /// The statistic of the mean displacement peak z_c, m.
    pub z_c: f64,
    /// Mean of the mean acceleration peak (whatever the statistic), m/s^2.
    pub expected_mean_peak: f64,
    /// Scenarios.
    pub n: usize,
}

fn stats(statistic: Statistic, peaks: &[f64], z: &[f64]) -> ScenarioStats {
    ScenarioStats {
        mean_peak: statistic.of(peaks),
        z_c: statistic.of(z),
        expected_mean_peak: Statistic::Mean.of(peaks),
        n: peaks.len(),
    }
}

/// A suspension simulated on the training and held-out scenarios.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VerifiedPoint {
    /// What it is (`initial`, `paper Table 5 NLPQL`, `deterministic optimum`, `robust optimum`).
    pub label: String,
    /// (k_f N m/rad, c_f N s/m, c_r N s/m).
    pub x: Vec<f64>,
    /// The robust surrogates' statistics there (mean peak m/s^2, z_c m).
    pub predicted: (f64, f64),
    /// Simulated statistics on the training scenarios.
    pub training: ScenarioStats,
    /// Simulated statistics on the held-out scenarios.
    pub holdout: ScenarioStats,
    /// Whether the held-out statistic of z_c is within the robust limit.
    pub holdout_feasible: bool,
    /// Simulated mean acceleration peak on each held-out scenario, m/s^2.
    pub holdout_mean_peaks: Vec<f64>,
    /// Simulated z_c on each held-out scenario, m.
    pub holdout_z_c: Vec<f64>,
}

/// The held-out difference `stat(other) - stat(robust)` of the mean acceleration peak, with a
/// paired percentile-bootstrap confidence interval (scenarios resampled together for both).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HoldoutLoss {
    /// The point compared with the robust optimum.
    pub against: String,
    /// `stat(other) - stat(robust)`, m/s^2 (> 0: the robust optimum is better).
    pub difference: f64,
    /// The same relative to the robust optimum's statistic, %.
    pub percent: f64,
    /// Lower end of the confidence interval, m/s^2.
    pub ci_low: f64,
    /// Upper end, m/s^2.
    pub ci_high: f64,
    /// Confidence level.
    pub confidence: f64,
}

/// Everything [`run_robust`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobustResult {
    /// The statistic.
    pub statistic: Statistic,
    /// The factors with their bounds.
    pub factors: Vec<Factor>,
    /// Design points.
    pub designs: Vec<Vec<f64>>,
    /// Training scenarios.
    pub scenarios: Vec<Scenario>,
    /// Held-out scenarios.
    pub holdout: Vec<Scenario>,
    /// Per design: the statistics over the training scenarios.
    pub design_stats: Vec<ScenarioStats>,
    /// Per design: the nominal responses (mean peak m/s^2, z_c m).
    pub design_nominal: Vec<(f64, f64)>,
    /// Surfaces of the robust statistics (`stat mean peak`, `stat z_c`).
    pub robust_fits: Vec<ResponseFits>,
    /// Surfaces of the nominal responses (the deterministic study's).
    pub nominal_fits: Vec<ResponseFits>,
    /// The robust limit on the statistic of z_c, m.
    pub robust_z_limit_m: f64,
    /// The deterministic limit on the nominal z_c, m.
    pub nominal_z_limit_m: f64,
    /// NLPQL on the robust surrogates.
    pub robust_nlpql: SurrogateOptimum,
    /// NLPQL on the nominal surrogates.
    pub nominal_nlpql: SurrogateOptimum,
    /// Initial, the paper's Table 5 NLPQL point, deterministic and robust optima (those found).
    pub verified: Vec<VerifiedPoint>,
    /// Held-out losses of the other points against the robust optimum.
    pub losses: Vec<HoldoutLoss>,
    /// The Pareto front, increasing limit.
    pub pareto: Vec<ParetoPoint>,
    /// Simulations run.
    pub simulations: usize,
    /// Wall-clock time of the study, s (not deterministic).
    pub wall_time_s: f64,
    /// Threads of the pool.
    pub threads: usize,
}

impl RobustResult {
    /// The verified point with this label.
    pub fn point(&self, label: &str) -> Option<&VerifiedPoint> {
        self.verified.iter().find(|p| p.label == label)
    }
    /// The robust surrogate of the objective.
    pub fn objective_model(&self, terms: SurrogateTerms) -> &ridegym_optim::rsm::RsmModel {
        self.robust_fits[0].surrogate(terms)
    }
}

/// Label of the robust optimum among [`RobustResult::verified`].
pub const ROBUST: &str = "robust optimum";
/// Label of the deterministic optimum.
pub const DETERMINISTIC: &str = "deterministic optimum";
/// Label of the paper's Table 5 NLPQL point.
pub const PAPER: &str = "paper Table 5 NLPQL";
/// Label of the initial suspension.
pub const INITIAL: &str = "initial";

/// A paired percentile bootstrap of `stat(a) - stat(b)` over the same resampled indices.
fn paired_bootstrap(
    statistic: Statistic,
    a: &[f64],
    b: &[f64],
    resamples: usize,
    confidence: f64,
    seed: u64,
) -> (f64, f64) {
    let n = a.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ra = vec![0.0; n];
    let mut rb = vec![0.0; n];
    let mut diffs = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        for k in 0..n {
            let i = rng.random_range(0..n);
            ra[k] = a[i];
            rb[k] = b[i];
        }
        diffs.push(statistic.of(&ra) - statistic.of(&rb));
    }
    let tail = 0.5 * (1.0 - confidence);
    (quantile(&diffs, tail), quantile(&diffs, 1.0 - tail))
}

/// Runs the robust study (see the module documentation) on a rayon pool of `study.threads`.
/// `progress(done, total)` is called after every simulation, from the worker threads.
pub fn run_robust(
    study: &RobustStudy,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<RobustResult, StudyError> {
    study.validate()?;
    let simulation = study.simulation();
    let counter = Progress::new(study.simulation_count(), progress);
    let (mut r, threads) = in_pool(study.threads, || {
        run_robust_with(study, &mut |wave| {
            simulation
                .simulate_wave_counted(wave, &|| counter.tick())
                .into_iter()
                .collect()
        })
    })?;
    progress(counter.total, counter.total);
    r.threads = threads;
    Ok(r)
}

fn column<'a>(rows: impl Iterator<Item = &'a TrueResponse>) -> (Vec<f64>, Vec<f64>) {
    rows.map(|r| (r.mean_accel_peak, r.mean_displacement_peak))
        .unzip()
}

/// Runs the robust study with its two waves of simulations done by `evaluate` (the responses
/// of a [`Wave`]'s tasks, in task order): [`run_robust`] simulates them on a rayon pool, the
/// Python entry `ridegym.robust.run` as Ray tasks. Everything else (design, statistics,
/// surfaces, NLPQL, bootstrap) runs here. The result equals [`run_robust`]'s bit for bit
/// when `evaluate` returns what [`RobustSimulation::simulate_wave`] does, except
/// `wall_time_s` and `threads` (left 0).
#[allow(clippy::too_many_lines)]
pub fn run_robust_with(
    study: &RobustStudy,
    evaluate: &mut dyn FnMut(&Wave) -> Result<Vec<TrueResponse>, StudyError>,
) -> Result<RobustResult, StudyError> {
    study.validate()?;
    let simulations = std::cell::Cell::new(0);
    let mut evaluate = |wave: &Wave| -> Result<Vec<TrueResponse>, StudyError> {
        let r = evaluate(wave)?;
        if r.len() != wave.tasks.len() {
            return Err(StudyError::invalid(
                "evaluated wave",
                format!("{} responses", r.len()),
                &format!("one per task ({})", wave.tasks.len()),
            ));
        }
        simulations.set(simulations.get() + r.len());
        Ok(r)
    };
    let t0 = Instant::now();
    let (n, s, h) = (study.n_designs, study.n_scenarios, study.n_holdout);
    let stat = study.statistic;

    // 1-2. Designs and scenarios.
    let factors: Vec<Factor> = study
        .factors
        .iter()
        .map(|f| Factor::discrete(f.name.clone(), f.lower, f.upper, n))
        .collect::<Result<_, _>>()
        .map_err(StudyError::Design)?;
    let design = optimal_lhs(&factors, n, &study.ese, study.design_seed)
        .map_err(StudyError::Design)?
        .design;
    let factors = design.factors().to_vec();
    let designs = design.rows();
    let scenarios = study.space.sample(s, study.scenario_seed)?;
    let holdout = study.space.sample(h, study.holdout_seed)?;
    let mut all = scenarios.clone();
    all.push(Scenario::NOMINAL);
    all.extend(holdout.iter().copied());
    let nominal = s;
    let holdout_ctx = |k: usize| s + 1 + k;

    // 3. Designs and the initial point on the training scenarios and the nominal one.
    let initial = study.initial_point();
    let mut points = designs.clone();
    points.push(initial.clone());
    let tasks: Vec<(Vec<f64>, usize)> = points
        .iter()
        .flat_map(|x| (0..=s).map(move |c| (x.clone(), c)))
        .collect();
    let sims = evaluate(&Wave {
        scenarios: all.clone(),
        tasks,
    })?;
    let per_point: Vec<&[TrueResponse]> = sims.chunks(s + 1).collect();

    // 4. Statistics per design.
    let mut design_stats = Vec::with_capacity(n);
    let mut design_nominal = Vec::with_capacity(n);
    for runs in &per_point[..n] {
        let (p, z) = column(runs[..s].iter());
        design_stats.push(stats(stat, &p, &z));
        let nom = &runs[nominal];
        design_nominal.push((nom.mean_accel_peak, nom.mean_displacement_peak));
    }
    let (init_p, init_z) = column(per_point[n][..s].iter());
    let initial_training = stats(stat, &init_p, &init_z);
    let initial_nominal = &per_point[n][nominal];

    // 5. Surfaces and NLPQL.
    let x = DMatrix::from_fn(n, 3, |i, j| designs[i][j]);
    let label = stat.label();
    let robust_fits = fit_response_surfaces(
        &factors,
        &x,
        &[format!("{label} mean peak"), format!("{label} z_c")],
        &[
            design_stats.iter().map(|d| d.mean_peak).collect(),
            design_stats.iter().map(|d| d.z_c).collect(),
        ],
    )?;
    let nominal_fits = fit_response_surfaces(
        &factors,
        &x,
        &["nominal mean peak".into(), "nominal z_c".into()],
        &[
            design_nominal.iter().map(|d| d.0).collect(),
            design_nominal.iter().map(|d| d.1).collect(),
        ],
    )?;
    let terms = study.surrogate_terms;
    let starts_by = |key: &dyn Fn(usize) -> f64| -> Vec<Vec<f64>> {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
        let mut starts: Vec<Vec<f64>> = order[..study.n_starts]
            .iter()
            .map(|&i| designs[i].clone())
            .collect();
        starts.push(factors.iter().map(|f| 0.5 * (f.lower + f.upper)).collect());
        starts
    };
    let robust_starts = starts_by(&|i| design_stats[i].mean_peak);
    let nominal_starts = starts_by(&|i| design_nominal[i].0);
    let (r_obj, r_con) = (
        robust_fits[0].surrogate(terms),
        robust_fits[1].surrogate(terms),
    );
    let (n_obj, n_con) = (
        nominal_fits[0].surrogate(terms),
        nominal_fits[1].surrogate(terms),
    );
    let robust_z_limit_m = resolve(study.z_limit, initial_training.z_c);
    let nominal_z_limit_m = resolve(study.z_limit, initial_nominal.mean_displacement_peak);
    let robust_nlpql = optimize_surrogate(r_obj, r_con, robust_z_limit_m, &robust_starts)?;
    let nominal_nlpql = optimize_surrogate(n_obj, n_con, nominal_z_limit_m, &nominal_starts)?;
    let front = if study.pareto_points >= 2 {
        epsilon_sweep(r_obj, r_con, study.pareto_points, &robust_starts)?
    } else {
        Vec::new()
    };

    // 6-7. Verification: the checked points on both sets, the front on the training set.
    let paper = PAPER_TABLE5[1];
    let mut checked: Vec<(String, Vec<f64>)> = vec![
        (INITIAL.into(), initial.clone()),
        (PAPER.into(), vec![paper.1, paper.2, paper.3]),
    ];
    if let Some(b) = &nominal_nlpql.best {
        checked.push((DETERMINISTIC.into(), b.x.clone()));
    }
    if let Some(b) = &robust_nlpql.best {
        checked.push((ROBUST.into(), b.x.clone()));
    }
    let mut tasks: Vec<(Vec<f64>, usize)> = Vec::new();
    for (i, (_, x)) in checked.iter().enumerate() {
        if i > 0 {
            tasks.extend((0..s).map(|c| (x.clone(), c)));
        }
        tasks.extend((0..h).map(|k| (x.clone(), holdout_ctx(k))));
    }
    for p in &front {
        if let Some(x) = &p.x {
            tasks.extend((0..s).map(|c| (x.clone(), c)));
        }
    }
    let sims = evaluate(&Wave {
        scenarios: all,
        tasks,
    })?;
    let mut it = sims.iter();
    let mut verified = Vec::with_capacity(checked.len());
    for (i, (label, x)) in checked.into_iter().enumerate() {
        let training = if i == 0 {
            initial_training.clone()
        } else {
            let (p, z) = column(it.by_ref().take(s));
            stats(stat, &p, &z)
        };
        let (hp, hz) = column(it.by_ref().take(h));
        let holdout_stats = stats(stat, &hp, &hz);
        let predict = |m: &ridegym_optim::rsm::RsmModel| {
            m.predict(&x)
                .map_err(|e| StudyError::fit(&label, "predict", e))
        };
        verified.push(VerifiedPoint {
            predicted: (predict(r_obj)?, predict(r_con)?),
            holdout_feasible: holdout_stats.z_c <= robust_z_limit_m,
            holdout: holdout_stats,
            training,
            holdout_mean_peaks: hp,
            holdout_z_c: hz,
            label,
            x,
        });
    }
    let mut pareto = front;
    for p in &mut pareto {
        if p.x.is_some() {
            let (pk, z) = column(it.by_ref().take(s));
            p.simulated = Some(stats(stat, &pk, &z));
        }
    }
    let mut losses = Vec::new();
    if let Some(robust) = verified.iter().find(|p| p.label == ROBUST) {
        for other in verified.iter().filter(|p| p.label != ROBUST) {
            let d = other.holdout.mean_peak - robust.holdout.mean_peak;
            let (lo, hi) = paired_bootstrap(
                stat,
                &other.holdout_mean_peaks,
                &robust.holdout_mean_peaks,
                study.bootstrap_resamples,
                study.confidence,
                study.bootstrap_seed,
            );
            losses.push(HoldoutLoss {
                against: other.label.clone(),
                difference: d,
                percent: 100.0 * d / robust.holdout.mean_peak,
                ci_low: lo,
                ci_high: hi,
                confidence: study.confidence,
            });
        }
    }
    Ok(RobustResult {
        statistic: stat,
        factors,
        designs,
        scenarios,
        holdout,
        design_stats,
        design_nominal,
        robust_fits,
        nominal_fits,
        robust_z_limit_m,
        nominal_z_limit_m,
        robust_nlpql,
        nominal_nlpql,
        verified,
        losses,
        pareto,
        simulations: simulations.get(),
        wall_time_s: t0.elapsed().as_secs_f64(),
        threads: 0,
    })
}

fn resolve(limit: ZLimit, initial: f64) -> f64 {
    match limit {
        ZLimit::Absolute(m) => m,
        ZLimit::RelativeToInitial(f) => f * initial,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // numpy.quantile's default (linear, type 7) on small sets, worked by hand.
    #[test]
    fn quantile_interpolates_between_order_statistics_like_numpy() {
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        // position 0.9 x 3 = 2.7: 3 + 0.7 x (4 - 3).
        assert!((quantile(&[4.0, 1.0, 3.0, 2.0], 0.9) - 3.7).abs() < 1e-15);
        assert_eq!(quantile(&[5.0], 0.3), 5.0);
        assert_eq!(quantile(&[1.0, 9.0], 0.0), 1.0);
        assert_eq!(quantile(&[1.0, 9.0], 1.0), 9.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    // The 0.5 quantile of a set symmetric about c is c, and so is its mean.
    #[test]
    fn median_and_mean_of_a_symmetric_set_are_its_centre() {
        let c = 1.75;
        let set: Vec<f64> = [0.1, 0.4, 0.45, 1.2, 3.0]
            .iter()
            .flat_map(|d| [c - d, c + d])
            .chain([c])
            .collect();
        assert_eq!(Statistic::Quantile(0.5).of(&set), c);
        assert!((Statistic::Mean.of(&set) - c).abs() < 1e-15);
    }

    // The paired bootstrap of a constant difference is that constant; of identical samples 0.
    #[test]
    fn paired_bootstrap_of_a_shifted_copy_is_the_shift() {
        let a: Vec<f64> = (0..50).map(|i| (i as f64 * 0.37).sin()).collect();
        let b: Vec<f64> = a.iter().map(|v| v - 0.25).collect();
        let (lo, hi) = paired_bootstrap(Statistic::Mean, &a, &b, 500, 0.95, 1);
        assert!((lo - 0.25).abs() < 1e-12 && (hi - 0.25).abs() < 1e-12);
        let (lo, hi) = paired_bootstrap(Statistic::Quantile(0.9), &a, &a, 500, 0.95, 1);
        assert_eq!((lo, hi), (0.0, 0.0));
    }
}
