//! The server's backend onto ridegym's in-process vector environment
//! ([`ridegym_core::env::VecEnvOf`]): `ridegym/SpeedBumps-v0` and `-v1`, `ridegym/SemiActive-v0`,
//! plus, with the `testing` feature, the cheap test env `ridegym/Toy-v0` of `server::toy`.

use ridegym_core::env::semi_active::{ENV_ID as SEMI_ACTIVE_ID, OBS_BOUND};
use ridegym_core::env::{
    Env, EnvVersion, EpisodeSettings, EpisodeSummary, InfoValue, STEP_INFO_FIELDS, SemiActiveEnv,
    SemiActiveSettings, SubEnv, VecEnvOf, observation_bounds,
};
use ridegym_core::{CoreError, ErrorKind};
use serde_json::{Map, Value};

use super::backend::{BackendError, BackendFactory, EnvBackend, Spaces, StepBuffers};
use super::protocol::{Infos, NdArray, Settings};
#[cfg(feature = "testing")]
use super::toy::{TOY_ENV_ID, ToyFactory};

/// The env id of the speed-bump environments, version 0 (as registered in gymnasium).
pub const SPEED_BUMPS_ENV_ID: &str = "ridegym/SpeedBumps-v0";
/// The env id of version 1 (symmetric action, speed floor, peak reward, order-one
/// observations): the same env on [`EpisodeSettings::defaults_for`]`(EnvVersion::V1)`.
pub const SPEED_BUMPS_V1_ENV_ID: &str = "ridegym/SpeedBumps-v1";
/// The env id of the semi-active suspension env (damping as the action).
pub const SEMI_ACTIVE_ENV_ID: &str = SEMI_ACTIVE_ID;

/// What the server needs of one env beside [`SubEnv`]: settings merged from the client's
/// JSON maps, the spaces, the per-step raw state and the summary it reports.
pub trait ServedEnv: SubEnv<Settings: Default> {
    /// `base` with the keys of `overrides` replaced (the core's one merge).
    fn merge(
        base: &Self::Settings,
        overrides: &Map<String, Value>,
    ) -> Result<Self::Settings, CoreError>;
    /// The env's own settings.
    fn own_settings(&self) -> &Self::Settings;
    /// Replaces the env's own settings (from its next reset).
    fn replace_settings(&mut self, s: Self::Settings) -> Result<(), CoreError>;
    /// The observation and action bounds of envs with `settings`.
    fn spaces_of(settings: &Self::Settings) -> Spaces;
    /// The raw state after the last step ([`STEP_INFO_FIELDS`]).
    fn raw_state(&self) -> [f64; STEP_INFO_FIELDS.len()];
    /// The ended episode's summary as reported (its `episode_return` this env's).
    fn reported_summary(&self) -> Option<EpisodeSummary>;
}

impl ServedEnv for Env {
    fn merge(
        base: &EpisodeSettings,
        overrides: &Map<String, Value>,
    ) -> Result<EpisodeSettings, CoreError> {
        base.with_overrides(overrides)
    }
    fn own_settings(&self) -> &EpisodeSettings {
        self.settings()
    }
    fn replace_settings(&mut self, s: EpisodeSettings) -> Result<(), CoreError> {
        self.set_settings(s)
    }
    fn spaces_of(settings: &EpisodeSettings) -> Spaces {
        // The bounds' length is the version's observation size (11 for v0, 12 for v1).
        let (lo, hi) = observation_bounds(settings);
        Spaces {
            obs_low: lo.to_vec(),
            obs_high: hi.to_vec(),
            action_low: vec![-1.0],
            action_high: vec![1.0],
        }
    }
    fn raw_state(&self) -> [f64; STEP_INFO_FIELDS.len()] {
        self.step_info()
    }
    fn reported_summary(&self) -> Option<EpisodeSummary> {
        self.summary().cloned()
    }
}

impl ServedEnv for SemiActiveEnv {
    fn merge(
        base: &SemiActiveSettings,
        overrides: &Map<String, Value>,
    ) -> Result<SemiActiveSettings, CoreError> {
        base.with_overrides(overrides)
    }
    fn own_settings(&self) -> &SemiActiveSettings {
        self.settings()
    }
    fn replace_settings(&mut self, s: SemiActiveSettings) -> Result<(), CoreError> {
        self.set_settings(s)
    }
    fn spaces_of(settings: &SemiActiveSettings) -> Spaces {
        let (d, a) = (settings.obs_dim(), settings.action_dim());
        Spaces {
            obs_low: vec![-OBS_BOUND; d],
            obs_high: vec![OBS_BOUND; d],
            action_low: vec![-1.0; a],
            action_high: vec![1.0; a],
        }
    }
    fn raw_state(&self) -> [f64; STEP_INFO_FIELDS.len()] {
        self.speed_bumps().step_info()
    }
    fn reported_summary(&self) -> Option<EpisodeSummary> {
        // As in-process (`ridegym.SemiActiveEnv`): the return is SemiActive's reward's.
        self.summary().cloned().map(|mut s| {
            s.episode_return = self.episode_return();
            s
        })
    }
}

