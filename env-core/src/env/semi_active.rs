//! `ridegym/SemiActive-v0`: the damping of the four continuously variable dampers
//! ([`crate::vehicle::damper`]) as the action, on an ISO 8608 road at constant speed.
//!
//! - Action: float32 in [-1, 1] (clipped), one per corner (FL, FR, RL, RR) or, with
//!   `damper_action = "axle"`, one per axle (front, rear); a component a asks for the
//!   normalised command u = s = (a + 1) / 2, i.e. the coefficient c_min + u (c_max - c_min) of
//!   the vehicle file's `semi_active_damper` tables, reached through their lag. With
//!   `damper_command_map = "log"` it asks for the coefficient c_min (c_max / c_min)^s instead
//!   (geometric in the coefficient: a learner's resolution near c_min, where comfort optima
//!   sit, is as fine as near c_max; see [`CommandMap`]). With
//!   `speed_action = true` a last component is SpeedBumps-v1's acceleration command; otherwise
//!   the driveline holds the cruise (a_cmd = 0). A non-finite component is refused naming it
//!   (`action[2]`), and nothing changes.
//! - Observation ([`SemiActiveEnv::observation_fields`]): what a production controller
//!   measures, each divided by its scale (in the field's doc) and clipped to
//!   [-[`OBS_BOUND`], [`OBS_BOUND`]]: body vertical velocity and kinematic vertical
//!   acceleration above each corner, suspension travel (damper extension from static) and its
//!   rate, body roll and pitch rates, the forward speed, the last normalised command per
//!   corner, and (`preview_points` > 0) the road height ahead of each front wheel relative to
//!   the height under it.
//! - Reward per control step: `-(1 / a_ref^2) x integral over the step of a_w(t)^2 dt`, a_w the
//!   ISO 2631-1 Wk-weighted vertical acceleration of the body's CG (m/s^2) and
//!   a_ref = `comfort_scale_m_per_s2` (default 1 m/s^2); the return is therefore
//!   `-(Wk RMS / a_ref)^2 x episode time` (s), the episode's weighted RMS squared times its
//!   duration.
//! - Everything else (road, vehicle overrides, seeding, termination, the summary's metrics) is
//!   SpeedBumps-v1's [`Env`], whose settings keys are accepted too; the defaults differ:
//!   road `iso8608:C` of 200 m, 45 km/h, a 10 ms control period, Heun at 1 ms.

use serde_json::{Map, Value};

use super::settings::setting_refusal;
use super::{Env, EnvVersion, EpisodeSettings, EpisodeSummary, StepResult};
use crate::CoreError;
use crate::road::Side;
use crate::vehicle::{SemiActiveDamperConfig, VehicleConfig};

/// The gymnasium id.
pub const ENV_ID: &str = "ridegym/SemiActive-v0";

/// Every observation is clipped to [-OBS_BOUND, OBS_BOUND] after scaling.
pub const OBS_BOUND: f32 = 10.0;

/// Allowed range of `preview_points`.
pub const PREVIEW_POINTS_RANGE: [usize; 2] = [0, 20];
/// Allowed range of `preview_spacing_m`, m.
pub const PREVIEW_SPACING_RANGE_M: [f64; 2] = [0.05, 5.0];

/// Observation scales: each field is divided by its scale.
pub mod scale {
    /// Body vertical velocity above a corner, m/s.
    pub const BODY_VEL_M_PER_S: f64 = 0.5;
    /// Body vertical acceleration above a corner, m/s^2.
    pub const BODY_ACCEL_M_PER_S2: f64 = 5.0;
    /// Suspension travel, m.
    pub const TRAVEL_M: f64 = 0.05;
    /// Suspension travel rate, m/s.
    pub const TRAVEL_RATE_M_PER_S: f64 = 0.5;
    /// Roll and pitch rates, rad/s.
    pub const ANGULAR_RATE_RAD_PER_S: f64 = 0.5;
    /// Forward speed, m/s.
    pub const SPEED_M_PER_S: f64 = 10.0;
    /// Road height ahead relative to under the wheel, m.
    pub const PREVIEW_HEIGHT_M: f64 = 0.05;
}

