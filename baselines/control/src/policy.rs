//! Speed policies: observation -> normalised action in [-1, 1], the baselines that learned
//! policies are compared with, and the runners that drive an [`Env`] or a [`VecEnv`] with them.
//!
//! Every policy sees only the env's observation ([`OBSERVATION_FIELDS`]) and, at the start of
//! each episode, its [`EpisodeSettings`] ([`Policy::reset`]): what a driver knows. It returns
//! the normalised action; `EpisodeSettings::action_of_accel` maps a commanded acceleration
//! `a_cmd` (m/s^2) to it, so action 0 is `a_cmd = 0`, "hold the cruise torque".
//!
//! - [`ConstantSpeed`]: the paper's method A, "no controller": action 0 throughout, i.e. the
//!   driveline holds the torque that balances rolling resistance and drag at the initial speed
//!   on the flat (`ridegym_core::driveline`). No feedback: the bumps slow the vehicle a little
//!   and nothing restores the speed.
//! - [`PidSpeed`]: a PID tracking a reference speed profile (default: the initial speed),
//!   tuned by SIMC on a speed plant identified by a step test on the real env
//!   ([`identify_speed_plant`]).
//! - [`LqrSpeed`]: the paper's optimal controller (`crate::lqr`), its gain rescheduled every
//!   control step on the slope of the wheel-centre path ahead, which it computes from the
//!   observation (next bump distance and height) and the episode's bump width, tyre radius
//!   and wheelbase ([`BumpPreview`]).
//!
//! Reference speed: the speed of the first observation of the episode (the initial speed, also
//! when it is drawn from a range), unless a profile is given.

use ridegym_core::CoreError;
use ridegym_core::env::{
    Env, EpisodeSettings, EpisodeSummary, OBS_DIM, OBSERVATION_FIELDS, VecEnv,
};
use ridegym_core::sim::Outputs;
use ridegym_core::vehicle::VehicleConfig;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::lqr::{
    BumpArc, CouplingModel, LqrDesign, LqrError, LqrWeights, TORSION_LEVER_ARM, comfort_threshold,
};
use crate::pid::{Pid, PidError};

/// Index of `speed_m_per_s` in the observation.
pub const OBS_SPEED: usize = 0;
/// Index of `cg_disp_z_m` in the observation.
pub const OBS_DISP_Z: usize = 1;
/// Index of `cg_vel_z_m_per_s` in the observation.
pub const OBS_VEL_Z: usize = 2;
/// Index of `next_bump_distance_m` in the observation.
pub const OBS_NEXT_BUMP_DISTANCE: usize = 5;
/// Index of `next_bump_height_m` in the observation.
pub const OBS_NEXT_BUMP_HEIGHT: usize = 7;