/// Makes `ridegym/SpeedBumps-v0`, `-v1` and `ridegym/SemiActive-v0` vector envs (and
/// `ridegym/Toy-v0` with the `testing` feature).
#[derive(Debug, Default, Clone, Copy)]
pub struct RideGymFactory;

fn core_error(e: CoreError) -> BackendError {
    match e.kind() {
        ErrorKind::InvalidSetting => BackendError::bad_settings(e.to_string()),
        ErrorKind::InvalidAction => BackendError::invalid(e.to_string()),
        ErrorKind::Usage | ErrorKind::Simulation => BackendError::env(e.to_string()),
    }
}

/// A backend of `num_envs` sub-envs, each of `base` with its client map merged in.
fn backend<E: ServedEnv + 'static>(
    base: &E::Settings,
    num_envs: usize,
    settings: &[Settings],
) -> Result<Box<dyn EnvBackend>, BackendError> {
    let per_env = settings
        .iter()
        .map(|s| E::merge(base, &s.0).map_err(core_error))
        .collect::<Result<Vec<_>, _>>()?;
    if per_env.len() != num_envs {
        return Err(BackendError::invalid(format!(
            "settings: {} maps for num_envs = {num_envs}",
            per_env.len()
        )));
    }
    let env = VecEnvOf::<E>::new(per_env, 0).map_err(core_error)?;
    Ok(Box::new(VecBackend {
        env,
        scratch: Vec::new(),
        step_info: Vec::new(),
    }))
}

impl BackendFactory for RideGymFactory {
    fn env_ids(&self) -> Vec<String> {
        let ids = vec![
            SPEED_BUMPS_ENV_ID.to_owned(),
            SPEED_BUMPS_V1_ENV_ID.to_owned(),
            SEMI_ACTIVE_ENV_ID.to_owned(),
        ];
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
            SPEED_BUMPS_ENV_ID | SPEED_BUMPS_V1_ENV_ID => {
                let version = if env_id == SPEED_BUMPS_V1_ENV_ID {
                    EnvVersion::V1
                } else {
                    EnvVersion::V0
                };
                backend::<Env>(&EpisodeSettings::defaults_for(version), num_envs, settings)
            }
            SEMI_ACTIVE_ENV_ID => {
                backend::<SemiActiveEnv>(&SemiActiveSettings::default(), num_envs, settings)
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
struct VecBackend<E: ServedEnv> {
    env: VecEnvOf<E>,
    /// Per-env summaries of the episodes that just ended (reused).
    scratch: Vec<Option<EpisodeSummary>>,
    /// Per-step infos, `num_envs x STEP_INFO_FIELDS` row-major (reused).
    step_info: Vec<f64>,
}

impl<E: ServedEnv> VecBackend<E> {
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

    /// Every step's raw state ([`STEP_INFO_FIELDS`]) as float64 `[num_envs]` arrays with
    /// all-true masks (since protocol 1.3), the in-process envs' per-step infos: for an env
    /// whose episode just ended, its final state.
    fn insert_step_infos(&mut self, infos: &mut Infos) {
        let n = self.env.num_envs();
        let w = STEP_INFO_FIELDS.len();
        self.step_info.resize(n * w, 0.0);
        for (i, row) in self.step_info.chunks_mut(w).enumerate() {
            if let Some(e) = self.env.env(i) {
                row.copy_from_slice(&e.raw_state());
            }
        }
        let shape = vec![n as u64];
        let mask = vec![true; n];
        for (j, key) in STEP_INFO_FIELDS.iter().enumerate() {
            let column: Vec<f64> = (0..n).map(|i| self.step_info[i * w + j]).collect();
            infos.insert((*key).to_owned(), NdArray::from_f64(shape.clone(), &column));
            infos.insert(format!("_{key}"), NdArray::from_bool(shape.clone(), &mask));
        }
    }
}

impl<E: ServedEnv> EnvBackend for VecBackend<E> {
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }

    fn spaces(&self) -> Spaces {
        match self.env.env(0) {
            Some(e) => E::spaces_of(e.own_settings()),
            None => E::spaces_of(&E::Settings::default()),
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
                        .map(|e| e.own_settings().clone())
                        .unwrap_or_default();
                    v.push(E::merge(&base, &m.0).map_err(core_error)?);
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
                self.env.env(i).and_then(E::reported_summary)
            } else {
                None
            });
        }
        let mut infos = self.episode_infos();
        self.insert_step_infos(&mut infos);
        Ok(infos)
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
        let s = E::merge(env.own_settings(), &settings.0).map_err(core_error)?;
        env.replace_settings(s).map_err(core_error)
    }
}
