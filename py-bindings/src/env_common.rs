//! What the SpeedBumps and SemiActive classes share: JSON settings of a [`SubEnv`], and the
//! reset / step / autoreset / settings methods of one env and of a [`VecEnvOf`], written once
//! and called by each `#[pymethods]` (pyo3 classes cannot be generic); the vector classes'
//! shared Python methods themselves are generated once by [`vec_env_pymethods`].

use numpy::{PyReadwriteArray1, PyReadwriteArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use ridegym_core::CoreError;
use ridegym_core::env::{SubEnv, VecEnvOf};

use crate::{CoreErrorWrapper, CoreResult, parse_error, slice_err};

/// A [`SubEnv`] whose settings cross the boundary as JSON, with its own and running settings.
pub(crate) trait JsonEnv: SubEnv {
    /// Settings from a JSON object, defaults for the keys not given.
    fn settings_from_json(json: &str) -> CoreResult<Self::Settings>;
    /// `base` with the keys of the JSON object `overrides` replaced.
    fn merge(base: &Self::Settings, overrides: &str) -> CoreResult<Self::Settings>;
    /// The settings as JSON.
    fn to_json(s: &Self::Settings) -> String;
    /// The env's own settings.
    fn own_settings(&self) -> &Self::Settings;
    /// The running episode's settings.
    fn running_settings(&self) -> &Self::Settings;
    /// Replaces the env's own settings (from the next reset).
    fn replace_settings(&mut self, s: Self::Settings) -> Result<(), CoreError>;
    /// The ended episode's summary as a dict, or None while it runs.
    fn info_dict<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>>;
}

fn index_err(index: usize, n: usize) -> PyErr {
    pyo3::exceptions::PyIndexError::new_err(format!("sub-env index {index} out of range 0..{n}"))
}

/// `obs_out` as a mutable slice of `dim` floats.
pub(crate) fn obs_slice<'a>(
    obs_out: &'a mut PyReadwriteArray1<'_, f32>,
    dim: usize,
) -> PyResult<&'a mut [f32]> {
    let obs = obs_out.as_slice_mut().map_err(|_| slice_err("obs_out"))?;
    if obs.len() != dim {
        return Err(PyValueError::new_err(format!(
            "obs_out must have length {dim}"
        )));
    }
    Ok(obs)
}

/// One env: resets (reseeded if `seed`, `options_json` over its own settings for this
/// episode) into `obs_out`, the GIL released.
pub(crate) fn reset_one<E: JsonEnv>(
    py: Python<'_>,
    env: &mut E,
    obs_out: &mut PyReadwriteArray1<'_, f32>,
    seed: Option<u64>,
    options_json: Option<&str>,
) -> PyResult<()> {
    let options = options_json
        .map(|j| E::merge(env.own_settings(), j))
        .transpose()?;
    let obs = obs_slice(obs_out, env.observation_len())?;
    py.detach(|| {
        obs.copy_from_slice(env.reset_episode(seed, options.as_ref())?);
        Ok::<_, CoreError>(())
    })
    .map_err(CoreErrorWrapper)?;
    Ok(())
}

/// One env: a control step with `action`, the observation into `obs_out`; returns
/// `(reward, terminated, truncated)`.
pub(crate) fn step_one<E: JsonEnv>(
    py: Python<'_>,
    env: &mut E,
    action: &[f32],
    obs_out: &mut PyReadwriteArray1<'_, f32>,
) -> PyResult<(f32, bool, bool)> {
    let obs = obs_slice(obs_out, env.observation_len())?;
    let r = py
        .detach(|| {
            let r = env.step_action(action)?;
            obs.copy_from_slice(env.current_observation());
            Ok::<_, CoreError>(r)
        })
        .map_err(CoreErrorWrapper)?;
    Ok((r.reward, r.terminated, r.truncated))
}

/// One env: replaces keys of its own settings (from the next reset).
pub(crate) fn update_settings<E: JsonEnv>(env: &mut E, overrides_json: &str) -> PyResult<()> {
    let s = E::merge(env.own_settings(), overrides_json)?;
    env.replace_settings(s).map_err(CoreErrorWrapper)?;
    Ok(())
}

