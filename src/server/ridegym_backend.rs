//! The server's backend onto ridegym's in-process vector environment
//! ([`ridegym_core::env::VecEnv`]): `ridegym/SpeedBumps-v0`, plus the cheap test env
//! `ridegym/Toy-v0` of [`super::toy`].

use ridegym_core::env::{
    EpisodeSettings, EpisodeSummary, InfoValue, OBS_DIM, VecEnv, observation_bounds,
};
use ridegym_core::{CoreError, ErrorKind};
use serde_json::{Map, Value};

use super::backend::{BackendError, BackendFactory, EnvBackend, Spaces, StepBuffers};
use super::protocol::{Infos, NdArray, Settings};
use super::toy::{TOY_ENV_ID, ToyFactory};

/// The env id of the speed-bump environments (as registered in gymnasium).
pub const SPEED_BUMPS_ENV_ID: &str = "ridegym/SpeedBumps-v0";

/// Makes `ridegym/SpeedBumps-v0` vector envs (and `ridegym/Toy-v0` for tests).
#[derive(Debug, Default, Clone, Copy)]
pub struct RideGymFactory;

fn core_error(e: CoreError) -> BackendError {
    match e.kind() {
        ErrorKind::InvalidSetting => BackendError::bad_settings(e.to_string()),
        ErrorKind::InvalidAction => BackendError::invalid(e.to_string()),
        ErrorKind::Usage | ErrorKind::Simulation => BackendError::env(e.to_string()),
    }
}

/// Settings maps (JSON objects) onto `base`: the core's one merge.
fn merged(
    base: &EpisodeSettings,
    overrides: &Map<String, Value>,
) -> Result<EpisodeSettings, BackendError> {
    base.with_overrides(overrides).map_err(core_error)
}

impl BackendFactory for RideGymFactory {
    fn env_ids(&self) -> Vec<String> {
        vec![SPEED_BUMPS_ENV_ID.to_owned(), TOY_ENV_ID.to_owned()]
    }

    fn make(
        &self,
        env_id: &str,
        num_envs: usize,
        settings: &[Settings],
    ) -> Result<Box<dyn EnvBackend>, BackendError> {
        match env_id {
            SPEED_BUMPS_ENV_ID => {
                let base = EpisodeSettings::default();
                let per_env = settings
                    .iter()
                    .map(|s| merged(&base, &s.0))
                    .collect::<Result<Vec<_>, _>>()?;
                if per_env.len() != num_envs {
                    return Err(BackendError::invalid(format!(
                        "settings: {} maps for num_envs = {num_envs}",
                        per_env.len()
                    )));
                }
                let env = VecEnv::new(per_env, 0).map_err(core_error)?;
                Ok(Box::new(SpeedBumpsBackend {
                    env,
                    scratch: Vec::new(),
                }))
            }
            TOY_ENV_ID => ToyFactory.make(env_id, num_envs, settings),
            other => Err(BackendError::invalid(format!(
                "unknown env_id `{other}` (served: {SPEED_BUMPS_ENV_ID}, {TOY_ENV_ID})"
            ))),
        }
    }
}

/// One client's vector env.
struct SpeedBumpsBackend {
    env: VecEnv,
    /// Per-env summaries of the episodes that just ended (reused).
    scratch: Vec<Option<EpisodeSummary>>,
}

