//! N environments stepped together, writing into caller buffers, with gymnasium's NEXT_STEP
//! autoreset: one vector env ([`VecEnvOf`]) over any single env that is a [`SubEnv`]
//! (SpeedBumps' [`Env`] as [`VecEnv`], SemiActive's as [`SemiActiveVecEnv`]).

use super::semi_active::{SemiActiveEnv, SemiActiveSettings};
use super::{Env, EpisodeSettings, EpisodeSummary, StepResult};
use crate::CoreError;

/// What a vector env needs of one env: built from settings and a seed, reset with a seed and
/// settings, stepped with an action of [`SubEnv::action_dim`] components.
pub trait SubEnv: Sized + Send {
    /// The env's settings (one per sub-env; reset options are of this type).
    type Settings: Clone + Sync;
    /// A new env with `settings`, seeded with `seed`.
    fn build(settings: Self::Settings, seed: u64) -> Result<Self, CoreError>;
    /// Refuses settings that would give sub-envs different observation or action spaces
    /// (the buffers have one row length), naming the key and the sub-env.
    fn check_same_spaces(settings: &[Self::Settings]) -> Result<(), CoreError>;
    /// Validates reset options before any sub-env is touched.
    fn validate(settings: &Self::Settings) -> Result<(), CoreError>;
    /// Starts a new episode (reseeded if `seed`, `options` as its settings) and returns its
    /// first observation.
    fn reset_episode(
        &mut self,
        seed: Option<u64>,
        options: Option<&Self::Settings>,
    ) -> Result<&[f32], CoreError>;
    /// One control step with `action` (`action_dim` finite components).
    fn step_action(&mut self, action: &[f32]) -> Result<StepResult, CoreError>;
    /// The observation of the current state.
    fn current_observation(&self) -> &[f32];
    /// Observation length.
    fn observation_len(&self) -> usize;
    /// Action length.
    fn action_len(&self) -> usize;
    /// Whether the episode has ended.
    fn episode_ended(&self) -> bool;
    /// The ended episode's summary.
    fn episode_summary(&self) -> Option<&EpisodeSummary>;
}

impl SubEnv for Env {
    type Settings = EpisodeSettings;
    fn build(settings: EpisodeSettings, seed: u64) -> Result<Self, CoreError> {
        Env::new(settings, seed)
    }
    fn check_same_spaces(settings: &[EpisodeSettings]) -> Result<(), CoreError> {
        // One observation size for all rows: one version for all sub-envs.
        if let Some((i, s)) = settings
            .iter()
            .enumerate()
            .find(|(_, s)| s.env_version != settings[0].env_version)
        {
            return Err(CoreError::invalid(
                "env_version",
                format!("{:?} (sub-env {i})", s.env_version).to_lowercase(),
                format!("{:?}, the version of sub-env 0", settings[0].env_version).to_lowercase(),
            ));
        }
        Ok(())
    }
    fn validate(settings: &EpisodeSettings) -> Result<(), CoreError> {
        settings.validate()
    }
    fn reset_episode(
        &mut self,
        seed: Option<u64>,
        options: Option<&EpisodeSettings>,
    ) -> Result<&[f32], CoreError> {
        self.reset(seed, options)
    }
    fn step_action(&mut self, action: &[f32]) -> Result<StepResult, CoreError> {
        self.step(action[0])
    }
    fn current_observation(&self) -> &[f32] {
        self.observation()
    }
    fn observation_len(&self) -> usize {
        self.obs_dim()
    }
    fn action_len(&self) -> usize {
        1
    }
    fn episode_ended(&self) -> bool {
        self.is_ended()
    }
    fn episode_summary(&self) -> Option<&EpisodeSummary> {
        self.summary()
    }
}

impl SubEnv for SemiActiveEnv {
    type Settings = SemiActiveSettings;
    fn build(settings: SemiActiveSettings, seed: u64) -> Result<Self, CoreError> {
        SemiActiveEnv::new(settings, seed)
    }
    fn check_same_spaces(settings: &[SemiActiveSettings]) -> Result<(), CoreError> {
        let (d, a) = (settings[0].obs_dim(), settings[0].action_dim());
        if let Some(i) = settings
            .iter()
            .position(|s| s.obs_dim() != d || s.action_dim() != a)
        {
            return Err(CoreError::invalid(
                "preview_points / damper_action / speed_action",
                format!("other spaces in sub-env {i}"),
                "the spaces of sub-env 0",
            ));
        }
        Ok(())
    }
    fn validate(settings: &SemiActiveSettings) -> Result<(), CoreError> {
        settings.episode.validate()
    }
    fn reset_episode(
        &mut self,
        seed: Option<u64>,
        options: Option<&SemiActiveSettings>,
    ) -> Result<&[f32], CoreError> {
        self.reset(seed, options)
    }
    fn step_action(&mut self, action: &[f32]) -> Result<StepResult, CoreError> {
        self.step(action)
    }
    fn current_observation(&self) -> &[f32] {
        self.observation()
    }
    fn observation_len(&self) -> usize {
        self.obs_dim()
    }
    fn action_len(&self) -> usize {
        self.action_dim()
    }
    fn episode_ended(&self) -> bool {
        self.is_ended()
    }
    fn episode_summary(&self) -> Option<&EpisodeSummary> {
        self.summary()
    }
}