/// Errors of the policies and runners.
#[derive(Debug, Error)]
pub enum PolicyError {
    /// An env or settings error.
    #[error(transparent)]
    Core(#[from] CoreError),
    /// An LQR design error.
    #[error(transparent)]
    Lqr(#[from] LqrError),
    /// A PID error.
    #[error(transparent)]
    Pid(#[from] PidError),
    /// A bad argument or observation.
    #[error("invalid value for `{name}`: {value} (allowed: {allowed})")]
    Invalid {
        /// What was bad.
        name: String,
        /// The offending value, as text.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The episode did not end within the step budget.
    #[error("episode did not end within {0} control steps")]
    NotEnded(u64),
}

fn invalid(name: &str, value: impl std::fmt::Display, allowed: &str) -> PolicyError {
    PolicyError::Invalid {
        name: name.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

/// An env's observation as the v0 layout the baselines read (a v1 env's is refused).
fn v0_obs(obs: &[f32]) -> Result<[f32; OBS_DIM], PolicyError> {
    obs.try_into().map_err(|_| {
        invalid(
            "observation",
            format!("{} fields", obs.len()),
            "the 11 fields of SpeedBumps-v0 (the baselines read v0 observations)",
        )
    })
}

/// A speed policy: observation -> normalised action in [-1, 1]. `Send + Sync` so that policies
/// can run on worker threads and be held by Python objects.
pub trait Policy: Send + Sync {
    /// A short name for tables and plots.
    fn name(&self) -> &str;
    /// Called at the start of every episode with its settings, before the first [`Policy::act`].
    fn reset(&mut self, settings: &EpisodeSettings) -> Result<(), PolicyError>;
    /// The normalised action (in [-1, 1]) for the observation `obs` ([`OBSERVATION_FIELDS`]).
    fn act(&mut self, obs: &[f32; OBS_DIM]) -> Result<f32, PolicyError>;
}

fn check_obs(obs: &[f32; OBS_DIM]) -> Result<(), PolicyError> {
    if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
        return Err(invalid(
            &format!("observation.{}", OBSERVATION_FIELDS[i]),
            obs[i],
            "finite",
        ));
    }
    Ok(())
}

/// The paper's method A, "no controller": action 0 (`a_cmd = 0`, the cruise torque of the
/// initial speed) at every step, whatever the observation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ConstantSpeed;

impl Policy for ConstantSpeed {
    fn name(&self) -> &str {
        "constant"
    }
    fn reset(&mut self, _settings: &EpisodeSettings) -> Result<(), PolicyError> {
        Ok(())
    }
    fn act(&mut self, obs: &[f32; OBS_DIM]) -> Result<f32, PolicyError> {
        check_obs(obs)?;
        Ok(0.0)
    }
}

/// A reference speed profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SpeedProfile {
    /// The speed of the episode's first observation (the initial speed).
    #[default]
    Initial,
    /// A constant speed (m/s, >= 0).
    Constant(f64),
    /// Piecewise linear in the front axle's travel since the episode start: points
    /// `(distance m, speed m/s)` with increasing distance; constant beyond the ends.
    Points(Vec<(f64, f64)>),
}

impl SpeedProfile {
    /// Checks the profile: finite, non-negative speeds, strictly increasing distances.
    pub fn validate(&self) -> Result<(), PolicyError> {
        match self {
            SpeedProfile::Initial => Ok(()),
            SpeedProfile::Constant(v) => {
                if v.is_finite() && *v >= 0.0 {
                    Ok(())
                } else {
                    Err(invalid("speed_profile", v, "finite, >= 0 m/s"))
                }
            }
            SpeedProfile::Points(p) => {
                if p.is_empty() {
                    return Err(invalid("speed_profile", "[]", "at least one point"));
                }
                for (i, (x, v)) in p.iter().enumerate() {
                    if !(x.is_finite() && v.is_finite() && *v >= 0.0) {
                        return Err(invalid(
                            "speed_profile",
                            format!("({x}, {v})"),
                            "finite distance, speed >= 0",
                        ));
                    }
                    if i > 0 && *x <= p[i - 1].0 {
                        return Err(invalid("speed_profile", x, "strictly increasing distances"));
                    }
                }
                Ok(())
            }
        }
    }

    /// The reference speed (m/s) at front-axle travel `distance` (m), given the episode's
    /// initial speed `initial` (m/s).
    pub fn speed_at(&self, distance: f64, initial: f64) -> f64 {
        match self {
            SpeedProfile::Initial => initial,
            SpeedProfile::Constant(v) => *v,
            SpeedProfile::Points(p) => {
                let (first, last) = (p[0], p[p.len() - 1]);
                if distance <= first.0 {
                    return first.1;
                }
                if distance >= last.0 {
                    return last.1;
                }
                for w in p.windows(2) {
                    let ((x0, v0), (x1, v1)) = (w[0], w[1]);
                    if distance <= x1 {
                        return v0 + (v1 - v0) * (distance - x0) / (x1 - x0);
                    }
                }
                last.1
            }
        }
    }
}

/// What a policy knows of the road from the observation: the front axle's travel since the
/// episode start by dead reckoning (trapezoidal integration of the observed speed over the
/// control period), the bumps announced by `next_bump_distance_m` (their start re-anchored at
/// every observation that sees them ahead, so the error is one control period's integration at
/// most for the front axle) with `next_bump_height_m`, and from these the slope of the
/// wheel-centre path over the next control period (`crate::lqr::BumpArc::mean_slope`).
///
/// Frame: travel `s` of the front axle, 0 at reset (the env puts the front axle at x = 0). The
/// wheel centre of the front axle is at `X = s - (start + w/2)` relative to a bump's centre; the
/// rear axle's at `X - wheelbase`.
#[derive(Debug, Clone, PartialEq)]
pub struct BumpPreview {
    /// Bump chord width (m), from the settings.
    pub bump_width_m: f64,
    /// Tyre radius (m), from the vehicle.
    pub tyre_radius_m: f64,
    /// Wheelbase (m), from the vehicle.
    pub wheelbase_m: f64,
    /// Control period (s), from the settings.
    pub control_period_s: f64,
    /// Preview horizon (m): distances at the horizon mean "no bump seen".
    pub horizon_m: f64,
    /// Tolerance (m) for recognising an announced bump as one already known.
    pub match_tolerance_m: f64,
    /// Front-axle travel since the episode start (m).
    pub travel_m: f64,
    last_speed: Option<f64>,
    /// Known bumps: (start in the travel frame m, height m).
    pub bumps: Vec<(f64, f64)>,
}

impl BumpPreview {
    /// A preview for an episode with these settings.
    pub fn new(settings: &EpisodeSettings) -> Result<Self, PolicyError> {
        let vehicle = settings.vehicle_config()?;
        let min_spacing = settings
            .bump_spacing_range_m
            .map_or(settings.bump_spacing_m, |r| r[0]);
        Ok(Self {
            bump_width_m: settings.bump_width_m,
            tyre_radius_m: vehicle.tyre.radius_m,
            wheelbase_m: vehicle.mass.cg_to_front_axle_m + vehicle.mass.cg_to_rear_axle_m,
            control_period_s: settings.control_period_s,
            horizon_m: settings.preview_horizon_m,
            match_tolerance_m: 0.5 * (min_spacing - settings.bump_width_m).max(1e-3),
            travel_m: 0.0,
            last_speed: None,
            bumps: Vec::new(),
        })
    }

    /// Takes in one observation (call once per control step, in order).
    pub fn observe(&mut self, obs: &[f32; OBS_DIM]) {
        let v = f64::from(obs[OBS_SPEED]).max(0.0);
        if let Some(v0) = self.last_speed {
            self.travel_m += 0.5 * (v0 + v) * self.control_period_s;
        }
        self.last_speed = Some(v);
        let d = f64::from(obs[OBS_NEXT_BUMP_DISTANCE]);
        let h = f64::from(obs[OBS_NEXT_BUMP_HEIGHT]);
        // d = 0: on the bump (already known); d = horizon: none in view.
        if d > 0.0 && d < self.horizon_m - 1e-6 && h > 0.0 {
            let start = self.travel_m + d;
            match self
                .bumps
                .iter_mut()
                .find(|(s, _)| (*s - start).abs() < self.match_tolerance_m)
            {
                Some(b) => *b = (start, h),
                None => self.bumps.push((start, h)),
            }
        }
        // Forget bumps both axles have left behind.
        let behind =
            self.travel_m - self.wheelbase_m - self.bump_width_m - 2.0 * self.tyre_radius_m;
        let width = self.bump_width_m;
        self.bumps.retain(|(s, _)| s + width > behind);
    }

    /// The mean slope (-) of the wheel-centre path over the next control period at `speed`
    /// (m/s): of the front axle if its path over the period meets a bump, else of the rear
    /// axle, else 0.
    pub fn slope_ahead(&self, speed: f64) -> Result<f64, PolicyError> {
        let reach = speed.max(0.0) * self.control_period_s;
        for offset in [0.0, self.wheelbase_m] {
            let axle = self.travel_m - offset;
            for &(start, height) in &self.bumps {
                let arc = BumpArc::new(height, self.bump_width_m, self.tyre_radius_m)?;
                let x0 = axle - (start + 0.5 * self.bump_width_m);
                let x1 = x0 + reach;
                let xc = arc.contact_half_length();
                if x1 > -xc && x0 < xc {
                    return Ok(arc.mean_slope(x0, x1)?);
                }
            }
        }
        Ok(0.0)
    }
}

/// The speed plant of the PID's SIMC tuning, identified on the real env (see
/// [`identify_speed_plant`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpeedPlant {
    /// Gain `k` of `v' = k a_cmd` (-), from the late slope of the speed ramp.
    pub gain: f64,
    /// First-order actuator lag `tau` (s): the time intercept of the ramp's asymptote.
    pub lag_s: f64,
    /// Size of the test step (m/s^2).
    pub step_m_per_s2: f64,
}

/// Step test on the real env: identifies `v' = k a`, `tau a' = a_cmd - a` at the settings'
/// vehicle and initial speed. Procedure: the same settings with one bump far away (200 m), the
/// control period set to the physics step (so the command and the measurement have the physics
/// resolution), `a_cmd = 0` for 1 s (the cruise torque holds the speed), then a step to
/// `a_cmd = 1 m/s^2` for 3 s. For the integrating plant with lag the speed response is
/// `v0 + k (t - tau (1 - e^{-t/tau}))`: its asymptote `v0 + k (t - tau)`. `k` is the
/// least-squares slope of the speed over the last 1.5 s minus the slope over the settling second
/// (the resistances' drift, if any), and `tau = t_e - (v(t_e) - v(t_s)) / k` with `t_s` the step
/// time and `t_e` the end; `tau` is clamped at 0 from below (a discrete-step artefact can give
/// -1e-4 s).
pub fn identify_speed_plant(settings: &EpisodeSettings) -> Result<SpeedPlant, PolicyError> {
    let mut s = settings.clone();
    s.n_bumps = 1;
    s.first_bump_x_m = 200.0;
    s.initial_speed_range_kmh = None;
    s.control_period_s = s.physics_step_s;
    s.time_limit_s = 10.0;
    let step = 1.0;
    let mut env = Env::new(s.clone(), 0)?;
    let dt = s.physics_step_s;
    let n_settle = (1.0 / dt).round() as usize;
    let n_step = (3.0 / dt).round() as usize;
    let mut t = Vec::with_capacity(n_settle + n_step);
    let mut v = Vec::with_capacity(n_settle + n_step);
    let action = s.action_of_accel(step);
    for i in 0..(n_settle + n_step) {
        let a = if i < n_settle { 0.0 } else { action };
        let r = env.step(a)?;
        if r.terminated || r.truncated {
            return Err(invalid(
                "step test",
                "episode ended",
                "a 4 s run on the flat",
            ));
        }
        let o = env.simulation().outputs();
        t.push(o.time);
        v.push(o.speed);
    }
    let slope = |lo: usize, hi: usize| {
        let n = (hi - lo) as f64;
        let tm = t[lo..hi].iter().sum::<f64>() / n;
        let vm = v[lo..hi].iter().sum::<f64>() / n;
        let (mut num, mut den) = (0.0, 0.0);
        for i in lo..hi {
            num += (t[i] - tm) * (v[i] - vm);
            den += (t[i] - tm).powi(2);
        }
        num / den
    };
    let drift = slope(n_settle / 2, n_settle);
    let end = n_settle + n_step;
    let late = slope(end - (1.5 / dt).round() as usize, end);
    let gain = (late - drift) / step;
    if !(gain.is_finite() && gain > 0.0) {
        return Err(invalid("step test gain", gain, "finite, > 0"));
    }
    let t_s = t[n_settle - 1];
    let t_e = t[end - 1];
    let rise = v[end - 1] - v[n_settle - 1] - drift * (t_e - t_s);
    let lag = ((t_e - t_s) - rise / (gain * step)).max(0.0);
    Ok(SpeedPlant {
        gain,
        lag_s: lag,
        step_m_per_s2: step,
    })
}

/// Settings of the PID speed policy (fields left out of a JSON object take their defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PidSettings {
    /// Reference speed profile.
    pub profile: SpeedProfile,
    /// SIMC closed-loop time constant `tau_c` (s), > 0. Default 0.5 s =
    /// `dv_max / a_max` = (1 m/s) / (2 m/s^2), the same largest acceptable speed deviation and
    /// longitudinal acceleration as the LQR's Bryson weights (`crate::lqr`): a speed error of
    /// `dv_max` then asks for about `a_max` (`crate::pid` module docs).
    pub closed_loop_tau_s: f64,
    /// The plant; `None`: identified by [`identify_speed_plant`] at each new vehicle or speed.
    pub plant: Option<SpeedPlant>,
}

impl Default for PidSettings {
    fn default() -> Self {
        Self {
            profile: SpeedProfile::Initial,
            closed_loop_tau_s: 0.5,
            plant: None,
        }
    }
}

/// The PID speed policy (see the module docs).
#[derive(Debug, Clone)]
pub struct PidSpeed {
    /// Its settings.
    pub settings: PidSettings,
    pid: Option<Pid>,
    plant: Option<SpeedPlant>,
    plant_key: Option<(VehicleConfig, u64, u64)>,
    episode: EpisodeSettings,
    preview: Option<BumpPreview>,
    initial_speed: Option<f64>,
}

impl PidSpeed {
    /// A PID policy with these settings (validated).
    pub fn new(settings: PidSettings) -> Result<Self, PolicyError> {
        settings.profile.validate()?;
        if !(settings.closed_loop_tau_s.is_finite() && settings.closed_loop_tau_s > 0.0) {
            return Err(invalid(
                "closed_loop_tau_s",
                settings.closed_loop_tau_s,
                "finite, > 0 s",
            ));
        }
        Ok(Self {
            plant: settings.plant,
            settings,
            pid: None,
            plant_key: None,
            episode: EpisodeSettings::default(),
            preview: None,
            initial_speed: None,
        })
    }

    /// The identified (or given) plant of the current episode.
    pub fn plant(&self) -> Option<SpeedPlant> {
        self.plant
    }

    /// The tuned controller of the current episode.
    pub fn pid(&self) -> Option<&Pid> {
        self.pid.as_ref()
    }
}

impl Policy for PidSpeed {
    fn name(&self) -> &str {
        "pid"
    }

    fn reset(&mut self, settings: &EpisodeSettings) -> Result<(), PolicyError> {
        settings.validate()?;
        let plant = match self.settings.plant {
            Some(p) => p,
            None => {
                let key = (
                    settings.vehicle_config()?,
                    settings.initial_speed_kmh.to_bits(),
                    settings.physics_step_s.to_bits(),
                );
                match (&self.plant_key, self.plant) {
                    (Some(k), Some(p)) if *k == key => p,
                    _ => {
                        let p = identify_speed_plant(settings)?;
                        self.plant_key = Some(key);
                        p
                    }
                }
            }
        };
        self.plant = Some(plant);
        let pid = Pid::tune_simc(
            plant.gain,
            plant.lag_s,
            self.settings.closed_loop_tau_s,
            settings.control_period_s,
        )?
        .with_output_limits(
            -settings.a_brake_max_m_per_s2,
            settings.a_drive_max_m_per_s2,
        )?;
        self.pid = Some(pid);
        self.preview = Some(BumpPreview::new(settings)?);
        self.episode = settings.clone();
        self.initial_speed = None;
        Ok(())
    }

    fn act(&mut self, obs: &[f32; OBS_DIM]) -> Result<f32, PolicyError> {
        check_obs(obs)?;
        let (Some(pid), Some(preview)) = (self.pid.as_mut(), self.preview.as_mut()) else {
            return Err(invalid("pid", "not reset", "reset() before act()"));
        };
        preview.observe(obs);
        let v = f64::from(obs[OBS_SPEED]);
        let v0 = *self.initial_speed.get_or_insert(v);
        let reference = self.settings.profile.speed_at(preview.travel_m, v0);
        let a = pid.step(reference, v, self.episode.control_period_s)?;
        Ok(self.episode.action_of_accel(a))
    }
}

/// Settings of the LQR speed policy (fields left out of a JSON object take their defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct LqrSettings {
    /// Reference speed profile (the operating speed of the linearisation).
    pub profile: SpeedProfile,
    /// The weights; `None`: `LqrWeights::default_for` the episode's model (Bryson's rule).
    pub weights: Option<LqrWeights>,
    /// The threshold (m); `None`: `comfort_threshold` of the episode's model.
    pub threshold_m: Option<f64>,
    /// The coupling model; `None`: [`corner_model`] of the episode's vehicle.
    pub model: Option<CouplingModel>,
}

/// The coupling model of a vehicle's front corner (`crate::lqr`, assumption 1): sprung mass per
/// front corner `(m - 2 m_uf - m_ur) b / (a + b) / 2` (kg), wheel rate `k_f / 0.35^2` (N/m),
/// damping `c_f` (N s/m): the vehicle's own suspension, so that the optimal-suspension methods
/// get their own model. `LqrDesign::default` is this for the mid-range Table 1 values.
pub fn corner_model(vehicle: &VehicleConfig) -> Result<CouplingModel, PolicyError> {
    let f = &vehicle.front;
    let front_unsprung = f.lower_arm_mass_kg + f.knuckle_mass_kg + vehicle.wheel.front_mass_kg;
    let rear_unsprung = vehicle.rear.axle_mass_kg + 2.0 * vehicle.wheel.rear_mass_kg;
    let sprung = vehicle.mass.total_kg - 2.0 * front_unsprung - rear_unsprung;
    let (a, b) = (
        vehicle.mass.cg_to_front_axle_m,
        vehicle.mass.cg_to_rear_axle_m,
    );
    let corner = sprung * b / (a + b) / 2.0;
    Ok(CouplingModel::from_corner(
        corner,
        f.torsion_bar_stiffness_n_m_per_rad / TORSION_LEVER_ARM.powi(2),
        f.damper_n_s_per_m,
    )?)
}

/// The LQR speed policy (see the module docs and `crate::lqr`): every control step it
/// recomputes the gain at the reference speed and the slope ahead and commands
/// `a_x = -K [v_x - v_ref, x_z, v_z]` while the vibration amplitude exceeds the threshold,
/// else 0 (hold the cruise torque).
#[derive(Debug, Clone)]
pub struct LqrSpeed {
    /// Its settings.
    pub settings: LqrSettings,
    design: Option<LqrDesign>,
    episode: EpisodeSettings,
    preview: Option<BumpPreview>,
    initial_speed: Option<f64>,
    last_slope: f64,
}

impl LqrSpeed {
    /// An LQR policy with these settings (validated).
    pub fn new(settings: LqrSettings) -> Result<Self, PolicyError> {
        settings.profile.validate()?;
        if let Some(w) = settings.weights {
            w.validate()?;
        }
        if let Some(m) = settings.model {
            m.validate()?;
        }
        if let Some(t) = settings.threshold_m
            && !(t.is_finite() && t >= 0.0)
        {
            return Err(invalid("threshold_m", t, "finite, >= 0 m"));
        }
        Ok(Self {
            settings,
            design: None,
            episode: EpisodeSettings::default(),
            preview: None,
            initial_speed: None,
            last_slope: 0.0,
        })
    }