impl SpeedBumpsBackend {
    /// gymnasium's vector info layout for the sub-envs whose episode just ended, from the
    /// core's one summary-to-info mapping ([`EpisodeSummary::info_entries`]): each key an array
    /// over the sub-envs plus a `_key` mask, zeros where the mask is false; per-bump values as
    /// [num_envs, max bumps] float64, NaN-padded past a sub-env's own bump count. Text entries
    /// (the error message) are left out: the protocol's arrays are numeric.
    fn episode_infos(&self) -> Infos {
        let n = self.scratch.len();
        let mut infos = Infos::new();
        if self.scratch.iter().all(Option::is_none) {
            return infos;
        }
        let entries: Vec<Option<Vec<(&'static str, InfoValue<'_>)>>> = self
            .scratch
            .iter()
            .map(|s| s.as_ref().map(EpisodeSummary::info_entries))
            .collect();
        // Keys in first-seen order over the sub-envs (a key may be missing from some).
        let mut keys: Vec<&'static str> = Vec::new();
        for (k, v) in entries.iter().flatten().flatten() {
            if !matches!(v, InfoValue::Text(_)) && !keys.contains(k) {
                keys.push(k);
            }
        }
        let shape = vec![n as u64];
        for key in keys {
            let values: Vec<Option<InfoValue<'_>>> = entries
                .iter()
                .map(|e| {
                    e.as_ref()
                        .and_then(|e| e.iter().find(|(k, _)| *k == key).map(|(_, v)| *v))
                })
                .collect();
            let mask: Vec<bool> = values.iter().map(Option::is_some).collect();
            let first = values.iter().flatten().next().copied();
            let array = match first {
                Some(InfoValue::Flag(_)) => {
                    let vals: Vec<bool> = values
                        .iter()
                        .map(|v| matches!(v, Some(InfoValue::Flag(true))))
                        .collect();
                    NdArray::from_bool(shape.clone(), &vals)
                }
                Some(InfoValue::PerBump(_)) => {
                    let width = values
                        .iter()
                        .map(|v| match v {
                            Some(InfoValue::PerBump(xs)) => xs.len(),
                            _ => 0,
                        })
                        .max()
                        .unwrap_or(0);
                    let mut vals = vec![0.0; n * width];
                    for (i, v) in values.iter().enumerate() {
                        if let Some(InfoValue::PerBump(xs)) = v {
                            let row = &mut vals[i * width..(i + 1) * width];
                            row.fill(f64::NAN);
                            row[..xs.len()].copy_from_slice(xs);
                        }
                    }
                    NdArray::from_f64(vec![n as u64, width as u64], &vals)
                }
                _ => {
                    let vals: Vec<f64> = values
                        .iter()
                        .map(|v| match v {
                            Some(InfoValue::Float(x)) => *x,
                            Some(InfoValue::Count(c)) => *c as f64,
                            _ => 0.0,
                        })
                        .collect();
                    NdArray::from_f64(shape.clone(), &vals)
                }
            };
            infos.insert(key.to_owned(), array);
            infos.insert(format!("_{key}"), NdArray::from_bool(shape.clone(), &mask));
        }
        infos
    }
}

impl EnvBackend for SpeedBumpsBackend {
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }

    fn spaces(&self) -> Spaces {
        let s = self
            .env
            .env(0)
            .map(|e| e.settings().clone())
            .unwrap_or_default();
        let (lo, hi) = observation_bounds(&s);
        debug_assert_eq!(lo.len(), OBS_DIM);
        Spaces {
            obs_low: lo.to_vec(),
            obs_high: hi.to_vec(),
            action_low: vec![-1.0],
            action_high: vec![1.0],
        }
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&[Settings]>,
        obs_out: &mut [f32],
    ) -> Result<Infos, BackendError> {
        let opts = match options {
            None => None,
            Some(maps) => {
                let n = self.env.num_envs();
                if maps.len() != n {
                    return Err(BackendError::invalid(format!(
                        "options: {} maps for num_envs = {n}",
                        maps.len()
                    )));
                }
                let mut v = Vec::with_capacity(n);
                for (i, m) in maps.iter().enumerate() {
                    let base = self
                        .env
                        .env(i)
                        .map(|e| e.settings().clone())
                        .unwrap_or_default();
                    v.push(merged(&base, &m.0)?);
                }
                Some(v)
            }
        };
        self.env
            .reset(seed, opts.as_deref(), obs_out)
            .map_err(core_error)?;
        Ok(Infos::new())
    }

    fn step(&mut self, actions: &[f32], out: StepBuffers<'_>) -> Result<Infos, BackendError> {
        self.env
            .step(actions, out.obs, out.reward, out.terminated, out.truncated)
            .map_err(core_error)?;
        let n = self.env.num_envs();
        self.scratch.clear();
        for i in 0..n {
            let ended = out.terminated[i] || out.truncated[i];
            self.scratch.push(if ended {
                self.env.summary(i).cloned()
            } else {
                None
            });
        }
        Ok(self.episode_infos())
    }

    fn reset_ended(&mut self, obs_out: &mut [f32]) -> Result<Infos, BackendError> {
        self.env.reset_ended(obs_out).map_err(core_error)?;
        Ok(Infos::new())
    }
}