/// N SpeedBumps [`Env`]s (one action component each).
pub type VecEnv = VecEnvOf<Env>;
/// N [`SemiActiveEnv`]s (rows of `action_dim` components).
pub type SemiActiveVecEnv = VecEnvOf<SemiActiveEnv>;

/// N [`SubEnv`]s stepped together. Sub-env `i` is seeded with `seed + i`. With the `parallel`
/// feature the sub-envs are stepped on a rayon pool (the global one, or a local one of
/// [`VecEnvOf::set_num_threads`]); results do not depend on the thread count, since each
/// sub-env owns its state and RNG.
///
/// Autoreset (gymnasium's NEXT_STEP mode): the step after a sub-env's episode ended resets it
/// instead of stepping it, ignores its action, and returns its first observation with reward 0
/// and both flags false.
pub struct VecEnvOf<E: SubEnv> {
    envs: Vec<E>,
    #[cfg(feature = "parallel")]
    pool: Option<rayon::ThreadPool>,
}

impl<E: SubEnv> std::fmt::Debug for VecEnvOf<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct(std::any::type_name::<Self>())
            .field("num_envs", &self.envs.len())
            .finish_non_exhaustive()
    }
}

fn check_len(field: &str, got: usize, want: usize) -> Result<(), CoreError> {
    if got != want {
        return Err(CoreError::invalid(
            field,
            format!("length {got}"),
            format!("length {want}"),
        ));
    }
    Ok(())
}

/// One sub-env's share of a step: autoreset if its episode ended, else a step.
fn step_one<E: SubEnv>(
    env: &mut E,
    action: &[f32],
    obs: &mut [f32],
    reward: &mut f32,
    terminated: &mut bool,
    truncated: &mut bool,
) -> Result<(), CoreError> {
    if env.episode_ended() {
        obs.copy_from_slice(env.reset_episode(None, None)?);
        *reward = 0.0;
        *terminated = false;
        *truncated = false;
    } else {
        let StepResult {
            reward: r,
            terminated: te,
            truncated: tr,
        } = env.step_action(action)?;
        obs.copy_from_slice(env.current_observation());
        *reward = r;
        *terminated = te;
        *truncated = tr;
    }
    Ok(())
}