    /// The design of the current episode.
    pub fn design(&self) -> Option<&LqrDesign> {
        self.design.as_ref()
    }

    /// The slope the last command was scheduled on (-).
    pub fn last_slope(&self) -> f64 {
        self.last_slope
    }
}

impl Policy for LqrSpeed {
    fn name(&self) -> &str {
        "lqr"
    }

    fn reset(&mut self, settings: &EpisodeSettings) -> Result<(), PolicyError> {
        settings.validate()?;
        let model = match self.settings.model {
            Some(m) => m,
            None => corner_model(&settings.vehicle_config()?)?,
        };
        let weights = match self.settings.weights {
            Some(w) => w,
            None => LqrWeights::default_for(&model)?,
        };
        let threshold = match self.settings.threshold_m {
            Some(t) => t,
            None => comfort_threshold(model.natural_frequency)?,
        };
        self.design = Some(LqrDesign::new(model, weights, threshold)?);
        self.preview = Some(BumpPreview::new(settings)?);
        self.episode = settings.clone();
        self.initial_speed = None;
        self.last_slope = 0.0;
        Ok(())
    }

    fn act(&mut self, obs: &[f32; OBS_DIM]) -> Result<f32, PolicyError> {
        check_obs(obs)?;
        let (Some(design), Some(preview)) = (self.design.as_ref(), self.preview.as_mut()) else {
            return Err(invalid("lqr", "not reset", "reset() before act()"));
        };
        preview.observe(obs);
        let v = f64::from(obs[OBS_SPEED]).max(0.0);
        let v0 = *self.initial_speed.get_or_insert(v);
        let reference = self.settings.profile.speed_at(preview.travel_m, v0);
        let slope = preview.slope_ahead(v)?;
        self.last_slope = slope;
        let state = [v, f64::from(obs[OBS_DISP_Z]), f64::from(obs[OBS_VEL_Z])];
        let a = design.command(reference, state, slope)?;
        Ok(self.episode.action_of_accel(a))
    }
}

/// A policy by name (`constant`, `pid`, `lqr`, or a method letter's driver), with default
/// settings: [`crate::batch::PolicySpec::parse`], the one dispatch.
pub fn policy_by_name(name: &str) -> Result<Box<dyn Policy>, PolicyError> {
    crate::batch::PolicySpec::parse(name, None)?.build()
}

/// Resets `env` (its own settings, no new seed), runs one episode with `policy` to its end and
/// returns the summary.
pub fn run_episode(env: &mut Env, policy: &mut dyn Policy) -> Result<EpisodeSummary, PolicyError> {
    let mut obs = v0_obs(env.reset(None, None)?)?;
    policy.reset(env.episode_settings())?;
    let budget = env.episode_settings().max_control_steps() + 1;
    for _ in 0..budget {
        let action = policy.act(&obs)?;
        let r = env.step(action)?;
        obs = v0_obs(env.observation())?;
        if r.terminated || r.truncated {
            return env.summary().cloned().ok_or(PolicyError::NotEnded(budget));
        }
    }
    Err(PolicyError::NotEnded(budget))
}

/// One physics sample of a traced episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TraceRow {
    /// Simulated time (s).
    pub time_s: f64,
    /// Front axle position (m).
    pub front_axle_x_m: f64,
    /// Longitudinal speed (m/s).
    pub speed_m_per_s: f64,
    /// CG vertical acceleration (m/s^2).
    pub cg_accel_z_m_per_s2: f64,
    /// CG vertical displacement from the static height (m).
    pub cg_disp_z_m: f64,
    /// Commanded longitudinal acceleration (m/s^2).
    pub a_cmd_m_per_s2: f64,
}

