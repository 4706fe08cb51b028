//! Episode settings: everything an episode can vary, validated field by field.

use std::collections::BTreeMap;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::CoreError;
use crate::error::check_range;
use crate::iso8608::{self, Iso8608Spec, RoadClass};
use crate::road::{BumpSeries, ObstacleSpec, Road, RoadConfig};
use crate::sim::{Integrator, PhysicsSchedule, SimSettings};
use crate::vehicle::VehicleConfig;

/// Dotted vehicle path of the front torsion-bar stiffness, the paper's k_f (N m/rad).
pub const K_F_PATH: &str = "front.torsion_bar_stiffness_n_m_per_rad";
/// Dotted vehicle path of the front damper coefficient, the paper's c_f (N s/m).
pub const C_F_PATH: &str = "front.damper_n_s_per_m";
/// Dotted vehicle path of the rear damper coefficient, the paper's c_r (N s/m).
pub const C_R_PATH: &str = "rear.damper_n_s_per_m";

/// Allowed range of k_f (N m/rad).
pub const K_F_RANGE: [f64; 2] = [1000.0, 20000.0];
/// Allowed range of c_f and c_r (N s/m).
pub const DAMPER_RANGE: [f64; 2] = [0.0, 50000.0];
/// Allowed range of the initial speed (km/h).
pub const INITIAL_SPEED_RANGE_KMH: [f64; 2] = [1.0, 80.0];
/// Allowed range of the number of bumps.
pub const N_BUMPS_RANGE: [usize; 2] = [1, 50];
/// Allowed range of a bump height (m): from a rumble strip to a tall hump.
pub const BUMP_HEIGHT_RANGE_M: [f64; 2] = [0.005, 0.15];
/// Allowed range of a bump chord width (m).
pub const BUMP_WIDTH_RANGE_M: [f64; 2] = [0.1, 5.0];
/// Allowed range of the centre-to-centre bump spacing (m); it must also exceed the width.
pub const BUMP_SPACING_RANGE_M: [f64; 2] = [0.5, 100.0];
/// Allowed range of the run-in from the front axle's start (x = 0) to the first bump's start (m).
pub const FIRST_BUMP_X_RANGE_M: [f64; 2] = [3.0, 200.0];
/// Allowed range of the run-out after the last bump (m).
pub const RUN_OUT_RANGE_M: [f64; 2] = [0.0, 100.0];
/// Allowed range of the control period (s).
pub const CONTROL_PERIOD_RANGE_S: [f64; 2] = [1e-3, 1.0];
/// Allowed range of the physics step (s).
pub const PHYSICS_STEP_RANGE_S: [f64; 2] = [1e-4, 1e-2];
/// Allowed range of the time limit (s).
pub const TIME_LIMIT_RANGE_S: [f64; 2] = [1.0, 3600.0];
/// Allowed range of the time weight (m/s^2).
pub const TIME_WEIGHT_RANGE: [f64; 2] = [0.0, 100.0];
/// Allowed range of the braking and driving acceleration limits (m/s^2).
pub const ACCEL_LIMIT_RANGE: [f64; 2] = [0.1, 10.0];
/// Allowed range of the speed floor (km/h).
pub const MIN_SPEED_RANGE_KMH: [f64; 2] = [0.0, 30.0];
/// Allowed range of the comfort scale a_ref (m/s^2).
pub const COMFORT_SCALE_RANGE_M_PER_S2: [f64; 2] = [0.1, 1000.0];
/// Allowed range of the preview horizon (m).
pub const PREVIEW_HORIZON_RANGE_M: [f64; 2] = [1.0, 1000.0];

/// The value of one `vehicle` override: a number for a scalar field of the vehicle file, a list
/// of numbers for a vector field (e.g. `chassis.inertia_kg_m2`, all its elements at once).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum VehicleValue {
    /// A scalar field.
    Number(f64),
    /// A vector field, element by element.
    Numbers(Vec<f64>),
}

impl From<f64> for VehicleValue {
    fn from(x: f64) -> Self {
        VehicleValue::Number(x)
    }
}

impl From<Vec<f64>> for VehicleValue {
    fn from(x: Vec<f64>) -> Self {
        VehicleValue::Numbers(x)
    }
}

/// Which measure of the CG vertical acceleration a_z the reward penalises over a control step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardMeasure {
    /// Mean of |a_z| over the physics steps of the control step (m/s^2).
    #[default]
    MeanAbs,
    /// Root mean square of a_z over the control step (m/s^2).
    Rms,
    /// v0: RMS of the ISO 2631-1 Wk-weighted a_z over the control step (m/s^2); the Wk filter
    /// runs through the whole episode, so its state carries over between control steps.
    /// v1: the step's increment of the episode's running Wk-weighted RMS.
    WkRms,
    /// v1 only: the step's increment of the mean over the bumps of the running peak |a_z| in
    /// each bump's window (the summary's `mean_bump_accel_peak_m_per_s2`).
    Peak,
    /// v1 only: the step's increment of the episode's running ISO 2631-1 vibration dose value.
    Vdv,
}

/// The environment version: `v0` (the first, kept bit for bit) or `v1` (symmetric action, no
/// absorbing standstill, the comparison's metric as reward, order-one observations).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnvVersion {
    /// `ridegym/SpeedBumps-v0`.
    #[default]
    V0,
    /// `ridegym/SpeedBumps-v1`.
    V1,
}