impl<E: SubEnv> VecEnvOf<E> {
    /// One sub-env per entry of `settings` (each its own settings), seeded `seed + i`; all
    /// must give the same spaces.
    pub fn new(settings: Vec<E::Settings>, seed: u64) -> Result<Self, CoreError> {
        if settings.is_empty() {
            return Err(CoreError::invalid("num_envs", 0, "at least 1"));
        }
        E::check_same_spaces(&settings)?;
        let envs = settings
            .into_iter()
            .enumerate()
            .map(|(i, s)| E::build(s, seed.wrapping_add(i as u64)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(VecEnvOf {
            envs,
            #[cfg(feature = "parallel")]
            pool: None,
        })
    }

    /// `num_envs` sub-envs with the same settings, seeded `seed + i`.
    pub fn uniform(settings: E::Settings, num_envs: usize, seed: u64) -> Result<Self, CoreError> {
        Self::new(vec![settings; num_envs], seed)
    }

    /// Number of sub-envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Number of observation fields of each sub-env (one row of the observation buffers).
    pub fn obs_dim(&self) -> usize {
        self.envs[0].observation_len()
    }

    /// Number of action components of each sub-env (one row of the action buffer).
    pub fn action_dim(&self) -> usize {
        self.envs[0].action_len()
    }

    /// Steps on a local rayon pool of `num_threads` threads; 0: rayon's global pool. Without
    /// the `parallel` feature this does nothing (the serial path is always used).
    pub fn set_num_threads(&mut self, num_threads: usize) -> Result<(), CoreError> {
        #[cfg(feature = "parallel")]
        {
            self.pool = if num_threads == 0 {
                None
            } else {
                Some(
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(num_threads)
                        .build()
                        .map_err(|e| {
                            CoreError::invalid("num_threads", num_threads, e.to_string())
                        })?,
                )
            };
        }
        #[cfg(not(feature = "parallel"))]
        let _ = num_threads;
        Ok(())
    }

    /// Sub-env `i`.
    pub fn env(&self, i: usize) -> Option<&E> {
        self.envs.get(i)
    }

    /// Sub-env `i`, mutably (e.g. to change its settings or reset it alone).
    pub fn env_mut(&mut self, i: usize) -> Option<&mut E> {
        self.envs.get_mut(i)
    }

    /// Resets every sub-env (sub-env `i` reseeded with `seed + i` if `seed` is given, with
    /// `options[i]` as its episode settings if given) and writes the observations into
    /// `obs_out` (`num_envs * obs_dim`, row-major). All options are validated before any
    /// sub-env is touched.
    pub fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&[E::Settings]>,
        obs_out: &mut [f32],
    ) -> Result<(), CoreError> {
        let n = self.envs.len();
        let d = self.obs_dim();
        check_len("obs_out", obs_out.len(), n * d)?;
        if let Some(opts) = options {
            check_len("options", opts.len(), n)?;
            for o in opts {
                E::validate(o)?;
            }
        }
        for (i, (env, row)) in self.envs.iter_mut().zip(obs_out.chunks_mut(d)).enumerate() {
            let s = seed.map(|s| s.wrapping_add(i as u64));
            row.copy_from_slice(env.reset_episode(s, options.map(|o| &o[i]))?);
        }
        Ok(())
    }

    /// Steps every sub-env (see the autoreset rule above) with its row of `actions`
    /// (`num_envs * action_dim`, row-major), writing into `obs_out` (`num_envs * obs_dim`),
    /// `reward_out`, `terminated_out`, `truncated_out` (`num_envs` each). A non-finite
    /// component anywhere is refused, naming the sub-env (and the component if there are
    /// several), and no sub-env is stepped.
    pub fn step(
        &mut self,
        actions: &[f32],
        obs_out: &mut [f32],
        reward_out: &mut [f32],
        terminated_out: &mut [bool],
        truncated_out: &mut [bool],
    ) -> Result<(), CoreError> {
        let n = self.envs.len();
        let (d, a) = (self.obs_dim(), self.action_dim());
        if actions.len() != n * a {
            return Err(if a == 1 {
                CoreError::InvalidAction {
                    value: format!("{} actions", actions.len()),
                    allowed: format!("one per sub-env ({n})"),
                }
            } else {
                CoreError::InvalidAction {
                    value: format!("{} action components", actions.len()),
                    allowed: format!("{a} per sub-env ({n} sub-envs)"),
                }
            });
        }
        check_len("obs_out", obs_out.len(), n * d)?;
        check_len("reward_out", reward_out.len(), n)?;
        check_len("terminated_out", terminated_out.len(), n)?;
        check_len("truncated_out", truncated_out.len(), n)?;
        if let Some(k) = actions.iter().position(|x| !x.is_finite()) {
            let value = if a == 1 {
                format!("{} (sub-env {k})", actions[k])
            } else {
                format!("action[{}] = {} (sub-env {})", k % a, actions[k], k / a)
            };
            return Err(CoreError::InvalidAction {
                value,
                allowed: super::ACTION_ALLOWED.into(),
            });
        }
        #[cfg(feature = "parallel")]
        {
            use rayon::prelude::*;
            let envs = &mut self.envs;
            let mut job = move || {
                (
                    envs.par_iter_mut(),
                    actions.par_chunks(a),
                    obs_out.par_chunks_mut(d),
                    reward_out.par_iter_mut(),
                    terminated_out.par_iter_mut(),
                    truncated_out.par_iter_mut(),
                )
                    .into_par_iter()
                    .with_max_len(1)
                    .try_for_each(|(e, x, o, r, te, tr)| step_one(e, x, o, r, te, tr))
            };
            match &self.pool {
                Some(pool) => pool.install(job),
                None => job(),
            }
        }
        #[cfg(not(feature = "parallel"))]
        {
            for (((((e, x), o), r), te), tr) in self
                .envs
                .iter_mut()
                .zip(actions.chunks(a))
                .zip(obs_out.chunks_mut(d))
                .zip(reward_out.iter_mut())
                .zip(terminated_out.iter_mut())
                .zip(truncated_out.iter_mut())
            {
                step_one(e, x, o, r, te, tr)?;
            }
            Ok(())
        }
    }

    /// Resets now the sub-envs whose episode ended (stable-baselines3's immediate autoreset),
    /// writing their first observations into their rows of `obs_out`; other rows are left
    /// alone. Returns how many were reset.
    pub fn reset_ended(&mut self, obs_out: &mut [f32]) -> Result<usize, CoreError> {
        let d = self.obs_dim();
        check_len("obs_out", obs_out.len(), self.envs.len() * d)?;
        let mut count = 0;
        for (env, row) in self.envs.iter_mut().zip(obs_out.chunks_mut(d)) {
            if env.episode_ended() {
                row.copy_from_slice(env.reset_episode(None, None)?);
                count += 1;
            }
        }
        Ok(count)
    }

    /// The summary of sub-env `i`'s episode if it ended on the last step.
    pub fn summary(&self, i: usize) -> Option<&EpisodeSummary> {
        self.envs.get(i).and_then(E::episode_summary)
    }
}

impl VecEnvOf<Env> {
    /// Writes every sub-env's [`Env::step_info`] into `out` (`num_envs * 5`, row-major).
    pub fn step_infos(&self, out: &mut [f64]) -> Result<(), CoreError> {
        let w = super::STEP_INFO_FIELDS.len();
        check_len("step_info_out", out.len(), self.envs.len() * w)?;
        for (env, row) in self.envs.iter().zip(out.chunks_mut(w)) {
            row.copy_from_slice(&env.step_info());
        }
        Ok(())
    }
}