/// Runs one episode of `settings` (env seeded with `seed`) with `policy` and records every
/// physics step (see [`run_episode_observed`]).
pub fn run_episode_traced(
    settings: &EpisodeSettings,
    seed: u64,
    policy: &mut dyn Policy,
) -> Result<(EpisodeSummary, Vec<TraceRow>), PolicyError> {
    let mut rows = Vec::new();
    let summary = run_episode_observed(settings, seed, policy, &mut |o: &Outputs| {
        rows.push(TraceRow {
            time_s: o.time,
            front_axle_x_m: o.front_axle_x,
            speed_m_per_s: o.speed,
            cg_accel_z_m_per_s2: o.cg_accel_z,
            cg_disp_z_m: o.cg_disp_z,
            a_cmd_m_per_s2: o.a_cmd,
        });
    })?;
    Ok((summary, rows))
}

/// Runs one episode of `settings` (env seeded with `seed`) with `policy`, handing the outputs
/// of every physics step to `observe`. The physics is the one of [`run_episode`]: the env runs
/// with the control period set to the physics step and the policy is asked every
/// `control_period_s / physics_step_s` steps (its action held in between), so the simulation
/// sees the same command sequence; the policy is reset with the original settings, and sees
/// the observation of every control instant. (The summary's reward fields differ, the peaks
/// and times do not.)
pub fn run_episode_observed(
    settings: &EpisodeSettings,
    seed: u64,
    policy: &mut dyn Policy,
    observe: &mut dyn FnMut(&Outputs),
) -> Result<EpisodeSummary, PolicyError> {
    run_episode_watched(settings, seed, policy, &mut |env: &Env| {
        observe(env.simulation().outputs())
    })
}