/// Settings of one episode. Every field has a default (the paper's 25 km/h run over five
/// 60 mm x 400 mm arc bumps); unknown fields are rejected when deserialised.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeSettings {
    /// Front torsion-bar stiffness k_f (N m/rad), in [1000, 20000]; `None`: the vehicle's own
    /// (4901 for the paper's vehicle).
    pub k_f: Option<f64>,
    /// Front damper coefficient c_f (N s/m), in [0, 50000]; `None`: the vehicle's own (4400).
    pub c_f: Option<f64>,
    /// Rear damper coefficient c_r (N s/m), in [0, 50000]; `None`: the vehicle's own (7400).
    pub c_r: Option<f64>,
    /// A whole vehicle file (TOML text) to start from instead of the paper's vehicle.
    pub vehicle_toml: Option<String>,
    /// Vehicle parameter overrides, dotted path -> number, or list of numbers for a vector
    /// field (see `VehicleConfig::set`); applied after `vehicle_toml` and before k_f, c_f, c_r.
    pub vehicle: BTreeMap<String, VehicleValue>,
    /// Initial speed (km/h), in [1, 80].
    pub initial_speed_kmh: f64,
    /// If set, the initial speed (km/h) is drawn uniformly from `[lo, hi]` each episode.
    pub initial_speed_range_kmh: Option<[f64; 2]>,
    /// Number of bumps, in [1, 50].
    pub n_bumps: usize,
    /// Bump height (m), in [0.005, 0.15] and below `bump_width_m / 2` (an arc bump is less
    /// than a half circle).
    pub bump_height_m: f64,
    /// If set, the bump height (m) is drawn uniformly from `[lo, hi]` each episode (one height
    /// for all bumps of the episode); `hi` below `bump_width_m / 2`.
    pub bump_height_range_m: Option<[f64; 2]>,
    /// Bump chord width (m), in [0.1, 5].
    pub bump_width_m: f64,
    /// Centre-to-centre bump spacing (m), in [0.5, 100] and larger than the width.
    pub bump_spacing_m: f64,
    /// If set, the spacing (m) is drawn uniformly from `[lo, hi]` each episode.
    pub bump_spacing_range_m: Option<[f64; 2]>,
    /// Distance from the front axle's start position (x = 0) to the first bump's start (m), in
    /// [3, 200].
    pub first_bump_x_m: f64,
    /// Road left after the last bump's end (m), in [0, 100]: the episode terminates when the
    /// rear axle passes `last bump end + run_out_m`, so the body has settled a little.
    pub run_out_m: f64,
    /// Control period (s), in [0.001, 1], an integer multiple of `physics_step_s`.
    pub control_period_s: f64,
    /// Physics step (s), in [1e-4, 1e-2].
    pub physics_step_s: f64,
    /// Time limit (s), in [1, 3600]: the episode is truncated when it is reached.
    pub time_limit_s: f64,
    /// Acceleration measure of the reward.
    pub reward_measure: RewardMeasure,
    /// Time weight w (m/s^2), in [0, 100]: the reward per control step is
    /// `-(measure + w) * dt_step`. The default, 1 m/s^2, prices one second of travel as one
    /// second of 1 m/s^2 mean |a_z|; it makes standing still for 60 s (-60) worse than driving
    /// through the paper's road at 25 km/h (about -(10 s + integral of |a_z|)).
    pub time_weight: f64,
    /// Largest braking deceleration (m/s^2, positive), in [0.1, 10]: action -1. Default 4.0,
    /// a firm but comfortable service braking.
    pub a_brake_max_m_per_s2: f64,
    /// Largest driving acceleration (m/s^2), in [0.1, 10]: action +1. Default 2.0, a
    /// comfortable acceleration of a passenger car.
    pub a_drive_max_m_per_s2: f64,
    /// Road preview horizon (m), in [1, 1000]: bump distances beyond it (or of no bump) read as
    /// the horizon.
    pub preview_horizon_m: f64,
    /// The environment version, which selects the defaults of the other fields and the
    /// semantics of action, reward and observation (see the module docs). Fixed for the life
    /// of an env: reset options and settings updates cannot change it.
    pub env_version: EnvVersion,
    /// Speed floor (km/h), in [0, 30]: below `min_speed_kmh + 1` the braking part of the
    /// command fades linearly to zero at the floor, so the vehicle cannot stop (v1 default 5;
    /// v0 default 0, where a fade to 0 km/h is only the brakes' own).
    pub min_speed_kmh: f64,
    /// v1: the comfort scale a_ref (m/s^2), in [0.1, 1000], that divides the acceleration
    /// measure of the reward. Default 10.
    pub comfort_scale_m_per_s2: f64,
    /// v1: the time weight w_time (per s), in [0, 100]: the reward per step is
    /// `-(increment of measure / a_ref + w_time * dt)`. Default 0.14: the slope of the
    /// constant-speed curve (mean peak / a_ref against episode time) at the paper's 25 km/h, so
    /// that 25 km/h is the best cruise on the paper's road (0.2, the first value, made it
    /// 30-40 km/h, where speed planning has the least room).
    pub time_weight_per_s: f64,

    // ---- Roads (issue 11): `road`, `road_seed`, `road_length_m`, `obstacles`, `road_toml`.
    /// The road: `"bumps"` (default: the arc series of `n_bumps`, `bump_*`, `first_bump_x_m`),
    /// `"flat"`, or `"iso8608:A"` .. `"iso8608:H"` (an ISO 8608 random road of that class on
    /// two correlated tracks, fading in from x = 0 over 10 m; the front axle starts
    /// `first_bump_x_m` before x = 0 when there are no obstacles). `obstacles` are added to it.
    pub road: String,
    /// Seed of a random road; `None`: a new road each episode, its seed drawn from the env's
    /// RNG (after the other draws).
    pub road_seed: Option<u64>,
    /// Length of a random or flat road from x = 0 (m), in [10, 20000]; the episode terminates
    /// when the rear axle passes it (or the last obstacle's end + `run_out_m`, if further).
    pub road_length_m: f64,
    /// Discrete obstacles (arcs, humps, cushions, potholes: `crate::road::ObstacleSpec`, with
    /// their x measured from the front axle's start at x = 0, each starting at x >= 3 m), on
    /// one track or both, added to the road.
    pub obstacles: Vec<ObstacleSpec>,
    /// A whole road file (TOML text, see `RoadConfig`) instead of `road` and `obstacles`; the
    /// front axle starts at x = 0 (its obstacles start at x >= 3 m).
    pub road_toml: Option<String>,
    /// The fixed-step integrator of the physics: `rk4` (v0's default, kept bit for bit) or
    /// `heun` (v1's default: the accuracy contract at half the evaluations). `physics_step_s`
    /// is checked against this method's stability region at reset.
    pub integrator: Integrator,
    /// Where the integrator takes its steps: `fixed` (the default: `physics_step_s`
    /// everywhere, bit for bit as before) or `obstacle` (one step of twice `physics_step_s`
    /// where no tyre is near an obstacle, on the same output grid; only with `integrator =
    /// "heun"`, and its double step is checked against Heun's stability region at reset). See
    /// [`PhysicsSchedule`].
    pub physics_schedule: PhysicsSchedule,
}

