//! Episode simulation under a built-in policy, one episode or a batch on a rayon pool: what
//! `ridegym simulate`, `ridegym evaluate` (through [`crate::protocol`]) and the Python
//! `ridegym.simulate` / `ridegym.simulate_batch` all run.
//!
//! - [`PolicySpec`]: the one dispatch from a policy's name (and optional JSON configuration)
//!   to a [`Policy`]: `constant`, `pid`, `lqr`, and the paper's methods `A`-`D` (a driver with
//!   its suspension, as in [`crate::protocol`]).
//! - [`simulate`]: one episode with
//!   [`run_episode_observed`](crate::policy::run_episode_observed), the protocol's runner, so a
//!   method's result equals `ridegym evaluate`'s row bit for bit.
//! - [`simulate_batch`]: independent episodes on a local pool of `threads` threads; each item
//!   owns its env, policy and seed, so the results do not depend on the thread count.

use rayon::prelude::*;
use ridegym_core::comfort::ComfortAccumulator;
use ridegym_core::env::{Env, EnvVersion, EpisodeSettings};
use ridegym_core::sim::Outputs;
use serde::{Deserialize, Serialize};

use crate::policy::{
    ConstantSpeed, LqrSettings, LqrSpeed, PidSettings, PidSpeed, Policy, PolicyError,
    run_episode_watched,
};
use crate::protocol::{Method, Suspension};

/// The names [`PolicySpec::parse`] accepts.
pub const POLICY_NAMES: &str = "constant, pid, lqr, A, B, C, D";

/// A built-in policy: a driver, or one of the paper's methods (driver and suspension).
#[derive(Debug, Clone, PartialEq)]
pub enum PolicySpec {
    /// [`ConstantSpeed`] (method A's driver).
    Constant,
    /// [`PidSpeed`] with these settings.
    Pid(PidSettings),
    /// [`LqrSpeed`] with these settings.
    Lqr(LqrSettings),
    /// One of the paper's methods: its driver (default settings) on its suspension (A, B: the
    /// initial 4901, 4400, 7400; C, D: the paper's NLPQL optimum 4607, 4270, 5800).
    Method(Method),
}