/// [`run_episode_observed`], handing `watch` the env itself after every physics step (for
/// what the outputs do not carry, e.g. a rendered frame's wheel positions).
pub fn run_episode_watched(
    settings: &EpisodeSettings,
    seed: u64,
    policy: &mut dyn Policy,
    observe: &mut dyn FnMut(&Env),
) -> Result<EpisodeSummary, PolicyError> {
    settings.validate()?;
    let mut fine = settings.clone();
    fine.control_period_s = settings.physics_step_s;
    let hold = settings.physics_steps_per_control();
    let mut env = Env::new(fine, seed)?;
    policy.reset(settings)?;
    let budget = settings.max_control_steps() + 1;
    let mut action = 0.0;
    let mut obs = v0_obs(env.observation())?;
    for k in 0..budget * hold as u64 {
        if k % hold as u64 == 0 {
            // The coarse env's observation at a control instant: its last command and time
            // fraction are those of the coarse steps.
            obs[9] = settings.accel_of_action(action) as f32;
            if k == 0 {
                obs[9] = 0.0;
            }
            obs[10] = (1.0 - (k / hold as u64) as f64 / settings.max_control_steps() as f64)
                .clamp(0.0, 1.0) as f32;
            action = policy.act(&obs)?;
        }
        let r = env.step(action)?;
        obs = v0_obs(env.observation())?;
        observe(&env);
        if r.terminated || r.truncated {
            return env.summary().cloned().ok_or(PolicyError::NotEnded(budget));
        }
    }
    Err(PolicyError::NotEnded(budget))
}