/// Names of the fixed part of the observation, in order.
pub const OBSERVATION_FIELDS: [&str; 23] = [
    "body_vel_z_fl",
    "body_vel_z_fr",
    "body_vel_z_rl",
    "body_vel_z_rr",
    "body_accel_z_fl",
    "body_accel_z_fr",
    "body_accel_z_rl",
    "body_accel_z_rr",
    "travel_fl",
    "travel_fr",
    "travel_rl",
    "travel_rr",
    "travel_rate_fl",
    "travel_rate_fr",
    "travel_rate_rl",
    "travel_rate_rr",
    "roll_rate",
    "pitch_rate",
    "speed",
    "damping_command_fl",
    "damping_command_fr",
    "damping_command_rl",
    "damping_command_rr",
];

/// Whether the damping action is per corner or per axle (`damper_action`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DamperAction {
    /// Four components, FL, FR, RL, RR (`"corner"`, the default).
    #[default]
    Corner,
    /// Two components, front and rear (`"axle"`).
    Axle,
}

/// How an action component maps onto a damper's normalised command (`damper_command_map`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CommandMap {
    /// u = s = (a + 1) / 2: linear in the coefficient (`"linear"`, the default).
    #[default]
    Linear,
    /// c = c_min (c_max / c_min)^s: geometric in the coefficient (`"log"`; every c_min must be
    /// positive).
    Log,
}

impl CommandMap {
    /// The setting's spelling.
    pub fn name(self) -> &'static str {
        match self {
            CommandMap::Linear => "linear",
            CommandMap::Log => "log",
        }
    }

    /// The normalised command in [0, 1] of action component `a` (clipped to [-1, 1]) for a
    /// damper whose c_max / c_min is `ratio` (>= 1; a ratio of 1 is a passive damper, where
    /// both maps agree).
    pub fn command(self, a: f64, ratio: f64) -> f64 {
        let s = (a.clamp(-1.0, 1.0) + 1.0) / 2.0;
        match self {
            CommandMap::Log if ratio > 1.0 => {
                ((ratio.powf(s) - 1.0) / (ratio - 1.0)).clamp(0.0, 1.0)
            }
            _ => s,
        }
    }

    /// The action component in [-1, 1] whose command is `u` (clipped to [0, 1]): the inverse of
    /// [`CommandMap::command`], for controllers that compute a command.
    pub fn action(self, u: f64, ratio: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        let s = match self {
            CommandMap::Log if ratio > 1.0 => (1.0 + u * (ratio - 1.0)).ln() / ratio.ln(),
            _ => u,
        };
        (2.0 * s - 1.0).clamp(-1.0, 1.0)
    }
}

/// c_max / c_min of each corner's damper (FL, FR, RL, RR): the [`CommandMap`]'s parameter.
/// 1 where c_min = c_max; infinite where c_min = 0 < c_max (refused with the log map).
pub fn command_ratios(ranges: &[SemiActiveDamperConfig; 4]) -> [f64; 4] {
    ranges.map(|r| {
        if r.c_max_n_s_per_m > r.c_min_n_s_per_m {
            r.c_max_n_s_per_m / r.c_min_n_s_per_m
        } else {
            1.0
        }
    })
}

/// The settings of a SemiActive-v0 env: SpeedBumps' [`EpisodeSettings`] (v1) and its own keys.
#[derive(Debug, Clone, PartialEq)]
pub struct SemiActiveSettings {
    /// The vehicle, road, speed, periods and limits, as SpeedBumps-v1.
    pub episode: EpisodeSettings,
    /// `damper_action`: `"corner"` (4 components) or `"axle"` (2).
    pub damper_action: DamperAction,
    /// `speed_action`: a last action component commands the longitudinal acceleration.
    pub speed_action: bool,
    /// `damper_command_map`: `"linear"` or `"log"` in the coefficient.
    pub damper_command_map: CommandMap,
    /// `preview_points`: road heights observed ahead of each front wheel, in [0, 20].
    pub preview_points: usize,
    /// `preview_spacing_m`: distance between preview points (the first at one spacing), m, in
    /// [0.05, 5].
    pub preview_spacing_m: f64,
}