fn invalid(name: &str, value: impl std::fmt::Display, allowed: &str) -> PolicyError {
    PolicyError::Invalid {
        name: name.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

impl PolicySpec {
    /// The policy called `name`, configured by the JSON object `config_json` (PID or LQR
    /// settings; `None`, empty or `null`: defaults; methods take none).
    pub fn parse(name: &str, config_json: Option<&str>) -> Result<Self, PolicyError> {
        let config = config_json
            .map(str::trim)
            .filter(|c| !c.is_empty() && *c != "null");
        let parse_config = |what: &str, c: &str| {
            serde_json::from_str::<serde_json::Value>(c).map_err(|e| {
                invalid(
                    &format!("{what} settings"),
                    e,
                    "a JSON object of its fields",
                )
            })
        };
        let spec = match name {
            "constant" => PolicySpec::Constant,
            "pid" => PolicySpec::Pid(match config {
                None => PidSettings::default(),
                Some(c) => serde_json::from_value(parse_config("pid", c)?).map_err(|e| {
                    invalid(
                        "pid settings",
                        e,
                        "fields of PidSettings (profile, closed_loop_tau_s, plant)",
                    )
                })?,
            }),
            "lqr" => PolicySpec::Lqr(match config {
                None => LqrSettings::default(),
                Some(c) => serde_json::from_value(parse_config("lqr", c)?).map_err(|e| {
                    invalid(
                        "lqr settings",
                        e,
                        "fields of LqrSettings (profile, weights, threshold_m, model)",
                    )
                })?,
            }),
            "A" | "a" => PolicySpec::Method(Method::A),
            "B" | "b" => PolicySpec::Method(Method::B),
            "C" | "c" => PolicySpec::Method(Method::C),
            "D" | "d" => PolicySpec::Method(Method::D),
            other => return Err(invalid("policy", format!("{other:?}"), POLICY_NAMES)),
        };
        if config.is_some() && matches!(spec, PolicySpec::Constant | PolicySpec::Method(_)) {
            return Err(invalid(
                "policy_config",
                config.unwrap_or_default(),
                &format!("none for policy {name:?} (only pid and lqr take settings)"),
            ));
        }
        // Validate the settings now, not at the first episode.
        spec.build()?;
        Ok(spec)
    }

    /// The name results carry: `constant`, `pid`, `lqr`, or the method's letter.
    pub fn name(&self) -> &'static str {
        match self {
            PolicySpec::Constant => "constant",
            PolicySpec::Pid(_) => "pid",
            PolicySpec::Lqr(_) => "lqr",
            PolicySpec::Method(m) => m.letter(),
        }
    }

    /// A fresh policy (its per-episode state empty).
    pub fn build(&self) -> Result<Box<dyn Policy>, PolicyError> {
        Ok(match self {
            PolicySpec::Constant => Box::new(ConstantSpeed),
            PolicySpec::Pid(s) => Box::new(PidSpeed::new(s.clone())?),
            PolicySpec::Lqr(s) => Box::new(LqrSpeed::new(s.clone())?),
            PolicySpec::Method(m) => m.policy()?,
        })
    }

    /// The settings the episode runs with: `settings` validated, a v0 env (the baselines read
    /// v0 observations), and for a method its suspension. A method refuses settings that set
    /// the suspension itself (naming the key): the method defines it.
    pub fn episode_settings(
        &self,
        settings: &EpisodeSettings,
    ) -> Result<EpisodeSettings, PolicyError> {
        settings.validate()?;
        if settings.env_version != EnvVersion::V0 {
            return Err(invalid(
                "env_version",
                format!("{:?}", settings.env_version).to_lowercase(),
                "v0 (the built-in policies read SpeedBumps-v0 observations)",
            ));
        }
        let PolicySpec::Method(m) = self else {
            return Ok(settings.clone());
        };
        for (key, v) in [
            ("k_f", settings.k_f),
            ("c_f", settings.c_f),
            ("c_r", settings.c_r),
        ] {
            if let Some(v) = v {
                return Err(invalid(
                    key,
                    v,
                    &format!(
                        "unset under policy {:?}, which sets the suspension (use pid or lqr to give your own)",
                        m.letter()
                    ),
                ));
            }
        }
        let suspension = if m.optimal_suspension() {
            Suspension::PAPER_OPTIMUM
        } else {
            Suspension::INITIAL
        };
        Ok(suspension.apply(settings))
    }
}

/// Names of [`EpisodeResult::scalars`], in order (the columns of a batch's arrays).
pub const SCALAR_FIELDS: [&str; 17] = [
    "mean_bump_accel_peak_m_per_s2",
    "mean_bump_displacement_peak_m",
    "traverse_time_s",
    "episode_time_s",
    "final_speed_m_per_s",
    "min_speed_m_per_s",
    "weighted_rms_m_per_s2",
    "vdv_m_per_s1_75",
    "crest_factor",
    "seat_weighted_rms_m_per_s2",
    "seat_vdv_m_per_s1_75",
    "seat_crest_factor",
    "max_constraint_residual",
    "min_tyre_load_n",
    "initial_speed_kmh",
    "bump_height_m",
    "bump_spacing_m",
];

/// One episode's summary under a built-in policy: the paper's metrics and more.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// The policy's name ([`PolicySpec::name`]).
    pub policy: String,
    /// The env's seed (it draws the randomised settings).
    pub seed: u64,
    /// Peak |a_z| of the CG in each bump's window (m/s^2).
    pub bump_accel_peaks_m_per_s2: Vec<f64>,
    /// Their mean (m/s^2), the paper's comparison metric.
    pub mean_bump_accel_peak_m_per_s2: f64,
    /// Peak |z| of the CG from static in each bump's window (m).
    pub bump_displacement_peaks_m: Vec<f64>,
    /// Their mean (m), the paper's z_c.
    pub mean_bump_displacement_peak_m: f64,
    /// Front axle at the first bump's start to rear axle off the last bump's end (s); `None`
    /// if not reached.
    pub traverse_time_s: Option<f64>,
    /// Simulated time of the episode (s).
    pub episode_time_s: f64,
    /// Speed at the end (m/s).
    pub final_speed_m_per_s: f64,
    /// Lowest speed of the episode (m/s).
    pub min_speed_m_per_s: f64,
    /// ISO 2631-1 Wk-weighted RMS of the CG's a_z (m/s^2).
    pub weighted_rms_m_per_s2: f64,
    /// ISO 2631-1 vibration dose value of the CG's a_z (m/s^1.75).
    pub vdv_m_per_s1_75: f64,
    /// ISO 2631-1 crest factor of the CG's a_z (-).
    pub crest_factor: f64,
    /// Wk-weighted RMS at the driver seat (m/s^2).
    pub seat_weighted_rms_m_per_s2: f64,
    /// VDV at the driver seat (m/s^1.75).
    pub seat_vdv_m_per_s1_75: f64,
    /// Crest factor at the driver seat (-).
    pub seat_crest_factor: f64,
    /// Largest loop-closure residual over the episode (-).
    pub max_constraint_residual: f64,
    /// Smallest tyre load over the episode (N; 0: a tyre left the ground).
    pub min_tyre_load_n: f64,
    /// The episode's initial speed (km/h; drawn if a range was given).
    pub initial_speed_kmh: f64,
    /// The episode's bump height (m; drawn if a range was given).
    pub bump_height_m: f64,
    /// The episode's bump spacing (m; drawn if a range was given).
    pub bump_spacing_m: f64,
    /// Whether the vehicle got past the last bump without a simulation error.
    pub completed: bool,
    /// The simulation's error if the episode ended on one.
    pub error: Option<String>,
}