/// A vector env of one sub-env per JSON settings string, sub-env `i` seeded `seed + i`, on
/// `num_threads` threads (0: rayon's global pool).
pub(crate) fn new_vec<E: JsonEnv>(
    settings_json: &[String],
    seed: u64,
    num_threads: usize,
) -> PyResult<VecEnvOf<E>> {
    let settings = settings_json
        .iter()
        .map(|j| E::settings_from_json(j))
        .collect::<CoreResult<Vec<_>>>()?;
    let mut inner = VecEnvOf::new(settings, seed).map_err(CoreErrorWrapper)?;
    inner
        .set_num_threads(num_threads)
        .map_err(CoreErrorWrapper)?;
    Ok(inner)
}

/// Sub-env `index`, or Python's IndexError.
pub(crate) fn sub_env<E: JsonEnv>(v: &VecEnvOf<E>, index: usize) -> PyResult<&E> {
    v.env(index).ok_or_else(|| index_err(index, v.num_envs()))
}

/// Resets all sub-envs into `obs_out`; `options_json` (one JSON object for all, or a JSON
/// list of N objects/nulls) overrides each sub-env's settings for this episode.
pub(crate) fn reset_vec<E: JsonEnv>(
    py: Python<'_>,
    v: &mut VecEnvOf<E>,
    obs_out: &mut PyReadwriteArray2<'_, f32>,
    seed: Option<u64>,
    options_json: Option<&str>,
) -> PyResult<()> {
    let n = v.num_envs();
    let options = match options_json {
        None => None,
        Some(j) => {
            let value: serde_json::Value =
                serde_json::from_str(j).map_err(|e| parse_error("reset options", e))?;
            let per_env: Vec<Option<String>> = match value {
                serde_json::Value::Array(items) => {
                    if items.len() != n {
                        return Err(CoreErrorWrapper(CoreError::invalid(
                            "options",
                            format!("a list of {} entries", items.len()),
                            format!("a dict, or a list of {n} dicts"),
                        ))
                        .into());
                    }
                    items
                        .into_iter()
                        .map(|x| (!x.is_null()).then(|| x.to_string()))
                        .collect()
                }
                other => vec![Some(other.to_string()); n],
            };
            let mut all = Vec::with_capacity(n);
            for (i, o) in per_env.iter().enumerate() {
                let base = sub_env(v, i)?.own_settings();
                all.push(match o {
                    Some(o) => E::merge(base, o)?,
                    None => base.clone(),
                });
            }
            Some(all)
        }
    };
    let obs = obs_out.as_slice_mut().map_err(|_| slice_err("obs_out"))?;
    py.detach(|| v.reset(seed, options.as_deref(), obs))
        .map_err(CoreErrorWrapper)?;
    Ok(())
}

/// Steps all sub-envs (NEXT_STEP autoreset) with `actions` (`num_envs * action_dim`), writing
/// into the given arrays, the GIL released.
pub(crate) fn step_vec<E: JsonEnv>(
    py: Python<'_>,
    v: &mut VecEnvOf<E>,
    actions: &[f32],
    obs_out: &mut PyReadwriteArray2<'_, f32>,
    reward_out: &mut PyReadwriteArray1<'_, f32>,
    terminated_out: &mut PyReadwriteArray1<'_, bool>,
    truncated_out: &mut PyReadwriteArray1<'_, bool>,
) -> PyResult<()> {
    let obs = obs_out.as_slice_mut().map_err(|_| slice_err("obs_out"))?;
    let rew = reward_out
        .as_slice_mut()
        .map_err(|_| slice_err("reward_out"))?;
    let te = terminated_out
        .as_slice_mut()
        .map_err(|_| slice_err("terminated_out"))?;
    let tr = truncated_out
        .as_slice_mut()
        .map_err(|_| slice_err("truncated_out"))?;
    py.detach(|| v.step(actions, obs, rew, te, tr))
        .map_err(CoreErrorWrapper)?;
    Ok(())
}

/// Resets now the sub-envs whose episode just ended (stable-baselines3's convention), writing
/// their rows of `obs_out`; returns how many.
pub(crate) fn reset_ended_vec<E: JsonEnv>(
    py: Python<'_>,
    v: &mut VecEnvOf<E>,
    obs_out: &mut PyReadwriteArray2<'_, f32>,
) -> PyResult<usize> {
    let obs = obs_out.as_slice_mut().map_err(|_| slice_err("obs_out"))?;
    Ok(py.detach(|| v.reset_ended(obs)).map_err(CoreErrorWrapper)?)
}

