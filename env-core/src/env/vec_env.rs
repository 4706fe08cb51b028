//! N environments stepped together, writing into caller buffers, with gymnasium's NEXT_STEP
//! autoreset.

use super::{Env, EpisodeSettings, EpisodeSummary, OBS_DIM, StepResult};
use crate::CoreError;

/// N [`Env`]s stepped together. Sub-env `i` is seeded with `seed + i`. With the `parallel`
/// feature the sub-envs are stepped on a rayon pool (the global one, or a local one of
/// [`VecEnv::set_num_threads`]); results do not depend on the thread count, since each
/// sub-env owns its state and RNG.
///
/// Autoreset (gymnasium's NEXT_STEP mode): the step after a sub-env's episode ended resets it
/// instead of stepping it, ignores its action, and returns its first observation with reward 0
/// and both flags false.
pub struct VecEnv {
    envs: Vec<Env>,
    #[cfg(feature = "parallel")]
    pool: Option<rayon::ThreadPool>,
}

impl std::fmt::Debug for VecEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VecEnv")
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
fn step_one(
    env: &mut Env,
    action: f32,
    obs: &mut [f32],
    reward: &mut f32,
    terminated: &mut bool,
    truncated: &mut bool,
) -> Result<(), CoreError> {
    if env.is_ended() {
        let o = env.reset(None, None)?;
        obs.copy_from_slice(&o);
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

impl VecEnv {
    /// One sub-env per entry of `settings` (each its own settings), seeded `seed + i`.
    pub fn new(settings: Vec<EpisodeSettings>, seed: u64) -> Result<Self, CoreError> {
        if settings.is_empty() {
            return Err(CoreError::invalid("num_envs", 0, "at least 1"));
        }
        let envs = settings
            .into_iter()
            .enumerate()
            .map(|(i, s)| Env::new(s, seed.wrapping_add(i as u64)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(VecEnv {
            envs,
            #[cfg(feature = "parallel")]
            pool: None,
        })
    }

    /// `num_envs` sub-envs with the same settings, seeded `seed + i`.
    pub fn uniform(
        settings: EpisodeSettings,
        num_envs: usize,
        seed: u64,
    ) -> Result<Self, CoreError> {
        Self::new(vec![settings; num_envs], seed)
    }

    /// Number of sub-envs.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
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
    pub fn env(&self, i: usize) -> Option<&Env> {
        self.envs.get(i)
    }

    /// Sub-env `i`, mutably (e.g. to change its settings or reset it alone).
    pub fn env_mut(&mut self, i: usize) -> Option<&mut Env> {
        self.envs.get_mut(i)
    }

    /// Resets every sub-env (sub-env `i` reseeded with `seed + i` if `seed` is given, with
    /// `options[i]` as its episode settings if given) and writes the observations into
    /// `obs_out` (`num_envs * OBS_DIM`, row-major). All options are validated before any
    /// sub-env is touched.
    pub fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&[EpisodeSettings]>,
        obs_out: &mut [f32],
    ) -> Result<(), CoreError> {
        let n = self.envs.len();
        check_len("obs_out", obs_out.len(), n * OBS_DIM)?;
        if let Some(opts) = options {
            check_len("options", opts.len(), n)?;
            for o in opts {
                o.validate()?;
            }
        }
        for (i, (env, row)) in self
            .envs
            .iter_mut()
            .zip(obs_out.chunks_mut(OBS_DIM))
            .enumerate()
        {
            let s = seed.map(|s| s.wrapping_add(i as u64));
            let o = env.reset(s, options.map(|opts| &opts[i]))?;
            row.copy_from_slice(&o);
        }
        Ok(())
    }

    /// Steps every sub-env (see the autoreset rule above) with `actions[i]`, writing into
    /// `obs_out` (`num_envs * OBS_DIM`), `reward_out`, `terminated_out`, `truncated_out`
    /// (`num_envs` each). A non-finite action anywhere is an error and no sub-env is stepped.
    pub fn step(
        &mut self,
        actions: &[f32],
        obs_out: &mut [f32],
        reward_out: &mut [f32],
        terminated_out: &mut [bool],
        truncated_out: &mut [bool],
    ) -> Result<(), CoreError> {
        let n = self.envs.len();
        if actions.len() != n {
            return Err(CoreError::InvalidAction {
                value: format!("{} actions", actions.len()),
                allowed: format!("one per sub-env ({n})"),
            });
        }
        check_len("obs_out", obs_out.len(), n * OBS_DIM)?;
        check_len("reward_out", reward_out.len(), n)?;
        check_len("terminated_out", terminated_out.len(), n)?;
        check_len("truncated_out", truncated_out.len(), n)?;
        if let Some((i, a)) = actions.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(CoreError::InvalidAction {
                value: format!("{a} (sub-env {i})"),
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
                    actions.par_iter(),
                    obs_out.par_chunks_mut(OBS_DIM),
                    reward_out.par_iter_mut(),
                    terminated_out.par_iter_mut(),
                    truncated_out.par_iter_mut(),
                )
                    .into_par_iter()
                    .with_max_len(1)
                    .try_for_each(|(e, a, o, r, te, tr)| step_one(e, *a, o, r, te, tr))
            };
            match &self.pool {
                Some(pool) => pool.install(job),
                None => job(),
            }
        }
        #[cfg(not(feature = "parallel"))]
        {
            for (((((e, a), o), r), te), tr) in self
                .envs
                .iter_mut()
                .zip(actions)
                .zip(obs_out.chunks_mut(OBS_DIM))
                .zip(reward_out.iter_mut())
                .zip(terminated_out.iter_mut())
                .zip(truncated_out.iter_mut())
            {
                step_one(e, *a, o, r, te, tr)?;
            }
            Ok(())
        }
    }

    /// Resets now the sub-envs whose episode ended (stable-baselines3's immediate autoreset),
    /// writing their first observations into their rows of `obs_out`; other rows are left
    /// alone. Returns how many were reset.
    pub fn reset_ended(&mut self, obs_out: &mut [f32]) -> Result<usize, CoreError> {
        check_len("obs_out", obs_out.len(), self.envs.len() * OBS_DIM)?;
        let mut count = 0;
        for (env, row) in self.envs.iter_mut().zip(obs_out.chunks_mut(OBS_DIM)) {
            if env.is_ended() {
                let o = env.reset(None, None)?;
                row.copy_from_slice(&o);
                count += 1;
            }
        }
        Ok(count)
    }

    /// The summary of sub-env `i`'s episode if it ended on the last step.
    pub fn summary(&self, i: usize) -> Option<&EpisodeSummary> {
        self.envs.get(i).and_then(Env::summary)
    }
}