impl Default for EpisodeSettings {
    fn default() -> Self {
        EpisodeSettings {
            k_f: None,
            c_f: None,
            c_r: None,
            vehicle_toml: None,
            vehicle: BTreeMap::new(),
            initial_speed_kmh: 25.0,
            initial_speed_range_kmh: None,
            n_bumps: 5,
            bump_height_m: 0.06,
            bump_height_range_m: None,
            bump_width_m: 0.4,
            bump_spacing_m: 10.0,
            bump_spacing_range_m: None,
            first_bump_x_m: 10.0,
            run_out_m: 10.0,
            control_period_s: 0.1,
            physics_step_s: 1e-3,
            time_limit_s: 60.0,
            reward_measure: RewardMeasure::MeanAbs,
            time_weight: 1.0,
            a_brake_max_m_per_s2: 4.0,
            a_drive_max_m_per_s2: 2.0,
            preview_horizon_m: 50.0,
            env_version: EnvVersion::V0,
            min_speed_kmh: 0.0,
            comfort_scale_m_per_s2: 10.0,
            time_weight_per_s: 0.14,
            integrator: Integrator::Rk4,
            physics_schedule: PhysicsSchedule::Fixed,
            road: ROAD_BUMPS.into(),
            road_seed: None,
            road_length_m: DEFAULT_ROAD_LENGTH_M,
            obstacles: Vec::new(),
            road_toml: None,
        }
    }
}

impl EpisodeSettings {
    /// The defaults of `version`: v0's are [`EpisodeSettings::default`]; v1 changes the action
    /// limits to a symmetric 2 m/s^2, the speed floor to 5 km/h, the reward measure to `peak`
    /// and the integrator to Heun.
    pub fn defaults_for(version: EnvVersion) -> Self {
        match version {
            EnvVersion::V0 => Self::default(),
            EnvVersion::V1 => EpisodeSettings {
                env_version: EnvVersion::V1,
                a_brake_max_m_per_s2: 2.0,
                a_drive_max_m_per_s2: 2.0,
                min_speed_kmh: 5.0,
                reward_measure: RewardMeasure::Peak,
                integrator: Integrator::Heun2,
                ..Self::default()
            },
        }
    }
}

fn check_pair(field: &str, pair: [f64; 2], lo: f64, hi: f64) -> Result<(), CoreError> {
    check_range(field, pair[0], lo, hi)?;
    check_range(field, pair[1], lo, hi)?;
    if pair[0] > pair[1] {
        return Err(CoreError::invalid(
            field,
            format!("[{}, {}]", pair[0], pair[1]),
            format!("[lo, hi] with lo <= hi, both in [{lo}, {hi}]"),
        ));
    }
    Ok(())
}

