//! The server's backend onto ridegym's in-process vector environment
//! ([`ridegym_core::env::VecEnv`]): `ridegym/SpeedBumps-v0`, plus, with the `testing`
//! feature, the cheap test env `ridegym/Toy-v0` of `server::toy`.

use ridegym_core::CoreError;
use ridegym_core::env::{EpisodeSettings, EpisodeSummary, OBS_DIM, VecEnv, observation_bounds};
use serde_json::{Map, Value};

use super::backend::{BackendError, BackendFactory, EnvBackend, Spaces, StepBuffers};
use super::protocol::{Infos, NdArray, Settings};
#[cfg(feature = "testing")]
use super::toy::{TOY_ENV_ID, ToyFactory};

/// The env id of the speed-bump environments (as registered in gymnasium).
pub const SPEED_BUMPS_ENV_ID: &str = "ridegym/SpeedBumps-v0";

/// Makes `ridegym/SpeedBumps-v0` vector envs (and `ridegym/Toy-v0` with the `testing`
/// feature).
#[derive(Debug, Default, Clone, Copy)]
pub struct RideGymFactory;

fn core_error(e: CoreError) -> BackendError {
    match e {
        CoreError::InvalidValue { .. } | CoreError::Parse { .. } => {
            BackendError::bad_settings(e.to_string())
        }
        other => BackendError::env(other.to_string()),
    }
}

/// Settings maps (JSON objects) onto `base`, key by key; the `vehicle` map merges too.
fn merged(
    base: &EpisodeSettings,
    overrides: &Map<String, Value>,
) -> Result<EpisodeSettings, BackendError> {
    let mut v = serde_json::to_value(base).map_err(|e| BackendError::env(e.to_string()))?;
    let obj = v
        .as_object_mut()
        .ok_or_else(|| BackendError::env("settings are not a map"))?;
    for (k, val) in overrides {
        match (k.as_str(), obj.get_mut(k), val) {
            ("vehicle", Some(Value::Object(cur)), Value::Object(new)) => {
                for (p, x) in new {
                    cur.insert(p.clone(), x.clone());
                }
            }
            _ => {
                obj.insert(k.clone(), val.clone());
            }
        }
    }
    let s: EpisodeSettings = serde_json::from_value(v)
        .map_err(|e| BackendError::bad_settings(format!("settings: {e}")))?;
    s.validate().map_err(core_error)?;
    Ok(s)
}

impl BackendFactory for RideGymFactory {
    fn env_ids(&self) -> Vec<String> {
        let ids = vec![SPEED_BUMPS_ENV_ID.to_owned()];
        #[cfg(feature = "testing")]
        let ids = [ids, vec![TOY_ENV_ID.to_owned()]].concat();
        ids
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
            #[cfg(feature = "testing")]
            TOY_ENV_ID => ToyFactory.make(env_id, num_envs, settings),
            other => Err(BackendError::invalid(format!(
                "unknown env_id `{other}` (served: {})",
                self.env_ids().join(", ")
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
    /// gymnasium's vector info layout for the sub-envs whose episode just ended: each key an
    /// array over the sub-envs plus a `_key` mask; per-bump peaks as [num_envs, max bumps]
    /// float64, NaN-padded.
    fn episode_infos(&self) -> Infos {
        let n = self.scratch.len();
        let mut infos = Infos::new();
        if self.scratch.iter().all(Option::is_none) {
            return infos;
        }
        let mask: Vec<bool> = self.scratch.iter().map(Option::is_some).collect();
        let shape = vec![n as u64];
        let mut scalar = |key: &str, f: &dyn Fn(&EpisodeSummary) -> Option<f64>| {
            let vals: Vec<f64> = self
                .scratch
                .iter()
                .map(|s| s.as_ref().and_then(f).unwrap_or(f64::NAN))
                .collect();
            let m: Vec<bool> = self
                .scratch
                .iter()
                .map(|s| s.as_ref().and_then(f).is_some())
                .collect();
            infos.insert(key.to_owned(), NdArray::from_f64(shape.clone(), &vals));
            infos.insert(format!("_{key}"), NdArray::from_bool(shape.clone(), &m));
        };
        scalar("mean_bump_accel_peak_m_per_s2", &|s| {
            Some(s.mean_bump_accel_peak_m_per_s2)
        });
        scalar("mean_bump_displacement_peak_m", &|s| {
            Some(s.mean_bump_displacement_peak_m)
        });
        scalar("traverse_time_s", &|s| s.traverse_time_s);
        scalar("episode_time_s", &|s| Some(s.episode_time_s));
        scalar("final_speed_m_per_s", &|s| Some(s.final_speed_m_per_s));
        scalar("weighted_rms_m_per_s2", &|s| Some(s.weighted_rms_m_per_s2));
        scalar("vdv_m_per_s1_75", &|s| Some(s.vdv_m_per_s1_75));
        scalar("crest_factor", &|s| Some(s.crest_factor));
        scalar("episode_return", &|s| Some(s.episode_return));
        scalar("episode_length", &|s| Some(s.episode_length as f64));
        let errors: Vec<bool> = self
            .scratch
            .iter()
            .map(|s| s.as_ref().is_some_and(|s| s.error.is_some()))
            .collect();
        infos.insert("error".into(), NdArray::from_bool(shape.clone(), &errors));
        infos.insert("_error".into(), NdArray::from_bool(shape.clone(), &mask));
        let width = self
            .scratch
            .iter()
            .flatten()
            .map(|s| s.bump_accel_peaks_m_per_s2.len())
            .max()
            .unwrap_or(0);
        for (key, pick) in [
            (
                "bump_accel_peaks_m_per_s2",
                (|s: &EpisodeSummary| &s.bump_accel_peaks_m_per_s2)
                    as fn(&EpisodeSummary) -> &Vec<f64>,
            ),
            ("bump_displacement_peaks_m", |s: &EpisodeSummary| {
                &s.bump_displacement_peaks_m
            }),
        ] {
            let mut vals = vec![f64::NAN; n * width];
            for (i, s) in self.scratch.iter().enumerate() {
                if let Some(s) = s {
                    for (j, v) in pick(s).iter().enumerate() {
                        vals[i * width + j] = *v;
                    }
                }
            }
            infos.insert(
                key.to_owned(),
                NdArray::from_f64(vec![n as u64, width as u64], &vals),
            );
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

    fn set_settings(&mut self, index: usize, settings: &Settings) -> Result<(), BackendError> {
        let n = self.env.num_envs();
        let env = self.env.env_mut(index).ok_or_else(|| {
            BackendError::invalid(format!("env_index {index} out of range 0..{n}"))
        })?;
        let s = merged(env.settings(), &settings.0)?;
        env.set_settings(s).map_err(core_error)
    }
}
