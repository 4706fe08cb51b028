//! Reinforcement-learning environments: [`Env`] (one vehicle-on-bumps episode at a time) and
//! [`VecEnv`] (N of them, stepped in parallel, writing into caller buffers).
//!
//! - Action: one float32 in [-1, 1] (clipped), mapped linearly to the commanded longitudinal
//!   acceleration a_cmd in [-a_brake_max, a_drive_max] (defaults -4 and +2 m/s^2), held for one
//!   control step (default 0.1 s = 100 physics steps). A non-finite action is an error
//!   ([`CoreError::InvalidAction`]) and leaves the env unchanged.
//! - Observation: [`OBSERVATION_FIELDS`], float32.
//! - Reward per control step: `-(measure + time_weight) * dt_step`, where `measure` is the
//!   [`RewardMeasure`] of the CG vertical acceleration over the step's physics samples and
//!   `dt_step` the simulated time of the step (the control period, or less on the step that
//!   terminates).
//! - Termination: the rear axle passes the last bump's end plus `run_out_m`; or the simulation
//!   fails (non-finite state), then [`EpisodeSummary::error`] holds the message and the last
//!   finite observation is returned. Truncation: the time limit.
//! - Seeding: an env owns a ChaCha8 RNG seeded from its seed; sub-env `i` of a vector env seeded
//!   with `s` is seeded with `s + i` (gymnasium's convention), so it equals a single env seeded
//!   with `s + i`, bit for bit, whatever the thread count.

mod info;
mod observation;
mod scene;
pub mod semi_active;
mod settings;
mod vec_env;

pub use info::InfoValue;
pub use observation::{
    MAX_OBS_DIM, OBS_DIM, OBS_DIM_V1, OBSERVATION_FIELDS, OBSERVATION_FIELDS_V1,
    SPEED_BOUND_M_PER_S, observation_bounds, observation_fields,
};
pub use scene::{
    HISTORY_WINDOW_RANGE_S, HISTORY_WINDOW_S, ROAD_SAMPLE_M, SceneHistory, VIEW_AHEAD_M,
    VIEW_BEHIND_M, fill_scene,
};
pub use semi_active::{SemiActiveEnv, SemiActiveSettings};
pub use settings::{
    ACCEL_LIMIT_RANGE, BUMP_HEIGHT_RANGE_M, BUMP_SPACING_RANGE_M, BUMP_WIDTH_RANGE_M, C_F_PATH,
    C_R_PATH, CONTROL_PERIOD_RANGE_S, DAMPER_RANGE, EpisodeDraw, EpisodeSettings,
    FIRST_BUMP_X_RANGE_M, INITIAL_SPEED_RANGE_KMH, K_F_PATH, K_F_RANGE, N_BUMPS_RANGE,
    PHYSICS_STEP_RANGE_S, PREVIEW_HORIZON_RANGE_M, RUN_OUT_RANGE_M, RewardMeasure,
    TIME_LIMIT_RANGE_S, TIME_WEIGHT_RANGE, VehicleValue, setting_allowed, setting_refusal,
};
pub use settings::{COMFORT_SCALE_RANGE_M_PER_S2, EnvVersion, MIN_SPEED_RANGE_KMH};
pub use vec_env::{SemiActiveVecEnv, SubEnv, VecEnv, VecEnvOf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::CoreError;
use crate::comfort::{BumpPeakTracker, ComfortAccumulator, WkFilter};
use crate::sim::{Outputs, SimSettings, Simulation};
use settings::BuildKey;

/// What an action may be (the text of [`CoreError::InvalidAction`]).
pub(crate) const ACTION_ALLOWED: &str = "finite, in [-1, 1] (clipped)";

/// Names of [`Env::step_info`]'s values, the per-step info of every version.
pub const STEP_INFO_FIELDS: [&str; 5] = [
    "time_s",
    "front_axle_x_m",
    "rear_axle_x_m",
    "speed_m_per_s",
    "cg_accel_z_m_per_s2",
];

/// The running episode's road (see [`Env::road_layout`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadLayout<'a> {
    /// Start x of each bump (m).
    pub bump_starts_m: &'a [f64],
    /// Height of the bumps (m).
    pub bump_height_m: f64,
    /// Chord width of the bumps (m).
    pub bump_width_m: f64,
}