impl EpisodeSettings {
    /// Checks every field, naming the first bad one and its allowed range; also builds the
    /// vehicle configuration, so unknown vehicle paths are reported here.
    pub fn validate(&self) -> Result<(), CoreError> {
        if let Some(k) = self.k_f {
            check_range("k_f", k, K_F_RANGE[0], K_F_RANGE[1])?;
        }
        if let Some(c) = self.c_f {
            check_range("c_f", c, DAMPER_RANGE[0], DAMPER_RANGE[1])?;
        }
        if let Some(c) = self.c_r {
            check_range("c_r", c, DAMPER_RANGE[0], DAMPER_RANGE[1])?;
        }
        let [slo, shi] = INITIAL_SPEED_RANGE_KMH;
        check_range("initial_speed_kmh", self.initial_speed_kmh, slo, shi)?;
        if let Some(r) = self.initial_speed_range_kmh {
            check_pair("initial_speed_range_kmh", r, slo, shi)?;
        }
        if self.n_bumps < N_BUMPS_RANGE[0] || self.n_bumps > N_BUMPS_RANGE[1] {
            return Err(CoreError::invalid(
                "n_bumps",
                self.n_bumps,
                format!("integer in [{}, {}]", N_BUMPS_RANGE[0], N_BUMPS_RANGE[1]),
            ));
        }
        let [hlo, hhi] = BUMP_HEIGHT_RANGE_M;
        check_range("bump_height_m", self.bump_height_m, hlo, hhi)?;
        if let Some(r) = self.bump_height_range_m {
            check_pair("bump_height_range_m", r, hlo, hhi)?;
        }
        let [wlo, whi] = BUMP_WIDTH_RANGE_M;
        check_range("bump_width_m", self.bump_width_m, wlo, whi)?;
        // An arc bump is less than a half circle (its profile is then a function of x): every
        // height the episode can draw stays below half the width.
        let (height_key, tallest) = match self.bump_height_range_m {
            Some([_, hi]) => ("bump_height_range_m", hi),
            None => ("bump_height_m", self.bump_height_m),
        };
        if tallest >= 0.5 * self.bump_width_m {
            return Err(CoreError::invalid(
                height_key,
                format!("{tallest} with bump_width_m = {}", self.bump_width_m),
                format!(
                    "bump height < bump_width_m / 2 = {} (an arc bump is less than a half circle)",
                    0.5 * self.bump_width_m
                ),
            ));
        }
        // Spacing must exceed the width so that bumps do not overlap.
        let slo = BUMP_SPACING_RANGE_M[0].max(self.bump_width_m);
        let shi = BUMP_SPACING_RANGE_M[1];
        let spacing_allowed = format!(
            "finite, in [{}, {shi}] and > bump_width_m",
            BUMP_SPACING_RANGE_M[0]
        );
        let spacing_ok =
            |v: f64| v.is_finite() && v > slo && v >= BUMP_SPACING_RANGE_M[0] && v <= shi;
        if !spacing_ok(self.bump_spacing_m) {
            return Err(CoreError::invalid(
                "bump_spacing_m",
                self.bump_spacing_m,
                spacing_allowed,
            ));
        }
        if let Some(r) = self.bump_spacing_range_m
            && !(spacing_ok(r[0]) && spacing_ok(r[1]) && r[0] <= r[1])
        {
            return Err(CoreError::invalid(
                "bump_spacing_range_m",
                format!("[{}, {}]", r[0], r[1]),
                format!("[lo, hi] with lo <= hi, both {spacing_allowed}"),
            ));
        }
        let [flo, fhi] = FIRST_BUMP_X_RANGE_M;
        check_range("first_bump_x_m", self.first_bump_x_m, flo, fhi)?;
        check_range(
            "run_out_m",
            self.run_out_m,
            RUN_OUT_RANGE_M[0],
            RUN_OUT_RANGE_M[1],
        )?;
        let [plo, phi] = PHYSICS_STEP_RANGE_S;
        check_range("physics_step_s", self.physics_step_s, plo, phi)?;
        let [clo, chi] = CONTROL_PERIOD_RANGE_S;
        check_range("control_period_s", self.control_period_s, clo, chi)?;
        let ratio = self.control_period_s / self.physics_step_s;
        if ratio < 0.5 || (ratio - ratio.round()).abs() > 1e-6 * ratio {
            return Err(CoreError::invalid(
                "control_period_s",
                self.control_period_s,
                format!(
                    "an integer multiple of physics_step_s = {}",
                    self.physics_step_s
                ),
            ));
        }
        let [tlo, thi] = TIME_LIMIT_RANGE_S;
        check_range("time_limit_s", self.time_limit_s, tlo, thi)?;
        if self.time_limit_s < self.control_period_s {
            return Err(CoreError::invalid(
                "time_limit_s",
                self.time_limit_s,
                "at least control_period_s",
            ));
        }
        check_range(
            "time_weight",
            self.time_weight,
            TIME_WEIGHT_RANGE[0],
            TIME_WEIGHT_RANGE[1],
        )?;
        let [alo, ahi] = ACCEL_LIMIT_RANGE;
        check_range("a_brake_max_m_per_s2", self.a_brake_max_m_per_s2, alo, ahi)?;
        check_range("a_drive_max_m_per_s2", self.a_drive_max_m_per_s2, alo, ahi)?;
        let [vlo, vhi] = PREVIEW_HORIZON_RANGE_M;
        check_range("preview_horizon_m", self.preview_horizon_m, vlo, vhi)?;
        let [mlo, mhi] = MIN_SPEED_RANGE_KMH;
        check_range("min_speed_kmh", self.min_speed_kmh, mlo, mhi)?;
        let [clo, chi] = COMFORT_SCALE_RANGE_M_PER_S2;
        check_range(
            "comfort_scale_m_per_s2",
            self.comfort_scale_m_per_s2,
            clo,
            chi,
        )?;
        check_range(
            "time_weight_per_s",
            self.time_weight_per_s,
            TIME_WEIGHT_RANGE[0],
            TIME_WEIGHT_RANGE[1],
        )?;
        let measure_ok = match self.env_version {
            EnvVersion::V0 => !matches!(
                self.reward_measure,
                RewardMeasure::Peak | RewardMeasure::Vdv
            ),
            EnvVersion::V1 => !matches!(
                self.reward_measure,
                RewardMeasure::MeanAbs | RewardMeasure::Rms
            ),
        };
        if !measure_ok {
            return Err(CoreError::invalid(
                "reward_measure",
                format!(
                    "{:?} with env_version {:?}",
                    self.reward_measure, self.env_version
                ),
                reward_measures_allowed(),
            ));
        }
        self.validate_road()?;
        if self.integrator.setting_name().is_none() {
            return Err(setting_refusal(
                "integrator",
                format!("{:?}", self.integrator),
            ));
        }
        self.physics_schedule.check_with(self.integrator)?;
        self.vehicle_config()?;
        Ok(())
    }

    /// The vehicle of these settings: `vehicle_toml` (or the paper's vehicle), then the
    /// `vehicle` overrides, then k_f, c_f, c_r; validated.
    pub fn vehicle_config(&self) -> Result<VehicleConfig, CoreError> {
        let mut v = match &self.vehicle_toml {
            Some(text) => VehicleConfig::from_toml_str(text)?,
            None => VehicleConfig::paper_default(),
        };
        // Say where a bad path came from: the user's key is `vehicle.<path>`.
        let named = |e: CoreError| match e {
            CoreError::InvalidValue {
                field,
                value,
                allowed,
            } => CoreError::InvalidValue {
                field: format!("vehicle.{field}"),
                value,
                allowed,
            },
            other => other,
        };
        for (path, value) in &self.vehicle {
            match value {
                VehicleValue::Number(x) => v.set(path, *x).map_err(named)?,
                VehicleValue::Numbers(xs) => {
                    let len = vector_len(&v, path);
                    if len != Some(xs.len()) {
                        return Err(CoreError::invalid(
                            format!("vehicle.{path}"),
                            format!("a list of {} numbers", xs.len()),
                            match len {
                                Some(n) => format!("a list of {n} numbers"),
                                None => "a vector field of the vehicle file".into(),
                            },
                        ));
                    }
                    for (i, x) in xs.iter().enumerate() {
                        v.set(&format!("{path}.{i}"), *x).map_err(named)?;
                    }
                }
            }
        }
        for (path, value) in [
            (K_F_PATH, self.k_f),
            (C_F_PATH, self.c_f),
            (C_R_PATH, self.c_r),
        ] {
            if let Some(value) = value {
                v.set(path, value)?;
            }
        }
        v.validate()?;
        Ok(v)
    }

    /// Number of physics steps per control step.
    pub fn physics_steps_per_control(&self) -> usize {
        (self.control_period_s / self.physics_step_s)
            .round()
            .max(1.0) as usize
    }