/// `[(index, summary dict)]` of the sub-envs whose episode ended on the last step.
pub(crate) fn episode_infos_vec<'py, E: JsonEnv>(
    py: Python<'py>,
    v: &VecEnvOf<E>,
) -> PyResult<Vec<(usize, Bound<'py, PyDict>)>> {
    let mut out = Vec::new();
    for i in 0..v.num_envs() {
        if let Some(d) = sub_env(v, i)?.info_dict(py)? {
            out.push((i, d));
        }
    }
    Ok(out)
}

/// Sub-env `index`'s own settings (`running` false) or running-episode settings as JSON.
pub(crate) fn env_settings_json<E: JsonEnv>(
    v: &VecEnvOf<E>,
    index: usize,
    running: bool,
) -> PyResult<String> {
    let e = sub_env(v, index)?;
    Ok(E::to_json(if running {
        e.running_settings()
    } else {
        e.own_settings()
    }))
}

/// Replaces keys of sub-env `index`'s own settings (from its next reset).
pub(crate) fn update_env_settings<E: JsonEnv>(
    v: &mut VecEnvOf<E>,
    index: usize,
    overrides_json: &str,
) -> PyResult<()> {
    let n = v.num_envs();
    let e = v.env_mut(index).ok_or_else(|| index_err(index, n))?;
    update_settings(e, overrides_json)
}

/// The `#[pymethods]` block of a vector-env class whose `inner` is a [`VecEnvOf`]: the class's
/// own methods (`$own`: its constructor, ...), then the methods both vector classes have,
/// written once here (pyo3 takes one `#[pymethods]` block per class and no generic classes).
/// `$actions` is the numpy array type of `step`'s actions (`PyReadonlyArray1` for one
/// component per sub-env, `PyReadonlyArray2` for several).
macro_rules! vec_env_pymethods {
    ($ty:ident, $actions:ident { $($own:tt)* }) => {
        #[::pyo3::pymethods]
        impl $ty {
            $($own)*

            /// Steps all sub-envs (NEXT_STEP autoreset) with `actions` (float32, shape (N,)
            /// with one component, (N, action_dim) with more), writing into the given arrays.
            fn step(
                &mut self,
                py: ::pyo3::Python<'_>,
                actions: ::numpy::$actions<'_, f32>,
                mut obs_out: ::numpy::PyReadwriteArray2<'_, f32>,
                mut reward_out: ::numpy::PyReadwriteArray1<'_, f32>,
                mut terminated_out: ::numpy::PyReadwriteArray1<'_, bool>,
                mut truncated_out: ::numpy::PyReadwriteArray1<'_, bool>,
            ) -> ::pyo3::PyResult<()> {
                let actions = actions.as_slice().map_err(|_| {
                    ::pyo3::exceptions::PyValueError::new_err("`actions` must be C-contiguous")
                })?;
                $crate::env_common::step_vec(
                    py,
                    &mut self.inner,
                    actions,
                    &mut obs_out,
                    &mut reward_out,
                    &mut terminated_out,
                    &mut truncated_out,
                )
            }

            /// Number of sub-envs.
            #[getter]
            fn num_envs(&self) -> usize {
                self.inner.num_envs()
            }

            /// Number of observation fields of each sub-env.
            #[getter]
            fn obs_dim(&self) -> usize {
                self.inner.obs_dim()
            }

            /// Resets all sub-envs into `obs_out` (float32, shape (N, obs_dim)); `options_json`
            /// (one JSON object for all, or a JSON list of N objects/nulls) overrides each
            /// sub-env's settings for this episode.
            #[pyo3(signature = (obs_out, seed=None, options_json=None))]
            fn reset(
                &mut self,
                py: ::pyo3::Python<'_>,
                mut obs_out: ::numpy::PyReadwriteArray2<'_, f32>,
                seed: Option<u64>,
                options_json: Option<&str>,
            ) -> ::pyo3::PyResult<()> {
                $crate::env_common::reset_vec(py, &mut self.inner, &mut obs_out, seed, options_json)
            }

            /// Resets now the sub-envs whose episode just ended (stable-baselines3's
            /// convention), writing their rows of `obs_out`; returns how many.
            fn reset_ended(
                &mut self,
                py: ::pyo3::Python<'_>,
                mut obs_out: ::numpy::PyReadwriteArray2<'_, f32>,
            ) -> ::pyo3::PyResult<usize> {
                $crate::env_common::reset_ended_vec(py, &mut self.inner, &mut obs_out)
            }

            /// `[(index, summary dict)]` of the sub-envs whose episode ended on the last step.
            fn episode_infos<'py>(
                &self,
                py: ::pyo3::Python<'py>,
            ) -> ::pyo3::PyResult<Vec<(usize, ::pyo3::Bound<'py, ::pyo3::types::PyDict>)>> {
                $crate::env_common::episode_infos_vec(py, &self.inner)
            }

            /// Sub-env `index`'s own settings as JSON.
            fn env_settings_json(&self, index: usize) -> ::pyo3::PyResult<String> {
                $crate::env_common::env_settings_json(&self.inner, index, false)
            }

            /// Sub-env `index`'s running-episode settings as JSON.
            fn env_episode_settings_json(&self, index: usize) -> ::pyo3::PyResult<String> {
                $crate::env_common::env_settings_json(&self.inner, index, true)
            }

            /// Replaces fields of sub-env `index`'s own settings (from its next reset).
            fn update_env_settings_json(
                &mut self,
                index: usize,
                overrides_json: &str,
            ) -> ::pyo3::PyResult<()> {
                $crate::env_common::update_env_settings(&mut self.inner, index, overrides_json)
            }

            /// Rebuilds the stepping pool with `num_threads` threads (0: rayon's global pool).
            fn set_num_threads(&mut self, num_threads: usize) -> ::pyo3::PyResult<()> {
                self.inner
                    .set_num_threads(num_threads)
                    .map_err($crate::CoreErrorWrapper)?;
                Ok(())
            }
        }
    };
}
pub(crate) use vec_env_pymethods;