/// What one control step returned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// Reward of the step (see the module docs).
    pub reward: f32,
    /// The episode ended by reaching the road's end, or by a simulation error.
    pub terminated: bool,
    /// The episode reached its time limit.
    pub truncated: bool,
}

/// The paper's metrics of a finished episode, and how it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary {
    /// Peak |a_z| of the CG while the front axle is over each bump's section (m/s^2).
    pub bump_accel_peaks_m_per_s2: Vec<f64>,
    /// Mean of [`Self::bump_accel_peaks_m_per_s2`] (m/s^2).
    pub mean_bump_accel_peak_m_per_s2: f64,
    /// Peak |z| of the CG per bump (m).
    pub bump_displacement_peaks_m: Vec<f64>,
    /// Mean of [`Self::bump_displacement_peaks_m`] (m).
    pub mean_bump_displacement_peak_m: f64,
    /// Time from the front axle reaching the first bump's start to the rear axle leaving the
    /// last bump's end (s), as `RunSummary::traverse_time_s`; `None` if it did not get there.
    pub traverse_time_s: Option<f64>,
    /// Simulated time of the whole episode (s).
    pub episode_time_s: f64,
    /// Speed at the episode's end (m/s).
    pub final_speed_m_per_s: f64,
    /// ISO 2631-1 frequency-weighted (Wk) RMS of a_z over the episode (m/s^2).
    pub weighted_rms_m_per_s2: f64,
    /// ISO 2631-1 vibration dose value of a_z (m/s^1.75).
    pub vdv_m_per_s1_75: f64,
    /// ISO 2631-1 crest factor (-).
    pub crest_factor: f64,
    /// Sum of the episode's rewards.
    pub episode_return: f64,
    /// Number of control steps of the episode.
    pub episode_length: u64,
    /// The episode's values drawn from the randomisation ranges.
    pub draw: EpisodeDraw,
    /// The simulation's error message if the episode ended on one.
    pub error: Option<String>,
}

/// One vehicle-on-bumps episode at a time (see the module docs).
#[derive(Debug, Clone)]
pub struct Env {
    base: EpisodeSettings,
    episode: EpisodeSettings,
    draw: EpisodeDraw,
    key: BuildKey,
    sim: Simulation,
    rng: ChaCha8Rng,
    wk: WkFilter,
    comfort: ComfortAccumulator,
    peaks: BumpPeakTracker,
    bump_start: Vec<f64>,
    bump_height: Vec<f64>,
    last_bump_end: f64,
    road_end: f64,
    next_bump: usize,
    steps_per_control: usize,
    max_control_steps: u64,
    control_steps: u64,
    last_a_cmd: f64,
    first_bump_time: Option<f64>,
    /// When the rear axle left the last bump (s).
    last_bump_time: Option<f64>,
    episode_return: f64,
    /// The observation; its first `obs_dim` entries are the version's fields.
    obs: [f32; MAX_OBS_DIM],
    obs_dim: usize,
    /// v1: the first bump whose end is still ahead of the rear axle.
    next_bump_rear: usize,
    /// v1: the last action, clipped to [-1, 1] (0 at reset).
    last_action: f32,
    /// v1: running peak |a_z| in each bump's window (the summary's peaks, sample by sample).
    peak_running: Vec<f64>,
    /// v1: the reward measure's running value after the last step (P_t, Wk RMS or VDV).
    measure_prev: f64,
    ended: bool,
    summary: Option<EpisodeSummary>,
    /// Commanded (semi-active) dampers: the simulation is built with them (SemiActive-v0).
    semi_active: bool,
    /// The speed and a_z history a rendered frame shows; `None` (the default) records nothing.
    scene_history: Option<SceneHistory>,
}