    /// Number of control steps before truncation (the time limit rounded up to whole steps).
    pub fn max_control_steps(&self) -> u64 {
        let n = self.time_limit_s / self.control_period_s;
        // Tolerate round-off so that 60 s / 0.1 s gives 600, not 601.
        (n - 1e-9 * n).ceil().max(1.0) as u64
    }

    /// The commanded acceleration (m/s^2) of a normalised action, clipped to [-1, 1]: piecewise
    /// linear, 0 = hold the cruise torque (the paper's method A), +1 = `a_drive_max_m_per_s2`,
    /// -1 = -`a_brake_max_m_per_s2`. Zero-centred so that an untrained policy's mean action
    /// (0) coasts instead of braking.
    pub fn accel_of_action(&self, action: f32) -> f64 {
        let a = f64::from(action.clamp(-1.0, 1.0));
        if a >= 0.0 {
            a * self.a_drive_max_m_per_s2
        } else {
            a * self.a_brake_max_m_per_s2
        }
    }

    /// The commanded acceleration `a_cmd_m_per_s2` (m/s^2) actually applied at `speed_m_per_s`:
    /// below `min_speed_kmh + 1` km/h its braking part fades linearly to zero at the floor, so
    /// the vehicle cannot be braked below it (driving commands pass unchanged). With a floor of
    /// 0 (v0's default) the command is returned as is, bit for bit.
    pub fn floored_accel(&self, a_cmd_m_per_s2: f64, speed_m_per_s: f64) -> f64 {
        if a_cmd_m_per_s2 >= 0.0 || self.min_speed_kmh <= 0.0 {
            return a_cmd_m_per_s2;
        }
        let above_floor_kmh = speed_m_per_s * 3.6 - self.min_speed_kmh;
        a_cmd_m_per_s2 * above_floor_kmh.clamp(0.0, 1.0)
    }

    /// Whether [`Self::floored_accel`] returns `a_cmd_m_per_s2` unchanged at `speed_m_per_s`
    /// and at any speed within 0.5 km/h below it (a double physics step of the obstacle
    /// schedule changes the speed by far less: 2 ms at 10 m/s^2 is 0.07 km/h), so the command
    /// may be held over two grid steps.
    pub(crate) fn floor_inactive_near(&self, a_cmd_m_per_s2: f64, speed_m_per_s: f64) -> bool {
        a_cmd_m_per_s2 >= 0.0
            || self.min_speed_kmh <= 0.0
            || speed_m_per_s * 3.6 - self.min_speed_kmh >= 1.5
    }

    /// The normalised action that commands `a_cmd` (m/s^2), clipped to [-1, 1]; the inverse of
    /// [`Self::accel_of_action`] (0 for a_cmd = 0).
    pub fn action_of_accel(&self, a_cmd_m_per_s2: f64) -> f32 {
        let a = if a_cmd_m_per_s2 >= 0.0 {
            a_cmd_m_per_s2 / self.a_drive_max_m_per_s2
        } else {
            a_cmd_m_per_s2 / self.a_brake_max_m_per_s2
        };
        a.clamp(-1.0, 1.0) as f32
    }

    /// Draws this episode's randomised values (in a fixed order: height, spacing, speed; each
    /// only if its range is set) from `rng`.
    pub(crate) fn draw(&self, rng: &mut ChaCha8Rng) -> EpisodeDraw {
        let mut pick = |fixed: f64, range: Option<[f64; 2]>| match range {
            Some([lo, hi]) if hi > lo => rng.random_range(lo..=hi),
            Some([lo, _]) => lo,
            None => fixed,
        };
        let bump_height_m = pick(self.bump_height_m, self.bump_height_range_m);
        let bump_spacing_m = pick(self.bump_spacing_m, self.bump_spacing_range_m);
        let initial_speed_kmh = pick(self.initial_speed_kmh, self.initial_speed_range_kmh);
        // Roads: drawn last, and only for a random road without a seed, so the draws of the
        // other settings are those of the versions before roads existed.
        let road_seed = match (self.road_kind(), self.road_seed) {
            (_, Some(seed)) => seed,
            (Some(RoadKind::Iso(_)), None) => rng.random::<u64>(),
            _ => 0,
        };
        EpisodeDraw {
            bump_height_m,
            bump_spacing_m,
            initial_speed_kmh,
            road_seed,
        }
    }

    /// The inputs of `Simulation::new` for these settings and draw: two episodes whose keys are
    /// equal share one built simulation.
    pub(crate) fn build_key(&self, draw: &EpisodeDraw) -> BuildKey {
        BuildKey {
            vehicle_toml: self.vehicle_toml.clone(),
            vehicle: self.vehicle.clone(),
            suspension: [self.k_f, self.c_f, self.c_r],
            road: [
                self.n_bumps as f64,
                draw.bump_height_m,
                self.bump_width_m,
                draw.bump_spacing_m,
                self.first_bump_x_m,
            ],
            physics_step_s: self.physics_step_s,
            initial_speed_kmh: draw.initial_speed_kmh,
            roads: (
                self.road.clone(),
                draw.road_seed,
                self.road_length_m,
                self.obstacles.clone(),
                self.road_toml.clone(),
            ),
            integrator: self.integrator,
            physics_schedule: self.physics_schedule,
        }
    }

    /// The road of these settings and draw. (The one place that knows `RoadConfig`'s shape.)
    pub(crate) fn road_config(&self, draw: &EpisodeDraw) -> RoadConfig {
        RoadConfig {
            series: Some(BumpSeries {
                count: self.n_bumps as u32,
                height_m: draw.bump_height_m,
                width_m: self.bump_width_m,
                spacing_m: draw.bump_spacing_m,
                // The series is given by bump centres; the front axle starts at x = 0.
                first_bump_x_m: self.first_bump_x_m + 0.5 * self.bump_width_m,
            }),
            bumps: Vec::new(),
            end_x_m: None,
            ..RoadConfig::flat()
        }
    }

    /// The simulation settings of this draw.
    pub(crate) fn sim_settings(&self, draw: &EpisodeDraw) -> SimSettings {
        SimSettings {
            physics_step_s: self.physics_step_s,
            initial_speed_m_per_s: draw.initial_speed_kmh / 3.6,
            run_in_m: self.first_bump_x_m,
            // (`run_in_for` corrects it for the roads of the `road` settings.)
            integrator: self.integrator,
            physics_schedule: self.physics_schedule,
        }
    }
}