/// Runs one episode in every sub-env of `vec_env` (reset with `seed`), sub-env `i` driven by
/// `policies[i]`, and returns the summaries in order. Sub-envs whose episode has ended get
/// action 0 until all have ended (their autoreset episodes are not reported).
pub fn run_vec_episodes(
    vec_env: &mut VecEnv,
    policies: &mut [Box<dyn Policy>],
    seed: Option<u64>,
) -> Result<Vec<EpisodeSummary>, PolicyError> {
    let n = vec_env.num_envs();
    if policies.len() != n {
        return Err(invalid(
            "policies",
            format!("{} policies", policies.len()),
            &format!("one per sub-env ({n})"),
        ));
    }
    let mut obs = vec![0.0f32; n * OBS_DIM];
    vec_env.reset(seed, None, &mut obs)?;
    let mut budget = 0;
    for (i, p) in policies.iter_mut().enumerate() {
        let env = vec_env
            .env(i)
            .ok_or_else(|| invalid("sub-env", i, "< num_envs"))?;
        p.reset(env.episode_settings())?;
        budget = budget.max(env.episode_settings().max_control_steps() + 1);
    }
    let mut summaries: Vec<Option<EpisodeSummary>> = vec![None; n];
    let mut actions = vec![0.0f32; n];
    let mut reward = vec![0.0f32; n];
    let mut terminated = vec![false; n];
    let mut truncated = vec![false; n];
    for _ in 0..budget {
        for i in 0..n {
            actions[i] = if summaries[i].is_none() {
                let row: &[f32; OBS_DIM] = obs[i * OBS_DIM..(i + 1) * OBS_DIM]
                    .try_into()
                    .map_err(|_| invalid("observation", "row", "OBS_DIM floats"))?;
                policies[i].act(row)?
            } else {
                0.0
            };
        }
        vec_env.step(
            &actions,
            &mut obs,
            &mut reward,
            &mut terminated,
            &mut truncated,
        )?;
        for i in 0..n {
            if summaries[i].is_none() && (terminated[i] || truncated[i]) {
                summaries[i] = vec_env.summary(i).cloned();
            }
        }
        if summaries.iter().all(Option::is_some) {
            return Ok(summaries.into_iter().flatten().collect());
        }
    }
    Err(PolicyError::NotEnded(budget))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The step test recovers the driveline's design: T = T_cruise + r m_eff a, so on the flat
    /// the speed follows a_cmd with unit gain up to the resistances' change with speed
    /// (drag 0.5 rho CdA v^2: d/dv = 1.2 x 1.4 x 7 / 2519 = 0.005 1/s, over the 3 s ramp
    /// below 1 %) and the tyre's slip (a few %); the torque has no dynamics, so the lag is the
    /// tyre-slip and pitch transient, well below one control period.
    #[test]
    fn step_test_identifies_near_unit_gain_and_short_lag() {
        let p = identify_speed_plant(&EpisodeSettings::default()).unwrap();
        assert!((p.gain - 1.0).abs() < 0.05, "{p:?}");
        assert!(p.lag_s < 0.1, "{p:?}");
        eprintln!("identified plant: {p:?}");
    }

    #[test]
    fn profile_interpolates_and_validates() {
        let p = SpeedProfile::Points(vec![(0.0, 5.0), (10.0, 7.0)]);
        assert!(p.validate().is_ok());
        assert_eq!(p.speed_at(5.0, 0.0), 6.0);
        assert_eq!(p.speed_at(-1.0, 0.0), 5.0);
        assert_eq!(p.speed_at(20.0, 0.0), 7.0);
        assert!(
            SpeedProfile::Points(vec![(1.0, 5.0), (1.0, 6.0)])
                .validate()
                .is_err()
        );
        assert!(SpeedProfile::Constant(f64::NAN).validate().is_err());
        assert_eq!(SpeedProfile::Initial.speed_at(3.0, 6.9), 6.9);
    }

    /// The preview's slope equals BumpArc's at the wheel-centre position the env's geometry
    /// gives: bump at start 10 m, width 0.4 m; a front axle at travel 10.1 m is 0.1 m before
    /// the centre, on the rising face.
    #[test]
    fn preview_locates_the_bump_and_its_slope() {
        let s = EpisodeSettings::default();
        let mut p = BumpPreview::new(&s).unwrap();
        let mut obs = [0.0f32; OBS_DIM];
        obs[OBS_NEXT_BUMP_DISTANCE] = 10.0;
        obs[OBS_NEXT_BUMP_HEIGHT] = 0.06;
        p.observe(&obs);
        assert_eq!(p.bumps.len(), 1);
        // The observation is f32: 0.06 m reads back to 1e-9 m.
        assert!((p.bumps[0].0 - 10.0).abs() < 1e-9 && (p.bumps[0].1 - 0.06).abs() < 1e-8);
        p.bumps[0].1 = 0.06;
        p.travel_m = 10.1;
        let arc = BumpArc::default();
        let want = arc.mean_slope(-0.1, -0.1).unwrap();
        assert!((p.slope_ahead(0.0).unwrap() - want).abs() < 1e-12);
        assert!(p.slope_ahead(0.0).unwrap() > 0.0);
        // Far from the bump under both axles: flat.
        p.travel_m = 5.0;
        assert_eq!(p.slope_ahead(7.0).unwrap(), 0.0);
        // The rear axle 4.1 m behind meets it at travel 14.2 (0.1 m past the centre).
        p.travel_m = 10.2 + 4.1 + 0.1;
        assert!(p.slope_ahead(0.0).unwrap() < 0.0);
    }

    #[test]
    fn policies_reject_non_finite_observations_and_unreset_use() {
        let mut obs = [0.0f32; OBS_DIM];
        obs[1] = f32::NAN;
        assert!(ConstantSpeed.act(&obs).is_err());
        let mut lqr = LqrSpeed::new(LqrSettings::default()).unwrap();
        assert!(lqr.act(&[0.0; OBS_DIM]).is_err());
        assert!(policy_by_name("nope").is_err());
        assert!(
            PidSpeed::new(PidSettings {
                closed_loop_tau_s: 0.0,
                ..PidSettings::default()
            })
            .is_err()
        );
    }

    /// The corner model of the paper's vehicle at the Table 1 mid-range values is the lqr
    /// module's hand-computed default: both take the sprung mass as total minus Table 1's
    /// unsprung masses (2252.9 kg), so they agree to round-off.
    #[test]
    fn corner_model_matches_lqr_default_for_mid_range_suspension() {
        let mut v = VehicleConfig::paper_default();
        v.front.torsion_bar_stiffness_n_m_per_rad = 4850.0;
        v.front.damper_n_s_per_m = 4400.0;
        let m = corner_model(&v).unwrap();
        let d = CouplingModel::paper_front_corner();
        assert!(
            (m.natural_frequency / d.natural_frequency - 1.0).abs() < 1e-12,
            "{m:?}"
        );
        assert!((m.damping_ratio / d.damping_ratio - 1.0).abs() < 1e-12);
    }
}