fn outputs_finite(o: &Outputs) -> bool {
    [
        o.time,
        o.x,
        o.speed,
        o.accel_x,
        o.cg_accel_z,
        o.cg_disp_z,
        o.cg_vel_z,
        o.pitch,
        o.pitch_rate,
        o.front_axle_x,
        o.rear_axle_x,
    ]
    .iter()
    .all(|v| v.is_finite())
}

impl Env {
    /// A new env with `settings` as the settings of every episode without reset options, its
    /// RNG seeded with `seed`, reset to the start of its first episode.
    pub fn new(settings: EpisodeSettings, seed: u64) -> Result<Self, CoreError> {
        Self::with_dampers(settings, seed, false)
    }

    /// As [`Env::new`]; with `semi_active`, the vehicle's dampers are continuously variable
    /// ([`Simulation::enable_semi_active_dampers`]), commanded through [`Env::simulation_mut`].
    pub(crate) fn with_dampers(
        settings: EpisodeSettings,
        seed: u64,
        semi_active: bool,
    ) -> Result<Self, CoreError> {
        settings.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let draw = settings.draw(&mut rng);
        let key = settings.build_key(&draw);
        let sim = Self::build(&settings, &draw, semi_active)?;
        let fs = 1.0 / settings.physics_step_s;
        let settings_version = settings.env_version;
        let mut env = Env {
            episode: settings.clone(),
            base: settings,
            draw,
            key,
            wk: WkFilter::new(fs)?,
            comfort: ComfortAccumulator::new(fs)?,
            peaks: BumpPeakTracker::new(sim.road()),
            sim,
            rng,
            bump_start: Vec::new(),
            bump_height: Vec::new(),
            last_bump_end: 0.0,
            road_end: 0.0,
            next_bump: 0,
            steps_per_control: 1,
            max_control_steps: 1,
            control_steps: 0,
            last_a_cmd: 0.0,
            first_bump_time: None,
            last_bump_time: None,
            episode_return: 0.0,
            obs: [0.0; MAX_OBS_DIM],
            obs_dim: observation_fields(settings_version).len(),
            next_bump_rear: 0,
            last_action: 0.0,
            peak_running: Vec::new(),
            measure_prev: 0.0,
            ended: false,
            summary: None,
            semi_active,
            scene_history: None,
        };
        env.start_episode()?;
        Ok(env)
    }

    fn build(
        settings: &EpisodeSettings,
        draw: &EpisodeDraw,
        semi_active: bool,
    ) -> Result<Simulation, CoreError> {
        let vehicle = settings.vehicle_config()?;
        let road = settings.road(draw)?;
        let sim_settings = SimSettings {
            run_in_m: settings.run_in_for(&road),
            ..settings.sim_settings(draw)
        };
        let mut sim = Simulation::new(&vehicle, &road, &sim_settings)?;
        if semi_active {
            // Every coefficient in the range must be stable: check both ends, then start the
            // episode settled at the vehicle's passive coefficients (clamped into the range).
            for u in [1.0, 0.0] {
                sim.enable_semi_active_dampers([u; 4])?;
                crate::stability::check_physics_step(&sim)?;
                crate::stability::check_physics_schedule(&sim)?;
            }
            sim.enable_semi_active_dampers(semi_active::passive_commands(&vehicle)?)?;
        } else {
            // Once per build (resets with the same build key reuse the simulation): refuse a
            // physics step at which the chosen integrator would blow up for this vehicle.
            crate::stability::check_physics_step(&sim)?;
            crate::stability::check_physics_schedule(&sim)?;
        }
        Ok(sim)
    }