/// What a `vehicle` override accepts, in words.
const VEHICLE_VALUE_ALLOWED: &str = "a finite number, or a list of finite numbers for a vector \
                                     field of the vehicle file";

/// What a settings key accepts, in words (the `allowed` of its refusals); `None` for a key
/// that is not a setting. Ranges come from the same constants [`EpisodeSettings::validate`]
/// checks.
pub fn setting_allowed(key: &str) -> Option<String> {
    let num = |[lo, hi]: [f64; 2]| format!("a finite number in [{lo}, {hi}]");
    let pair = |[lo, hi]: [f64; 2]| {
        format!("null or a list [lo, hi] of two finite numbers, lo <= hi, both in [{lo}, {hi}]")
    };
    let own = |[lo, hi]: [f64; 2]| {
        format!("null (the vehicle's own value) or a finite number in [{lo}, {hi}]")
    };
    Some(match key {
        "k_f" => own(K_F_RANGE),
        "c_f" | "c_r" => own(DAMPER_RANGE),
        "vehicle_toml" => "null or a string holding a whole vehicle file (TOML)".into(),
        "vehicle" => "a map of dotted vehicle-file paths to a number, or to a list of numbers \
                      for a vector field"
            .into(),
        "initial_speed_kmh" => num(INITIAL_SPEED_RANGE_KMH),
        "initial_speed_range_kmh" => pair(INITIAL_SPEED_RANGE_KMH),
        "n_bumps" => format!("an integer in [{}, {}]", N_BUMPS_RANGE[0], N_BUMPS_RANGE[1]),
        "bump_height_m" => format!("{}, below bump_width_m / 2", num(BUMP_HEIGHT_RANGE_M)),
        "bump_height_range_m" => {
            format!("{}, hi below bump_width_m / 2", pair(BUMP_HEIGHT_RANGE_M))
        }
        "bump_width_m" => format!(
            "{}, above 2 * bump_height_m and below bump_spacing_m",
            num(BUMP_WIDTH_RANGE_M)
        ),
        "bump_spacing_m" => format!("{}, above bump_width_m", num(BUMP_SPACING_RANGE_M)),
        "bump_spacing_range_m" => {
            format!("{}, lo above bump_width_m", pair(BUMP_SPACING_RANGE_M))
        }
        "first_bump_x_m" => num(FIRST_BUMP_X_RANGE_M),
        "run_out_m" => num(RUN_OUT_RANGE_M),
        "control_period_s" => format!(
            "{}, an integer multiple of physics_step_s",
            num(CONTROL_PERIOD_RANGE_S)
        ),
        "physics_step_s" => num(PHYSICS_STEP_RANGE_S),
        "time_limit_s" => format!("{}, at least control_period_s", num(TIME_LIMIT_RANGE_S)),
        "reward_measure" => reward_measures_allowed(),
        "env_version" => "one of \"v0\", \"v1\", fixed for the life of an env".into(),
        "min_speed_kmh" => num(MIN_SPEED_RANGE_KMH),
        "comfort_scale_m_per_s2" => num(COMFORT_SCALE_RANGE_M_PER_S2),
        "time_weight_per_s" => num(TIME_WEIGHT_RANGE),
        "time_weight" => num(TIME_WEIGHT_RANGE),
        "road" => ROAD_ALLOWED.into(),
        "road_seed" => "null (a new road each episode) or an integer in [0, 2^64)".into(),
        "road_length_m" => num(iso8608::LENGTH_RANGE_M),
        "obstacles" => OBSTACLES_ALLOWED.into(),
        "road_toml" => "null or a string holding a whole road file (TOML)".into(),
        "a_brake_max_m_per_s2" | "a_drive_max_m_per_s2" => num(ACCEL_LIMIT_RANGE),
        "preview_horizon_m" => num(PREVIEW_HORIZON_RANGE_M),
        "integrator" => format!(
            "one of {}",
            Integrator::SETTING_VALUES
                .map(|v| format!("\"{v}\""))
                .join(", ")
        ),
        "physics_schedule" => format!(
            "one of {} (\"obstacle\" only with integrator = \"heun\")",
            PhysicsSchedule::SETTING_VALUES
                .map(|v| format!("\"{v}\""))
                .join(", ")
        ),
        _ => return None,
    })
}

fn reward_measures_allowed() -> String {
    "with env_version \"v0\" one of \"mean_abs\", \"rms\", \"wk_rms\"; with \"v1\" one of \"peak\", \
     \"wk_rms\", \"vdv\""
        .into()
}

/// The refusal of `value` (as the user wrote it) for the settings key `key`: names the key,
/// the value and what the key accepts (or, for an unknown key, the known keys).
pub fn setting_refusal(key: &str, value: impl ToString) -> CoreError {
    let vehicle_path = key.strip_prefix("vehicle.").is_some();
    let allowed = setting_allowed(key).unwrap_or_else(|| {
        if vehicle_path {
            return VEHICLE_VALUE_ALLOWED.into();
        }
        let keys = serde_json::to_value(EpisodeSettings::default())
            .ok()
            .and_then(|v| v.as_object().map(|m| m.keys().cloned().collect::<Vec<_>>()))
            .unwrap_or_default();
        format!("a known setting: one of {}", keys.join(", "))
    });
    CoreError::invalid(key, value, allowed)
}