/// The keys of SemiActive-v0 beside SpeedBumps' (`comfort_scale_m_per_s2` is SpeedBumps-v1's
/// key, with a default of 1 m/s^2 here).
pub const OWN_KEYS: [&str; 5] = [
    "damper_action",
    "speed_action",
    "damper_command_map",
    "preview_points",
    "preview_spacing_m",
];

impl Default for SemiActiveSettings {
    fn default() -> Self {
        let mut episode = EpisodeSettings::defaults_for(EnvVersion::V1);
        episode.road = "iso8608:C".into();
        episode.road_length_m = 200.0;
        episode.initial_speed_kmh = 45.0;
        episode.control_period_s = 0.01;
        episode.comfort_scale_m_per_s2 = 1.0;
        SemiActiveSettings {
            episode,
            damper_action: DamperAction::Corner,
            speed_action: false,
            damper_command_map: CommandMap::Linear,
            preview_points: 0,
            preview_spacing_m: 0.5,
        }
    }
}

impl SemiActiveSettings {
    /// These settings with the keys of `overrides` replaced (SpeedBumps' keys through
    /// [`EpisodeSettings::with_overrides`]), validated; refusals name the user's key.
    pub fn with_overrides(&self, overrides: &Map<String, Value>) -> Result<Self, CoreError> {
        let mut out = self.clone();
        let mut rest = Map::new();
        for (key, value) in overrides {
            match key.as_str() {
                "damper_action" => {
                    out.damper_action = match value.as_str() {
                        Some("corner") => DamperAction::Corner,
                        Some("axle") => DamperAction::Axle,
                        _ => return Err(CoreError::invalid(key, value, "\"corner\" or \"axle\"")),
                    }
                }
                "speed_action" => {
                    out.speed_action = value
                        .as_bool()
                        .ok_or_else(|| CoreError::invalid(key, value, "true or false"))?;
                }
                "damper_command_map" => {
                    out.damper_command_map = match value.as_str() {
                        Some("linear") => CommandMap::Linear,
                        Some("log") => CommandMap::Log,
                        _ => return Err(CoreError::invalid(key, value, "\"linear\" or \"log\"")),
                    }
                }
                "preview_points" => {
                    let r = PREVIEW_POINTS_RANGE;
                    out.preview_points = value
                        .as_u64()
                        .filter(|n| (r[0] as u64..=r[1] as u64).contains(n))
                        .ok_or_else(|| {
                            CoreError::invalid(
                                key,
                                value,
                                format!("an integer in [{}, {}]", r[0], r[1]),
                            )
                        })? as usize;
                }
                "preview_spacing_m" => {
                    let r = PREVIEW_SPACING_RANGE_M;
                    out.preview_spacing_m = value
                        .as_f64()
                        .filter(|x| (r[0]..=r[1]).contains(x))
                        .ok_or_else(|| {
                            CoreError::invalid(
                                key,
                                value,
                                format!("a number in [{}, {}]", r[0], r[1]),
                            )
                        })?;
                }
                "env_version" if value.as_str() != Some("v1") => {
                    return Err(CoreError::invalid(
                        key,
                        value,
                        "\"v1\" (SemiActive-v0 runs on SpeedBumps-v1's episode)",
                    ));
                }
                _ => {
                    rest.insert(key.clone(), value.clone());
                }
            }
        }
        out.episode = self.episode.with_overrides(&rest)?;
        if out.damper_command_map == CommandMap::Log {
            // The geometric map needs c_min > 0 wherever the damper is variable.
            let v = out.episode.vehicle_config()?;
            let open = damper_ranges(&v)?
                .iter()
                .any(|r| r.c_min_n_s_per_m <= 0.0 && r.c_max_n_s_per_m > 0.0);
            if open {
                return Err(CoreError::invalid(
                    "damper_command_map",
                    "\"log\"",
                    "\"linear\", or \"log\" with every semi_active_damper.c_min_n_s_per_m > 0",
                ));
            }
        }
        Ok(out)
    }