    /// Starts a new episode: reseeds the RNG if `seed` is given, uses `options` as this
    /// episode's settings (else the env's own), and returns the first observation. On an error
    /// (bad options, a vehicle that cannot be built) the env is left exactly as it was.
    pub fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&EpisodeSettings>,
    ) -> Result<&[f32], CoreError> {
        let settings = options.unwrap_or(&self.base);
        if options.is_some() {
            settings.validate()?;
            self.check_version(settings)?;
        }
        // Draw on a copy so that a failed reset leaves the RNG untouched.
        let mut rng = match seed {
            Some(s) => ChaCha8Rng::seed_from_u64(s),
            None => self.rng.clone(),
        };
        let draw = settings.draw(&mut rng);
        let key = settings.build_key(&draw);
        let fs = 1.0 / settings.physics_step_s;
        let wk = WkFilter::new(fs)?;
        let comfort = ComfortAccumulator::new(fs)?;
        if key != self.key {
            self.sim = Self::build(settings, &draw, self.semi_active)?;
            self.key = key;
        } else {
            self.sim.reset();
        }
        if options.is_some() {
            self.episode = settings.clone();
        } else if self.episode != self.base {
            self.episode = self.base.clone();
        }
        self.rng = rng;
        self.draw = draw;
        self.wk = wk;
        self.comfort = comfort;
        self.start_episode()?;
        Ok(self.observation())
    }

    /// Refuses settings of another version than the env's (its observation size is fixed).
    fn check_version(&self, settings: &EpisodeSettings) -> Result<(), CoreError> {
        if settings.env_version != self.base.env_version {
            return Err(CoreError::invalid(
                "env_version",
                format!("{:?}", settings.env_version).to_lowercase(),
                format!(
                    "{}, this env's version (fixed for the life of an env)",
                    format!("{:?}", self.base.env_version).to_lowercase()
                ),
            ));
        }
        Ok(())
    }

    /// Resets the per-episode state of an already built or reset simulation.
    fn start_episode(&mut self) -> Result<(), CoreError> {
        let road = self.sim.road();
        self.peaks = BumpPeakTracker::new(road);
        self.bump_start.clear();
        self.bump_height.clear();
        for b in road.bumps() {
            self.bump_start.push(b.start_x());
            self.bump_height.push(b.height);
        }
        self.last_bump_end = road.bumps().last().map_or(road.end_x(), |b| b.end_x());
        self.road_end = match road.iso8608() {
            // A random road runs to its length, or past its last obstacle if further.
            Some(spec) => road.bumps().last().map_or(spec.length_m, |b| {
                spec.length_m.max(b.end_x() + self.episode.run_out_m)
            }),
            None => self.last_bump_end + self.episode.run_out_m,
        };
        self.next_bump = 0;
        self.next_bump_rear = 0;
        self.last_action = 0.0;
        self.peak_running.clear();
        self.peak_running.resize(self.bump_start.len(), 0.0);
        self.measure_prev = 0.0;
        self.steps_per_control = self.episode.physics_steps_per_control();
        self.max_control_steps = self.episode.max_control_steps();
        self.control_steps = 0;
        self.last_a_cmd = 0.0;
        self.first_bump_time = None;
        self.last_bump_time = None;
        self.episode_return = 0.0;
        self.ended = false;
        self.summary = None;
        if let Some(h) = &mut self.scene_history {
            h.restart(self.episode.physics_step_s);
            h.push(self.sim.outputs());
        }
        if !outputs_finite(self.sim.outputs()) {
            return Err(CoreError::NonFinite {
                time: 0.0,
                what: "initial state".into(),
            });
        }
        self.write_obs();
        Ok(())
    }

    fn write_obs(&mut self) {
        let o = self.sim.outputs();
        let horizon = self.episode.preview_horizon_m;
        // `next_bump` is the first bump whose end is still ahead of the front axle.
        let dist = |i: usize, axle_x: f64| -> f64 {
            self.bump_start
                .get(i)
                .map_or(horizon, |s| (s - axle_x).clamp(0.0, horizon))
        };
        let n = self.next_bump;
        let time_left =
            (1.0 - self.control_steps as f64 / self.max_control_steps as f64).clamp(0.0, 1.0);
        let next_height = self.bump_height.get(n).copied().unwrap_or(0.0);
        match self.episode.env_version {
            EnvVersion::V0 => {
                let obs = [
                    o.speed as f32,
                    o.cg_disp_z as f32,
                    o.cg_vel_z as f32,
                    o.pitch as f32,
                    o.pitch_rate as f32,
                    dist(n, o.front_axle_x) as f32,
                    dist(n + 1, o.front_axle_x) as f32,
                    next_height as f32,
                    o.accel_x as f32,
                    self.last_a_cmd as f32,
                    time_left as f32,
                ];
                self.obs[..OBS_DIM].copy_from_slice(&obs);
                observation::clip_v0(&mut self.obs[..OBS_DIM]);
            }
            EnvVersion::V1 => {
                use observation::scale_v1 as k;
                let obs = [
                    o.speed / k::SPEED_M_PER_S,
                    o.cg_disp_z / k::CG_DISP_M,
                    o.cg_vel_z / k::CG_VEL_M_PER_S,
                    o.pitch / k::PITCH_RAD,
                    o.pitch_rate / k::PITCH_RATE_RAD_PER_S,
                    dist(n, o.front_axle_x) / horizon,
                    dist(n + 1, o.front_axle_x) / horizon,
                    dist(self.next_bump_rear, o.rear_axle_x) / horizon,
                    next_height / k::BUMP_HEIGHT_M,
                    o.accel_x / k::ACCEL_X_M_PER_S2,
                    f64::from(self.last_action),
                    time_left,
                ];
                for (dst, x) in self.obs.iter_mut().zip(obs) {
                    *dst = x as f32;
                }
                observation::clip_v1(&mut self.obs[..OBS_DIM_V1]);
            }
        }
    }

    /// Runs one control step with the normalised `action` (clipped to [-1, 1]). A non-finite
    /// action, or a step after the episode ended, is an error and changes nothing.
    pub fn step(&mut self, action: f32) -> Result<StepResult, CoreError> {
        if !action.is_finite() {
            return Err(CoreError::InvalidAction {
                value: action.to_string(),
                allowed: ACTION_ALLOWED.into(),
            });
        }
        if self.ended {
            return Err(CoreError::EpisodeEnded);
        }
        let a_cmd = self.episode.accel_of_action(action);
        let v1 = self.episode.env_version == EnvVersion::V1;
        let dt = self.episode.physics_step_s;
        let measure_kind = self.episode.reward_measure;
        let (mut sum_abs, mut sum_sq, mut sum_wsq) = (0.0, 0.0, 0.0);
        let mut samples = 0usize;
        let mut error = None;
        let mut reached_end = false;
        let mut done = 0;
        'physics: while done < self.steps_per_control {
            let now = *self.sim.outputs();
            let applied = self.episode.floored_accel(a_cmd, now.speed);
            // The obstacle schedule may take two grid steps at once: only with the command
            // held over both (the same control period, the speed floor not acting) and where
            // the episode cannot end after the first (the rear axle well before the road's
            // end). With the fixed schedule `advance` takes one, as `step` did.
            let hold = self.episode.floor_inactive_near(a_cmd, now.speed)
                && now.rear_axle_x + 2.0 * dt * now.speed.abs() + 0.01 <= self.road_end;
            let max_steps = if hold {
                self.steps_per_control - done
            } else {
                1
            };
            match self.sim.advance(applied, max_steps) {
                Ok(k) => done += k,
                Err(e) => {
                    error = Some(e.to_string());
                    break;
                }
            }
            // A copy (two `Outputs`, on the stack): the loop below updates the env's sums.
            let (grid, len) = self.sim.grid_outputs_copy();
            for o in &grid[..len] {
                if !outputs_finite(o) {
                    error = Some(
                        CoreError::NonFinite {
                            time: o.time,
                            what: "simulation outputs".into(),
                        }
                        .to_string(),
                    );
                    break 'physics;
                }
                if let Some(h) = &mut self.scene_history {
                    h.push(o);
                }
                let az = o.cg_accel_z;
                samples += 1;
                sum_abs += az.abs();
                sum_sq += az * az;
                if !v1 && measure_kind == RewardMeasure::WkRms {
                    let w = self.wk.filter(az);
                    sum_wsq += w * w;
                }
                self.comfort.push(az);
                self.peaks.record(o.front_axle_x, az, o.cg_disp_z);
                if v1 && let Some(k) = self.peaks.window_of(o.front_axle_x) {
                    // The same window and value as the tracker's, so P_t ends at the summary's mean.
                    self.peak_running[k] = self.peak_running[k].max(az.abs());
                }
                if self.first_bump_time.is_none()
                    && self
                        .bump_start
                        .first()
                        .is_some_and(|s| o.front_axle_x >= *s)
                {
                    self.first_bump_time = Some(o.time);
                }
                if self.last_bump_time.is_none() && o.rear_axle_x >= self.last_bump_end {
                    self.last_bump_time = Some(o.time);
                }
                while self.next_bump < self.bump_start.len()
                    && o.front_axle_x >= self.bump_end(self.next_bump)
                {
                    self.next_bump += 1;
                }
                while self.next_bump_rear < self.bump_start.len()
                    && o.rear_axle_x >= self.bump_end(self.next_bump_rear)
                {
                    self.next_bump_rear += 1;
                }
                if o.rear_axle_x > self.road_end {
                    reached_end = true;
                    break 'physics;
                }
            }
        }
        self.control_steps += 1;
        self.last_a_cmd = a_cmd;
        self.last_action = action.clamp(-1.0, 1.0);
        let elapsed = samples as f64 * dt;
        let (mut reward, time_only) = if v1 {
            // The increment of the episode's measure, so the return telescopes to
            // -(final measure / a_ref) - w_time * episode time.
            let now = match measure_kind {
                RewardMeasure::WkRms => self.comfort.metrics().weighted_rms,
                RewardMeasure::Vdv => self.comfort.metrics().vdv,
                _ => self.peak_running.iter().sum::<f64>() / self.peak_running.len().max(1) as f64,
            };
            let increment = now - self.measure_prev;
            self.measure_prev = now;
            let time = self.episode.time_weight_per_s * elapsed;
            (
                -(increment / self.episode.comfort_scale_m_per_s2 + time),
                -time,
            )
        } else {
            let n = samples.max(1) as f64;
            let measure = match measure_kind {
                RewardMeasure::Rms => (sum_sq / n).sqrt(),
                RewardMeasure::WkRms => (sum_wsq / n).sqrt(),
                _ => sum_abs / n,
            };
            (
                -(measure + self.episode.time_weight) * elapsed,
                -self.episode.time_weight * elapsed,
            )
        };
        if !reward.is_finite() {
            // Cannot happen with finite samples; kept so no NaN ever leaves the env.
            reward = time_only;
        }
        self.episode_return += reward;
        if error.is_none() {
            self.write_obs();
        }
        let terminated = reached_end || error.is_some();
        let truncated = !terminated && self.control_steps >= self.max_control_steps;
        if terminated || truncated {
            self.ended = true;
            self.summary = Some(self.summarise(error));
        }
        Ok(StepResult {
            reward: reward as f32,
            terminated,
            truncated,
        })
    }

    fn bump_end(&self, i: usize) -> f64 {
        self.sim.road().bumps()[i].end_x()
    }

    fn summarise(&self, error: Option<String>) -> EpisodeSummary {
        let o = self.sim.outputs();
        let peaks = self.peaks.peaks();
        let metrics = self.comfort.metrics();
        EpisodeSummary {
            bump_accel_peaks_m_per_s2: peaks.accel,
            mean_bump_accel_peak_m_per_s2: peaks.mean_accel,
            bump_displacement_peaks_m: peaks.displacement,
            mean_bump_displacement_peak_m: peaks.mean_displacement,
            traverse_time_s: match (self.first_bump_time, self.last_bump_time) {
                (Some(t0), Some(t1)) => Some(t1 - t0),
                _ => None,
            },
            episode_time_s: o.time,
            final_speed_m_per_s: o.speed,
            weighted_rms_m_per_s2: metrics.weighted_rms,
            vdv_m_per_s1_75: metrics.vdv,
            crest_factor: metrics.crest_factor,
            episode_return: self.episode_return,
            episode_length: self.control_steps,
            draw: self.draw,
            error,
        }
    }

    /// The observation of the current state (the last finite one after a simulation error).
    pub fn observation(&self) -> &[f32] {
        &self.obs[..self.obs_dim]
    }

    /// Number of observation fields (of the env's version).
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The raw physical state a classical controller needs, [`STEP_INFO_FIELDS`] in order:
    /// time (s), front and rear axle x (m), speed (m/s), CG vertical acceleration (m/s^2).
    pub fn step_info(&self) -> [f64; STEP_INFO_FIELDS.len()] {
        let o = self.sim.outputs();
        [o.time, o.front_axle_x, o.rear_axle_x, o.speed, o.cg_accel_z]
    }

    /// The running episode's road: the start x of each bump (m, front axle starts at 0),
    /// their height (m) and chord width (m).
    pub fn road_layout(&self) -> RoadLayout<'_> {
        RoadLayout {
            bump_starts_m: &self.bump_start,
            bump_height_m: self.draw.bump_height_m,
            bump_width_m: self.episode.bump_width_m,
        }
    }

    /// Whether the current episode has ended (terminated or truncated).
    pub fn is_ended(&self) -> bool {
        self.ended
    }

    /// The summary of the episode that ended, until the next reset.
    pub fn summary(&self) -> Option<&EpisodeSummary> {
        self.summary.as_ref()
    }

    /// The env's own settings (used by episodes reset without options).
    pub fn settings(&self) -> &EpisodeSettings {
        &self.base
    }

    /// The settings of the running episode.
    pub fn episode_settings(&self) -> &EpisodeSettings {
        &self.episode
    }

    /// Replaces the env's own settings (validated, of the env's version); they apply from the
    /// next reset.
    pub fn set_settings(&mut self, settings: EpisodeSettings) -> Result<(), CoreError> {
        settings.validate()?;
        self.check_version(&settings)?;
        self.base = settings;
        Ok(())
    }

    /// The values drawn for the running episode.
    pub fn draw(&self) -> &EpisodeDraw {
        &self.draw
    }

    /// Starts recording the last `window_s` seconds of speed and CG vertical acceleration for
    /// [`Self::scene`] (from now on; `None` stops). Recording only reads the outputs, so the
    /// trajectory is the same with it or without.
    /// A window outside [`HISTORY_WINDOW_RANGE_S`] is refused, naming `render_history_s`.
    pub fn record_scene_history(&mut self, window_s: Option<f64>) -> Result<(), CoreError> {
        if let Some(w) = window_s {
            let (lo, hi) = (
                *HISTORY_WINDOW_RANGE_S.start(),
                *HISTORY_WINDOW_RANGE_S.end(),
            );
            crate::error::check_range("render_history_s", w, lo, hi)?;
        }
        self.scene_history = window_s.map(|w| {
            let mut h = SceneHistory::new(w, self.episode.physics_step_s);
            h.push(self.sim.outputs());
            h
        });
        Ok(())
    }

    /// Fills `scene` with what a rendered frame of the current state shows (see
    /// [`fill_scene`]); its history is empty unless [`Self::record_scene_history`] is on.
    pub fn scene(&self, scene: &mut ridegym_render::Scene) {
        fill_scene(&self.sim, self.scene_history.as_ref(), scene);
    }

    /// The simulation (read-only), e.g. for its full outputs.
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// The simulation, to command its semi-active dampers between control steps.
    pub(crate) fn simulation_mut(&mut self) -> &mut Simulation {
        &mut self.sim
    }

    /// The integral of the squared Wk-weighted CG vertical acceleration over the running
    /// episode so far, (m/s^2)^2 s.
    pub(crate) fn weighted_square_integral(&self) -> f64 {
        self.comfort.weighted_square_integral()
    }
}