impl EpisodeSettings {
    /// These settings with the fields of `overrides` (a map of settings keys to JSON values)
    /// replaced, validated. The `vehicle` map is merged path by path instead of replaced. The
    /// one merge of the Python bindings' reset options and the server's settings maps: every
    /// refusal names the user's own key, its value and what the key accepts.
    pub fn with_overrides(&self, overrides: &Map<String, Value>) -> Result<Self, CoreError> {
        if let Some(v) = overrides.get("env_version") {
            let version: EnvVersion =
                serde_json::from_value(v.clone()).map_err(|_| setting_refusal("env_version", v))?;
            if version != self.env_version {
                return Err(CoreError::invalid(
                    "env_version",
                    v,
                    format!(
                        "{:?}, this env's version (an env's version is fixed: make a new env)",
                        self.env_version
                    )
                    .to_lowercase(),
                ));
            }
        }
        let mut merged = serde_json::to_value(self)
            .map_err(|e| CoreError::Model(format!("settings serialisation: {e}")))?;
        for (key, value) in overrides {
            if setting_allowed(key).is_none() {
                return Err(setting_refusal(key, value));
            }
            let Value::Object(fields) = &mut merged else {
                return Err(CoreError::Model("settings are not a map".into()));
            };
            match (key.as_str(), value) {
                ("vehicle", Value::Object(paths)) => {
                    for (path, x) in paths {
                        let ok = match x {
                            Value::Number(_) => true,
                            Value::Array(xs) => !xs.is_empty() && xs.iter().all(Value::is_number),
                            _ => false,
                        };
                        if !ok {
                            return Err(CoreError::invalid(
                                format!("vehicle.{path}"),
                                x,
                                VEHICLE_VALUE_ALLOWED,
                            ));
                        }
                        if let Some(Value::Object(dst)) = fields.get_mut("vehicle") {
                            dst.insert(path.clone(), x.clone());
                        }
                    }
                }
                _ => {
                    fields.insert(key.clone(), value.clone());
                }
            }
            // Deserialise after each key so that a wrong type is blamed on its own key.
            if serde_json::from_value::<EpisodeSettings>(merged.clone()).is_err() {
                return Err(setting_refusal(key, value));
            }
        }
        let settings: EpisodeSettings = serde_json::from_value(merged)
            .map_err(|e| CoreError::Model(format!("settings: {e}")))?;
        settings.validate()?;
        Ok(settings)
    }

    /// Settings from a map of keys to JSON values, defaults for the keys not given (see
    /// [`Self::with_overrides`]).
    pub fn from_map(map: &Map<String, Value>) -> Result<Self, CoreError> {
        // The version chooses the defaults of every other key.
        let version = match map.get("env_version") {
            Some(v) => {
                serde_json::from_value(v.clone()).map_err(|_| setting_refusal("env_version", v))?
            }
            None => EnvVersion::V0,
        };
        Self::defaults_for(version).with_overrides(map)
    }
}

/// Length of the array at the dotted `path` of the vehicle file, or `None` if there is none.
fn vector_len(v: &VehicleConfig, path: &str) -> Option<usize> {
    let root = toml::Value::try_from(v).ok()?;
    let mut node = &root;
    for key in path.split('.') {
        node = node.as_table()?.get(key)?;
    }
    node.as_array().map(Vec::len)
}

/// The values drawn for one episode from the randomisation ranges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeDraw {
    /// Bump height of the episode (m).
    pub bump_height_m: f64,
    /// Bump spacing of the episode (m).
    pub bump_spacing_m: f64,
    /// Initial speed of the episode (km/h).
    pub initial_speed_kmh: f64,
    /// Seed of the episode's random road (0 when the road is not random).
    pub road_seed: u64,
}

/// Everything `Simulation::new` depends on, compared to decide whether to rebuild.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BuildKey {
    vehicle_toml: Option<String>,
    vehicle: BTreeMap<String, VehicleValue>,
    suspension: [Option<f64>; 3],
    road: [f64; 5],
    physics_step_s: f64,
    initial_speed_kmh: f64,
    /// `road`, the drawn road seed, `road_length_m`, `obstacles`, `road_toml`.
    roads: (String, u64, f64, Vec<ObstacleSpec>, Option<String>),
    integrator: Integrator,
    physics_schedule: PhysicsSchedule,
}

// ---- Roads (issue 11): the `road`, `road_seed`, `road_length_m`, `obstacles` and `road_toml`
// settings, kept in one block.

/// `road` value of the arc-bump series of the bump settings (the default).
pub const ROAD_BUMPS: &str = "bumps";

/// Default `road_length_m` (m): 200 m is 29 s at 25 km/h, 16 s at 45 km/h.
pub const DEFAULT_ROAD_LENGTH_M: f64 = 200.0;

/// What `road` accepts, in words.
const ROAD_ALLOWED: &str = "one of \"bumps\" (the bump settings), \"flat\", \"iso8608:A\", \
                            \"iso8608:B\", ..., \"iso8608:H\" (ISO 8608 classes A-H)";

/// What `obstacles` accepts, in words.
const OBSTACLES_ALLOWED: &str = "a list of obstacles, each a map with \"type\" one of \"arc\" \
    (centre_x_m, height_m, width_m, tracks), \"hump\" (centre_x_m, height_m, ramp_length_m, \
    top_length_m, tracks), \"cushion\" (centre_x_m, height_m, ramp_length_m, top_length_m, \
    centre_y_m, width_y_m) or \"pothole\" (centre_x_m, depth_m, length_m, tracks); tracks one \
    of \"both\" (default), \"left\", \"right\"";

/// The kind of road of the `road` setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum RoadKind {
    /// The arc series of the bump settings.
    Bumps,
    /// Flat.
    Flat,
    /// ISO 8608 random, of a class.
    Iso(RoadClass),
}

/// Smallest start x of an obstacle of the `obstacles` or `road_toml` settings (m): the front
/// axle starts at x = 0, and the simulation needs a run-in of at least 1 m.
const MIN_OBSTACLE_START_M: f64 = FIRST_BUMP_X_RANGE_M[0];

impl EpisodeSettings {
    /// The `road` setting parsed; `None` if it is not an allowed value.
    pub(crate) fn road_kind(&self) -> Option<RoadKind> {
        match self.road.as_str() {
            ROAD_BUMPS => Some(RoadKind::Bumps),
            "flat" => Some(RoadKind::Flat),
            other => other
                .strip_prefix("iso8608:")
                .and_then(RoadClass::from_letter)
                .map(RoadKind::Iso),
        }
    }