    /// Settings from a map of keys to JSON values, defaults for the keys not given.
    pub fn from_map(map: &Map<String, Value>) -> Result<Self, CoreError> {
        Self::default().with_overrides(map)
    }

    /// The settings as one JSON object (SpeedBumps' keys and [`OWN_KEYS`]).
    pub fn to_json(&self) -> Value {
        let mut v = serde_json::to_value(&self.episode).unwrap_or(Value::Null);
        if let Value::Object(m) = &mut v {
            let action = match self.damper_action {
                DamperAction::Corner => "corner",
                DamperAction::Axle => "axle",
            };
            m.insert("damper_action".into(), action.into());
            m.insert("speed_action".into(), self.speed_action.into());
            m.insert(
                "damper_command_map".into(),
                self.damper_command_map.name().into(),
            );
            m.insert("preview_points".into(), self.preview_points.into());
            m.insert("preview_spacing_m".into(), self.preview_spacing_m.into());
        }
        v
    }

    /// Number of damping components of the action (4 per corner, 2 per axle).
    pub fn damper_components(&self) -> usize {
        match self.damper_action {
            DamperAction::Corner => 4,
            DamperAction::Axle => 2,
        }
    }

    /// Length of the action.
    pub fn action_dim(&self) -> usize {
        self.damper_components() + usize::from(self.speed_action)
    }

    /// Length of the observation.
    pub fn obs_dim(&self) -> usize {
        OBSERVATION_FIELDS.len() + 2 * self.preview_points
    }

    /// The observation's field names (the preview's as `preview_left_k`, `preview_right_k`).
    pub fn observation_fields(&self) -> Vec<String> {
        let mut f: Vec<String> = OBSERVATION_FIELDS.iter().map(|s| s.to_string()).collect();
        for side in ["left", "right"] {
            for k in 0..self.preview_points {
                f.push(format!("preview_{side}_{k}"));
            }
        }
        f
    }
}

/// The normalised commands (FL, FR, RL, RR) whose coefficients are the vehicle's passive
/// `damper_n_s_per_m`, clamped into the semi-active range: where an episode starts.
pub fn passive_commands(vehicle: &VehicleConfig) -> Result<[f64; 4], CoreError> {
    let r = damper_ranges(vehicle)?;
    let uf = r[0].command_of(vehicle.front.damper_n_s_per_m);
    let ur = r[2].command_of(vehicle.rear.damper_n_s_per_m);
    Ok([uf, uf, ur, ur])
}

/// The semi-active damper table of each corner (FL, FR, RL, RR); a vehicle without them is
/// refused naming the missing table.
pub fn damper_ranges(vehicle: &VehicleConfig) -> Result<[SemiActiveDamperConfig; 4], CoreError> {
    let missing = |axle: &str| {
        CoreError::invalid(
            format!("{axle}.semi_active_damper"),
            "absent",
            "a table of the vehicle file (SemiActive-v0 commands the dampers)",
        )
    };
    let f = vehicle
        .front
        .semi_active_damper
        .ok_or_else(|| missing("front"))?;
    let r = vehicle
        .rear
        .semi_active_damper
        .ok_or_else(|| missing("rear"))?;
    Ok([f, f, r, r])
}

/// One SemiActive-v0 episode at a time (see the module docs).
#[derive(Debug, Clone)]
pub struct SemiActiveEnv {
    base: SemiActiveSettings,
    episode: SemiActiveSettings,
    inner: Env,
    obs: Vec<f32>,
    /// The last normalised command per corner.
    command: [f64; 4],
    /// c_max / c_min per corner, for the command map.
    ratios: [f64; 4],
    /// The integral of a_w^2 up to the last step, (m/s^2)^2 s.
    wk_energy_prev: f64,
    /// Sum of this env's rewards over the running episode.
    episode_return: f64,
}