/// The `#[pymethods]` block of a single-env class whose `inner` is a [`JsonEnv`]: the class's
/// own methods (`$own`), then the methods both single-env classes have, written once here.
macro_rules! env_pymethods {
    ($ty:ident { $($own:tt)* }) => {
        #[::pyo3::pymethods]
        impl $ty {
            $($own)*

            /// Resets (reseeded if `seed`; `options_json` overrides the settings for this
            /// episode) and writes the first observation into `obs_out` (float32, length
            /// obs_dim).
            #[pyo3(signature = (obs_out, seed=None, options_json=None))]
            fn reset(
                &mut self,
                py: ::pyo3::Python<'_>,
                mut obs_out: ::numpy::PyReadwriteArray1<'_, f32>,
                seed: Option<u64>,
                options_json: Option<&str>,
            ) -> ::pyo3::PyResult<()> {
                $crate::env_common::reset_one(py, &mut self.inner, &mut obs_out, seed, options_json)
            }

            /// Number of observation fields.
            #[getter]
            fn obs_dim(&self) -> usize {
                self.inner.obs_dim()
            }

            /// The finished episode's summary as a dict, or None while it runs.
            fn episode_info<'py>(
                &self,
                py: ::pyo3::Python<'py>,
            ) -> ::pyo3::PyResult<Option<::pyo3::Bound<'py, ::pyo3::types::PyDict>>> {
                $crate::env_common::JsonEnv::info_dict(&self.inner, py)
            }

            /// The env's own settings as JSON.
            fn settings_json(&self) -> String {
                $crate::env_common::own_settings_json(&self.inner)
            }

            /// The running episode's settings as JSON.
            fn episode_settings_json(&self) -> String {
                $crate::env_common::running_settings_json(&self.inner)
            }

            /// Replaces fields of the env's own settings (from the next reset).
            fn update_settings_json(&mut self, overrides_json: &str) -> ::pyo3::PyResult<()> {
                $crate::env_common::update_settings(&mut self.inner, overrides_json)
            }

            /// Records the last `window_s` seconds of speed and CG vertical acceleration for
            /// `render`'s strip chart (None stops); the trajectory is unchanged.
            #[pyo3(signature = (window_s=None))]
            fn record_scene_history(&mut self, window_s: Option<f64>) -> ::pyo3::PyResult<()> {
                self.inner
                    .record_scene_history(window_s)
                    .map_err($crate::CoreErrorWrapper)?;
                Ok(())
            }
        }
    };
}
pub(crate) use env_pymethods;

/// The env's own settings as JSON.
pub(crate) fn own_settings_json<E: JsonEnv>(env: &E) -> String {
    E::to_json(env.own_settings())
}

/// The running episode's settings as JSON.
pub(crate) fn running_settings_json<E: JsonEnv>(env: &E) -> String {
    E::to_json(env.running_settings())
}
