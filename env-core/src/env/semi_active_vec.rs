//! N SemiActive-v0 envs stepped together, writing into caller buffers, with gymnasium's
//! NEXT_STEP autoreset: [`super::VecEnv`]'s rules for an action of several components.

use super::semi_active::{SemiActiveEnv, SemiActiveSettings};
use super::{EpisodeSummary, StepResult};
use crate::CoreError;

/// N [`SemiActiveEnv`]s; sub-env `i` is seeded with `seed + i` and equals a single env seeded
/// so, bit for bit, whatever the thread count (each sub-env owns its state and RNG).
pub struct SemiActiveVecEnv {
    envs: Vec<SemiActiveEnv>,
    #[cfg(feature = "parallel")]
    pool: Option<rayon::ThreadPool>,
}

impl std::fmt::Debug for SemiActiveVecEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SemiActiveVecEnv")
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

fn step_one(
    env: &mut SemiActiveEnv,
    action: &[f32],
    obs: &mut [f32],
    reward: &mut f32,
    terminated: &mut bool,
    truncated: &mut bool,
) -> Result<(), CoreError> {
    if env.is_ended() {
        obs.copy_from_slice(env.reset(None, None)?);
        *reward = 0.0;
        *terminated = false;
        *truncated = false;
    } else {
        let StepResult {
            reward: r,
            terminated: te,
            truncated: tr,
        } = env.step(action)?;
        obs.copy_from_slice(env.observation());
        *reward = r;
        *terminated = te;
        *truncated = tr;
    }
    Ok(())
}

impl SemiActiveVecEnv {
    /// One sub-env per entry of `settings`, seeded `seed + i`; all must have the same spaces.
    pub fn new(settings: Vec<SemiActiveSettings>, seed: u64) -> Result<Self, CoreError> {
        if settings.is_empty() {
            return Err(CoreError::invalid("num_envs", 0, "at least 1"));
        }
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
        let envs = settings
            .into_iter()
            .enumerate()
            .map(|(i, s)| SemiActiveEnv::new(s, seed.wrapping_add(i as u64)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SemiActiveVecEnv {
            envs,
            #[cfg(feature = "parallel")]
            pool: None,
        })
    }

    /// Number of sub-envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Observation length of each sub-env.
    pub fn obs_dim(&self) -> usize {
        self.envs[0].obs_dim()
    }

    /// Action length of each sub-env.
    pub fn action_dim(&self) -> usize {
        self.envs[0].action_dim()
    }

    /// Steps on a local rayon pool of `num_threads` threads; 0: rayon's global pool.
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
    pub fn env(&self, i: usize) -> Option<&SemiActiveEnv> {
        self.envs.get(i)
    }

    /// Sub-env `i`, mutably.
    pub fn env_mut(&mut self, i: usize) -> Option<&mut SemiActiveEnv> {
        self.envs.get_mut(i)
    }

    /// Resets every sub-env (reseeded `seed + i` if given, `options[i]` as its episode's
    /// settings if given) into `obs_out` (`num_envs * obs_dim`).
    pub fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&[SemiActiveSettings]>,
        obs_out: &mut [f32],
    ) -> Result<(), CoreError> {
        let n = self.envs.len();
        let d = self.obs_dim();
        check_len("obs_out", obs_out.len(), n * d)?;
        if let Some(opts) = options {
            check_len("options", opts.len(), n)?;
            for o in opts {
                o.episode.validate()?;
            }
        }
        for (i, (env, row)) in self.envs.iter_mut().zip(obs_out.chunks_mut(d)).enumerate() {
            let s = seed.map(|s| s.wrapping_add(i as u64));
            row.copy_from_slice(env.reset(s, options.map(|o| &o[i]))?);
        }
        Ok(())
    }

    /// Steps every sub-env with its row of `actions` (`num_envs * action_dim`, row-major),
    /// writing into the output buffers. A non-finite component anywhere is refused, naming the
    /// sub-env and the component, and no sub-env is stepped.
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
            return Err(CoreError::InvalidAction {
                value: format!("{} action components", actions.len()),
                allowed: format!("{a} per sub-env ({n} sub-envs)"),
            });
        }
        check_len("obs_out", obs_out.len(), n * d)?;
        check_len("reward_out", reward_out.len(), n)?;
        check_len("terminated_out", terminated_out.len(), n)?;
        check_len("truncated_out", truncated_out.len(), n)?;
        if let Some(k) = actions.iter().position(|x| !x.is_finite()) {
            return Err(CoreError::InvalidAction {
                value: format!("action[{}] = {} (sub-env {})", k % a, actions[k], k / a),
                allowed: "finite, in [-1, 1] (clipped)".into(),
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

    /// Resets now the sub-envs whose episode ended (SB3's immediate autoreset), writing their
    /// rows of `obs_out`; returns how many.
    pub fn reset_ended(&mut self, obs_out: &mut [f32]) -> Result<usize, CoreError> {
        let d = self.obs_dim();
        check_len("obs_out", obs_out.len(), self.envs.len() * d)?;
        let mut count = 0;
        for (env, row) in self.envs.iter_mut().zip(obs_out.chunks_mut(d)) {
            if env.is_ended() {
                row.copy_from_slice(env.reset(None, None)?);
                count += 1;
            }
        }
        Ok(count)
    }

    /// The summary of sub-env `i`'s episode if it ended on the last step.
    pub fn summary(&self, i: usize) -> Option<&EpisodeSummary> {
        self.envs.get(i).and_then(SemiActiveEnv::summary)
    }
}