impl SemiActiveEnv {
    /// A new env with `settings` for every episode without reset options, seeded with `seed`.
    pub fn new(settings: SemiActiveSettings, seed: u64) -> Result<Self, CoreError> {
        let inner = Env::with_dampers(settings.episode.clone(), seed, true)?;
        let mut env = SemiActiveEnv {
            obs: vec![0.0; settings.obs_dim()],
            episode: settings.clone(),
            base: settings,
            inner,
            command: [0.0; 4],
            ratios: [1.0; 4],
            wk_energy_prev: 0.0,
            episode_return: 0.0,
        };
        env.start_episode();
        Ok(env)
    }

    fn start_episode(&mut self) {
        let vehicle = self.inner.simulation().vehicle();
        self.command = vehicle.damper_effective_commands().unwrap_or([0.0; 4]);
        self.ratios = vehicle
            .semi_active_config()
            .map_or([1.0; 4], |r| command_ratios(&r));
        self.wk_energy_prev = 0.0;
        self.episode_return = 0.0;
        self.obs.resize(self.episode.obs_dim(), 0.0);
        self.write_obs();
    }

    /// Starts a new episode (reseeded if `seed`; `options` as this episode's settings, else the
    /// env's own) and returns the first observation. On an error nothing changes.
    pub fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&SemiActiveSettings>,
    ) -> Result<&[f32], CoreError> {
        let settings = options.unwrap_or(&self.base);
        if settings.obs_dim() != self.base.obs_dim()
            || settings.action_dim() != self.base.action_dim()
        {
            return Err(CoreError::invalid(
                "preview_points / damper_action / speed_action",
                "a change of the observation or action size",
                "the env's own (the spaces are fixed for the life of an env)",
            ));
        }
        self.inner.reset(seed, options.map(|o| &o.episode))?;
        self.episode = settings.clone();
        self.start_episode();
        Ok(&self.obs)
    }

    /// One control step with `action` (see the module docs).
    pub fn step(&mut self, action: &[f32]) -> Result<StepResult, CoreError> {
        let dim = self.episode.action_dim();
        if action.len() != dim {
            return Err(CoreError::InvalidAction {
                value: format!("{} components", action.len()),
                allowed: format!("{dim} components, each finite in [-1, 1] (clipped)"),
            });
        }
        if let Some(k) = action.iter().position(|a| !a.is_finite()) {
            return Err(CoreError::InvalidAction {
                value: format!("action[{k}] = {}", action[k]),
                allowed: "finite, in [-1, 1] (clipped)".into(),
            });
        }
        if self.inner.is_ended() {
            return Err(CoreError::EpisodeEnded);
        }
        let map = self.episode.damper_command_map;
        let u = |k: usize, corner: usize| map.command(f64::from(action[k]), self.ratios[corner]);
        self.command = match self.episode.damper_action {
            DamperAction::Corner => [u(0, 0), u(1, 1), u(2, 2), u(3, 3)],
            DamperAction::Axle => [u(0, 0), u(0, 1), u(1, 2), u(1, 3)],
        };
        let speed = if self.episode.speed_action {
            action[dim - 1]
        } else {
            0.0
        };
        self.inner.simulation_mut().command_dampers(self.command);
        let r = self.inner.step(speed)?;
        let energy = self.inner.weighted_square_integral();
        let a_ref = self.episode.episode.comfort_scale_m_per_s2;
        let mut reward = -(energy - self.wk_energy_prev) / (a_ref * a_ref);
        self.wk_energy_prev = energy;
        if !reward.is_finite() {
            // Cannot happen with finite samples (the inner env stops on non-finite ones).
            reward = 0.0;
        }
        self.episode_return += reward;
        if self.inner.summary().is_none_or(|s| s.error.is_none()) {
            self.write_obs();
        }
        Ok(StepResult {
            reward: reward as f32,
            ..r
        })
    }

    fn write_obs(&mut self) {
        use scale as k;
        let sim = self.inner.simulation();
        let o = sim.outputs();
        let vm = sim.vehicle();
        let (vz, az) = vm.corner_body_vertical();
        let rates = vm.damper_rates();
        let w = vm.model().angular_velocity(vm.bodies().chassis);
        let mut x = [0.0f64; 23];
        for i in 0..4 {
            x[i] = vz[i] / k::BODY_VEL_M_PER_S;
            x[4 + i] = az[i] / k::BODY_ACCEL_M_PER_S2;
            x[8 + i] = o.suspension_travel[i] / k::TRAVEL_M;
            x[12 + i] = rates[i] / k::TRAVEL_RATE_M_PER_S;
            x[19 + i] = self.command[i];
        }
        x[16] = w.x / k::ANGULAR_RATE_RAD_PER_S;
        x[17] = w.y / k::ANGULAR_RATE_RAD_PER_S;
        x[18] = o.speed / k::SPEED_M_PER_S;
        let clip = |v: f64| {
            let v = v as f32;
            if v.is_nan() {
                0.0
            } else {
                v.clamp(-OBS_BOUND, OBS_BOUND)
            }
        };
        for (dst, v) in self.obs.iter_mut().zip(x) {
            *dst = clip(v);
        }
        let n = self.episode.preview_points;
        if n > 0 {
            let road = sim.road();
            let wheels = vm.bodies().wheel;
            for (s, side) in [Side::Left, Side::Right].into_iter().enumerate() {
                let x0 = vm.model().body_position(wheels[s]).x;
                let h0 = road.height_on(side, x0);
                for j in 0..n {
                    let d = (j + 1) as f64 * self.episode.preview_spacing_m;
                    let h = road.height_on(side, x0 + d) - h0;
                    self.obs[23 + s * n + j] = clip(h / k::PREVIEW_HEIGHT_M);
                }
            }
        }
    }

    /// The observation of the current state.
    pub fn observation(&self) -> &[f32] {
        &self.obs
    }

    /// The observation's length.
    pub fn obs_dim(&self) -> usize {
        self.obs.len()
    }

    /// The action's length.
    pub fn action_dim(&self) -> usize {
        self.base.action_dim()
    }

    /// The env's own settings.
    pub fn settings(&self) -> &SemiActiveSettings {
        &self.base
    }

    /// The running episode's settings.
    pub fn episode_settings(&self) -> &SemiActiveSettings {
        &self.episode
    }

    /// Replaces the env's own settings (validated; the spaces must stay the same); from the
    /// next reset.
    pub fn set_settings(&mut self, settings: SemiActiveSettings) -> Result<(), CoreError> {
        if settings.obs_dim() != self.base.obs_dim()
            || settings.action_dim() != self.base.action_dim()
        {
            return Err(setting_refusal(
                "preview_points / damper_action / speed_action",
                "a change of the observation or action size",
            ));
        }
        self.inner.set_settings(settings.episode.clone())?;
        self.base = settings;
        Ok(())
    }

    /// Whether the episode has ended.
    pub fn is_ended(&self) -> bool {
        self.inner.is_ended()
    }

    /// The finished episode's summary (SpeedBumps' metrics: Wk RMS, peaks, ...).
    pub fn summary(&self) -> Option<&EpisodeSummary> {
        self.inner.summary()
    }

    /// Sum of this env's rewards over the running (or just ended) episode: -(Wk RMS / a_ref)^2
    /// times the episode time, s. (The summary's `episode_return` is SpeedBumps-v1's.)
    pub fn episode_return(&self) -> f64 {
        self.episode_return
    }

    /// Starts (or with `None` stops) recording the last `window_s` seconds for
    /// [`Self::scene`], as [`Env::record_scene_history`]; the trajectory is unchanged.
    pub fn record_scene_history(&mut self, window_s: Option<f64>) -> Result<(), CoreError> {
        self.inner.record_scene_history(window_s)
    }

    /// Fills `scene` with what a rendered frame of the current state shows: SpeedBumps' side
    /// view (the road's two tracks, the chassis with its pitch and heave, the wheels, the
    /// strip of speed and vertical acceleration).
    pub fn scene(&self, scene: &mut ridegym_render::Scene) {
        self.inner.scene(scene);
    }

    /// The SpeedBumps env underneath (its simulation, road, step infos).
    pub fn speed_bumps(&self) -> &Env {
        &self.inner
    }
}