impl EpisodeResult {
    /// The scalar fields in the order of [`SCALAR_FIELDS`] (`traverse_time_s` NaN if `None`).
    pub fn scalars(&self) -> [f64; SCALAR_FIELDS.len()] {
        [
            self.mean_bump_accel_peak_m_per_s2,
            self.mean_bump_displacement_peak_m,
            self.traverse_time_s.unwrap_or(f64::NAN),
            self.episode_time_s,
            self.final_speed_m_per_s,
            self.min_speed_m_per_s,
            self.weighted_rms_m_per_s2,
            self.vdv_m_per_s1_75,
            self.crest_factor,
            self.seat_weighted_rms_m_per_s2,
            self.seat_vdv_m_per_s1_75,
            self.seat_crest_factor,
            self.max_constraint_residual,
            self.min_tyre_load_n,
            self.initial_speed_kmh,
            self.bump_height_m,
            self.bump_spacing_m,
        ]
    }
}

/// Runs one episode of `settings` (checked and completed by
/// [`PolicySpec::episode_settings`]) with `policy`, the env seeded with `seed`, handing every
/// physics step's outputs to `observe` as well.
pub fn simulate_observed(
    settings: &EpisodeSettings,
    policy: &PolicySpec,
    seed: u64,
    observe: &mut dyn FnMut(&Outputs),
) -> Result<EpisodeResult, PolicyError> {
    simulate_watched(settings, policy, seed, &mut |env: &Env| {
        observe(env.simulation().outputs())
    })
}

/// [`simulate_observed`], handing `watch` the env itself after every physics step (what
/// `ridegym simulate --video` draws its frames from).
pub fn simulate_watched(
    settings: &EpisodeSettings,
    policy: &PolicySpec,
    seed: u64,
    watch: &mut dyn FnMut(&Env),
) -> Result<EpisodeResult, PolicyError> {
    let settings = policy.episode_settings(settings)?;
    let mut driver = policy.build()?;
    let mut seat = ComfortAccumulator::new(1.0 / settings.physics_step_s)?;
    let mut min_speed = f64::INFINITY;
    let mut max_residual: f64 = 0.0;
    let mut min_load = f64::INFINITY;
    let summary = run_episode_watched(&settings, seed, driver.as_mut(), &mut |env: &Env| {
        let o = env.simulation().outputs();
        seat.push(o.seat_accel_z);
        min_speed = min_speed.min(o.speed);
        max_residual = max_residual.max(o.constraint_residual);
        min_load = o.tyre_load.iter().fold(min_load, |m, &l| m.min(l));
        watch(env);
    })?;
    let seat = seat.metrics();
    Ok(EpisodeResult {
        policy: policy.name().to_string(),
        seed,
        completed: summary.traverse_time_s.is_some() && summary.error.is_none(),
        bump_accel_peaks_m_per_s2: summary.bump_accel_peaks_m_per_s2,
        mean_bump_accel_peak_m_per_s2: summary.mean_bump_accel_peak_m_per_s2,
        bump_displacement_peaks_m: summary.bump_displacement_peaks_m,
        mean_bump_displacement_peak_m: summary.mean_bump_displacement_peak_m,
        traverse_time_s: summary.traverse_time_s,
        episode_time_s: summary.episode_time_s,
        final_speed_m_per_s: summary.final_speed_m_per_s,
        min_speed_m_per_s: min_speed,
        weighted_rms_m_per_s2: summary.weighted_rms_m_per_s2,
        vdv_m_per_s1_75: summary.vdv_m_per_s1_75,
        crest_factor: summary.crest_factor,
        seat_weighted_rms_m_per_s2: seat.weighted_rms,
        seat_vdv_m_per_s1_75: seat.vdv,
        seat_crest_factor: seat.crest_factor,
        max_constraint_residual: max_residual,
        min_tyre_load_n: min_load,
        initial_speed_kmh: summary.draw.initial_speed_kmh,
        bump_height_m: summary.draw.bump_height_m,
        bump_spacing_m: summary.draw.bump_spacing_m,
        error: summary.error,
    })
}