    /// Whether the road is the bump settings' series alone (the versions before roads).
    fn is_bump_series(&self) -> bool {
        self.road == ROAD_BUMPS && self.obstacles.is_empty() && self.road_toml.is_none()
    }

    /// Checks the road settings and builds the road once (errors name the user's keys:
    /// `road`, `road_length_m`, `obstacles[2].depth_m`, `road_toml.iso8608.class`, ...).
    fn validate_road(&self) -> Result<(), CoreError> {
        if self.road_kind().is_none() {
            return Err(CoreError::invalid(
                "road",
                format!("{:?}", self.road),
                ROAD_ALLOWED,
            ));
        }
        let [llo, lhi] = iso8608::LENGTH_RANGE_M;
        check_range("road_length_m", self.road_length_m, llo, lhi)?;
        if self.road_toml.is_some() && !(self.road == ROAD_BUMPS && self.obstacles.is_empty()) {
            return Err(CoreError::invalid(
                "road_toml",
                "given together with road or obstacles",
                "either road_toml, or road and obstacles",
            ));
        }
        if self.is_bump_series() {
            // Checked by the bump settings' own rules above.
            return Ok(());
        }
        let draw = EpisodeDraw {
            bump_height_m: self.bump_height_m,
            bump_spacing_m: self.bump_spacing_m,
            initial_speed_kmh: self.initial_speed_kmh,
            road_seed: self.road_seed.unwrap_or(0),
        };
        let road = self.road(&draw)?;
        if let Some(first) = road.bumps().first()
            && first.start_x() < MIN_OBSTACLE_START_M
        {
            let key = if self.road_toml.is_some() {
                "road_toml"
            } else {
                "obstacles"
            };
            return Err(CoreError::invalid(
                key,
                format!("an obstacle starting at x = {}", first.start_x()),
                format!(
                    "obstacles starting at x >= {MIN_OBSTACLE_START_M} m (the front axle \
                     starts at x = 0)"
                ),
            ));
        }
        Ok(())
    }

    /// The road of these settings and draw. Errors of a road file are named
    /// `road_toml.<field>`, those of an obstacle `obstacles[k].<field>`.
    pub(crate) fn road(&self, draw: &EpisodeDraw) -> Result<Road, CoreError> {
        if let Some(text) = &self.road_toml {
            return Road::from_toml_str(text).map_err(|e| match e {
                CoreError::InvalidValue {
                    field,
                    value,
                    allowed,
                } => CoreError::InvalidValue {
                    field: format!("road_toml.{field}"),
                    value,
                    allowed,
                },
                CoreError::Parse { message, .. } => CoreError::Parse {
                    what: "road_toml (a road file)".into(),
                    message,
                },
                other => other,
            });
        }
        let flat = RoadConfig::flat();
        let mut config = match self.road_kind() {
            Some(RoadKind::Bumps) | None => self.road_config(draw),
            Some(RoadKind::Flat) => RoadConfig {
                end_x_m: self.obstacles.is_empty().then_some(self.road_length_m),
                ..flat
            },
            Some(RoadKind::Iso(class)) => RoadConfig {
                iso8608: Some(Iso8608Spec {
                    class,
                    seed: draw.road_seed,
                    length_m: self.road_length_m,
                }),
                ..flat
            },
        };
        config.obstacles = self.obstacles.clone();
        Road::from_config(&config).map_err(|e| match e {
            CoreError::InvalidValue {
                field,
                value,
                allowed,
            } => CoreError::InvalidValue {
                field: match field.strip_prefix("obstacle[") {
                    Some(rest) => format!("obstacles[{rest}"),
                    None if field == "iso8608.length_m" => "road_length_m".into(),
                    None => field,
                },
                value: match value.strip_prefix("start x") {
                    Some(rest) => format!("start x{}", rest.replace("obstacle[", "obstacles[")),
                    None => value,
                },
                allowed,
            },
            other => other,
        })
    }

    /// The run-in of the simulation on `road`: the bump series keeps `first_bump_x_m`, bit
    /// for bit; on other roads the front axle starts at x = 0 (the first obstacle's start),
    /// or `first_bump_x_m` before x = 0 on a road without obstacles.
    pub(crate) fn run_in_for(&self, road: &Road) -> f64 {
        if self.is_bump_series() {
            self.first_bump_x_m
        } else {
            road.bumps()
                .first()
                .map_or(self.first_bump_x_m, |o| o.start_x())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Where `floor_inactive_near` lets the obstacle schedule hold a command over two grid
    /// steps, `floored_accel` must return that command unchanged at every speed down to
    /// 0.5 km/h below (a double step of 2 ms changes the speed by under 0.07 km/h): checked on
    /// a grid of commands and speeds around v1's 5 km/h floor, and the rule must not be vacuous
    /// (it refuses inside the fade, accepts well above it and for driving commands).
    #[test]
    fn floor_inactive_near_implies_the_same_command_half_a_kmh_below() {
        let s = EpisodeSettings::defaults_for(EnvVersion::V1);
        assert_eq!(s.min_speed_kmh, 5.0);
        let (mut held, mut refused) = (0, 0);
        for ia in -20..=20 {
            let a = 0.1 * f64::from(ia);
            for iv in 0..=400 {
                let v_kmh = 0.025 * f64::from(iv);
                let v = v_kmh / 3.6;
                if !s.floor_inactive_near(a, v) {
                    refused += 1;
                    continue;
                }
                held += 1;
                for k in 0..=10 {
                    let below = v - 0.05 * f64::from(k) / 3.6;
                    assert_eq!(
                        s.floored_accel(a, below).to_bits(),
                        a.to_bits(),
                        "a_cmd {a} at {v_kmh} km/h, then {} km/h",
                        below * 3.6
                    );
                }
            }
        }
        assert!(held > 0 && refused > 0, "held {held}, refused {refused}");
        assert!(!s.floor_inactive_near(-1.0, 5.5 / 3.6), "inside the fade");
        assert!(
            s.floor_inactive_near(-1.0, 7.0 / 3.6),
            "1.5 km/h above the fade"
        );
        assert!(
            s.floor_inactive_near(0.5, 0.0),
            "a driving command is never floored"
        );
    }
}