/// [`simulate_observed`] without an observer.
pub fn simulate(
    settings: &EpisodeSettings,
    policy: &PolicySpec,
    seed: u64,
) -> Result<EpisodeResult, PolicyError> {
    simulate_observed(settings, policy, seed, &mut |_| {})
}

/// One item of a batch: its settings, policy and seed.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchItem {
    /// The episode's settings.
    pub settings: EpisodeSettings,
    /// The policy.
    pub policy: PolicySpec,
    /// The env's seed.
    pub seed: u64,
}

/// Checks every item's settings against its policy before anything runs; the first refusal
/// comes back with its item's index.
pub fn check_batch(items: &[BatchItem]) -> Result<(), (usize, PolicyError)> {
    for (i, item) in items.iter().enumerate() {
        item.policy
            .episode_settings(&item.settings)
            .map_err(|e| (i, e))?;
    }
    Ok(())
}

/// Runs every item ([`simulate`]) on a local pool of `threads` threads (0: one per core) and
/// returns the results in input order, each item's failure in its own slot. The outer error is
/// the pool's (it could not be built).
pub fn simulate_batch(
    items: &[BatchItem],
    threads: usize,
) -> Result<Vec<Result<EpisodeResult, PolicyError>>, PolicyError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| invalid("threads", threads, &e.to_string()))?;
    Ok(pool.install(|| {
        items
            .par_iter()
            // One item per task: episodes cost the same order, and rayon's work stealing
            // balances the rest.
            .with_max_len(1)
            .map(|item| simulate(&item.settings, &item.policy, item.seed))
            .collect()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cheap episodes for the tests: one bump close to the start, the 5 ms step.
    fn cheap(speed_kmh: f64) -> EpisodeSettings {
        EpisodeSettings {
            n_bumps: 1,
            first_bump_x_m: 3.0,
            run_out_m: 1.0,
            physics_step_s: 0.005,
            control_period_s: 0.02,
            initial_speed_kmh: speed_kmh,
            ..EpisodeSettings::default()
        }
    }

    #[test]
    fn batch_results_do_not_depend_on_the_thread_count() {
        let items: Vec<BatchItem> = (0..6)
            .map(|i| BatchItem {
                settings: EpisodeSettings {
                    initial_speed_range_kmh: Some([15.0, 45.0]),
                    ..cheap(25.0)
                },
                policy: PolicySpec::parse(["constant", "pid", "lqr"][i % 3], None).unwrap(),
                seed: i as u64,
            })
            .collect();
        let one = simulate_batch(&items, 1).unwrap();
        let two = simulate_batch(&items, 2).unwrap();
        let one: Vec<EpisodeResult> = one.into_iter().map(Result::unwrap).collect();
        let two: Vec<EpisodeResult> = two.into_iter().map(Result::unwrap).collect();
        // Bit for bit: compare the bits, so that a NaN would not pass as unequal-but-fine.
        let bits = |r: &[EpisodeResult]| -> Vec<Vec<u64>> {
            r.iter()
                .map(|x| x.scalars().iter().map(|v| v.to_bits()).collect())
                .collect()
        };
        assert_eq!(bits(&one), bits(&two));
        assert_eq!(one, two);
        // The seeds drew different speeds, so the items are not all the same run.
        assert_ne!(one[0].initial_speed_kmh, one[3].initial_speed_kmh);
    }

    #[test]
    fn a_method_refuses_a_suspension_key_and_the_batch_check_names_the_item() {
        let mut bad = cheap(25.0);
        bad.c_r = Some(5800.0);
        let items = vec![
            BatchItem {
                settings: cheap(25.0),
                policy: PolicySpec::parse("C", None).unwrap(),
                seed: 0,
            },
            BatchItem {
                settings: bad,
                policy: PolicySpec::parse("C", None).unwrap(),
                seed: 0,
            },
        ];
        let (i, e) = check_batch(&items).unwrap_err();
        assert_eq!(i, 1);
        let text = e.to_string();
        assert!(text.contains("`c_r`") && text.contains("5800"), "{text}");
    }

    #[test]
    fn unknown_policy_and_stray_config_are_refused_by_name() {
        let e = PolicySpec::parse("mpc", None).unwrap_err().to_string();
        assert!(e.contains("mpc") && e.contains(POLICY_NAMES), "{e}");
        let e = PolicySpec::parse("constant", Some("{\"x\": 1}"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("policy_config"), "{e}");
        let e = PolicySpec::parse("pid", Some("{\"closed_loop_tau_s\": -1}"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("closed_loop_tau_s"), "{e}");
    }
}
