//! `ridegym._ridegym.SemiActiveEnv`, `SemiActiveVecEnv` and `DampingBaseline`: SemiActive-v0
//! and its classical damping policies, for `ridegym.semi_active`.

use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1, PyReadwriteArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use ridegym_control::semi_active::{
    DampingPolicy, Groundhook, Hybrid, Passive, Skyhook, SkyhookPolicy,
};
use ridegym_core::CoreError;
use ridegym_core::env::{SemiActiveEnv, SemiActiveSettings, SemiActiveVecEnv};

use crate::{CoreErrorWrapper, CoreResult, json_map, slice_err, summary_dict};

fn settings_from_json(json: &str) -> CoreResult<SemiActiveSettings> {
    Ok(SemiActiveSettings::from_map(&json_map(json, "settings")?)?)
}

fn merge(base: &SemiActiveSettings, overrides: &str) -> CoreResult<SemiActiveSettings> {
    Ok(base.with_overrides(&json_map(overrides, "options")?)?)
}

fn to_json(s: &SemiActiveSettings) -> String {
    s.to_json().to_string()
}

fn check_len(name: &str, got: usize, want: usize) -> PyResult<()> {
    if got != want {
        return Err(PyValueError::new_err(format!(
            "{name} must have length {want}, got {got}"
        )));
    }
    Ok(())
}

/// One SemiActive-v0 env (see `ridegym.SemiActiveEnv` for the gymnasium wrapper).
#[pyclass(module = "ridegym._ridegym", name = "SemiActiveEnv")]
pub struct PySemiActiveEnv {
    inner: SemiActiveEnv,
}

#[pymethods]
impl PySemiActiveEnv {
    /// A new env from JSON settings, seeded with `seed`.
    #[new]
    fn new(settings_json: &str, seed: u64) -> PyResult<Self> {
        let s = settings_from_json(settings_json)?;
        Ok(PySemiActiveEnv {
            inner: SemiActiveEnv::new(s, seed).map_err(CoreErrorWrapper)?,
        })
    }

    /// Resets into `obs_out` (reseeded if `seed`; `options_json` overrides the settings for
    /// this episode).
    #[pyo3(signature = (obs_out, seed=None, options_json=None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        mut obs_out: PyReadwriteArray1<'_, f32>,
        seed: Option<u64>,
        options_json: Option<&str>,
    ) -> PyResult<()> {
        let options = options_json
            .map(|j| merge(self.inner.settings(), j))
            .transpose()?;
        let obs = obs_out.as_slice_mut().map_err(|_| slice_err("obs_out"))?;
        check_len("obs_out", obs.len(), self.inner.obs_dim())?;
        let inner = &mut self.inner;
        py.detach(|| {
            obs.copy_from_slice(inner.reset(seed, options.as_ref())?);
            Ok::<_, CoreError>(())
        })
        .map_err(CoreErrorWrapper)?;
        Ok(())
    }

    /// One control step with `action` (float32, length `action_dim`), the observation into
    /// `obs_out`; returns `(reward, terminated, truncated)`.
    fn step(
        &mut self,
        py: Python<'_>,
        action: PyReadonlyArray1<'_, f32>,
        mut obs_out: PyReadwriteArray1<'_, f32>,
    ) -> PyResult<(f32, bool, bool)> {
        let action = action
            .as_slice()
            .map_err(|_| PyValueError::new_err("`action` must be C-contiguous"))?;
        let obs = obs_out.as_slice_mut().map_err(|_| slice_err("obs_out"))?;
        check_len("obs_out", obs.len(), self.inner.obs_dim())?;
        let inner = &mut self.inner;
        let r = py
            .detach(|| {
                let r = inner.step(action)?;
                obs.copy_from_slice(inner.observation());
                Ok::<_, CoreError>(r)
            })
            .map_err(CoreErrorWrapper)?;
        Ok((r.reward, r.terminated, r.truncated))
    }

    /// Observation length.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    /// Action length.
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }

    /// The finished episode's summary (SpeedBumps' keys, `episode_return` this env's), or None.
    fn episode_info<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Option<Bound<'py, pyo3::types::PyDict>>> {
        episode_info(py, &self.inner)
    }

    /// The raw state after the last step (`STEP_INFO_FIELDS`).
    fn step_info(&self) -> Vec<f64> {
        self.inner.speed_bumps().step_info().to_vec()
    }

    /// The env's own settings as JSON.
    fn settings_json(&self) -> String {
        to_json(self.inner.settings())
    }

    /// The running episode's settings as JSON.
    fn episode_settings_json(&self) -> String {
        to_json(self.inner.episode_settings())
    }

    /// Replaces fields of the env's own settings (from the next reset).
    fn update_settings_json(&mut self, overrides_json: &str) -> PyResult<()> {
        let s = merge(self.inner.settings(), overrides_json)?;
        self.inner.set_settings(s).map_err(CoreErrorWrapper)?;
        Ok(())
    }
}

fn episode_info<'py>(
    py: Python<'py>,
    env: &SemiActiveEnv,
) -> PyResult<Option<Bound<'py, pyo3::types::PyDict>>> {
    env.summary()
        .map(|s| {
            let d = summary_dict(py, s)?;
            d.set_item("episode_return", env.episode_return())?;
            Ok(d)
        })
        .transpose()
}

/// N SemiActive-v0 envs stepped in Rust (see `ridegym.SemiActiveVectorEnv`).
#[pyclass(module = "ridegym._ridegym", name = "SemiActiveVecEnv")]
pub struct PySemiActiveVecEnv {
    inner: SemiActiveVecEnv,
}

#[pymethods]
impl PySemiActiveVecEnv {
    /// One sub-env per JSON settings string, sub-env `i` seeded `seed + i`.
    #[new]
    #[pyo3(signature = (settings_json, seed, num_threads=0))]
    fn new(settings_json: Vec<String>, seed: u64, num_threads: usize) -> PyResult<Self> {
        let settings = settings_json
            .iter()
            .map(|j| settings_from_json(j))
            .collect::<CoreResult<Vec<_>>>()?;
        let mut inner = SemiActiveVecEnv::new(settings, seed).map_err(CoreErrorWrapper)?;
        inner
            .set_num_threads(num_threads)
            .map_err(CoreErrorWrapper)?;
        Ok(PySemiActiveVecEnv { inner })
    }

    /// Number of sub-envs.
    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    /// Observation length.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    /// Action length.
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }

    /// Resets all sub-envs into `obs_out` (N, obs_dim); `options_json` one object for all.
    #[pyo3(signature = (obs_out, seed=None, options_json=None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        mut obs_out: PyReadwriteArray2<'_, f32>,
        seed: Option<u64>,
        options_json: Option<&str>,
    ) -> PyResult<()> {
        let options = match options_json {
            None => None,
            Some(j) => {
                let mut all = Vec::new();
                for i in 0..self.inner.num_envs() {
                    let base = self.inner.env(i).map(|e| e.settings().clone());
                    all.push(merge(&base.unwrap_or_default(), j)?);
                }
                Some(all)
            }
        };
        let obs = obs_out.as_slice_mut().map_err(|_| slice_err("obs_out"))?;
        let inner = &mut self.inner;
        py.detach(|| inner.reset(seed, options.as_deref(), obs))
            .map_err(CoreErrorWrapper)?;
        Ok(())
    }

    /// Steps all sub-envs (NEXT_STEP autoreset) with `actions` (N, action_dim).
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f32>,
        mut obs_out: PyReadwriteArray2<'_, f32>,
        mut reward_out: PyReadwriteArray1<'_, f32>,
        mut terminated_out: PyReadwriteArray1<'_, bool>,
        mut truncated_out: PyReadwriteArray1<'_, bool>,
    ) -> PyResult<()> {
        let actions = actions
            .as_slice()
            .map_err(|_| PyValueError::new_err("`actions` must be C-contiguous"))?;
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
        let inner = &mut self.inner;
        py.detach(|| inner.step(actions, obs, rew, te, tr))
            .map_err(CoreErrorWrapper)?;
        Ok(())
    }

    /// Resets now the sub-envs whose episode just ended (SB3's convention); returns how many.
    fn reset_ended(
        &mut self,
        py: Python<'_>,
        mut obs_out: PyReadwriteArray2<'_, f32>,
    ) -> PyResult<usize> {
        let obs = obs_out.as_slice_mut().map_err(|_| slice_err("obs_out"))?;
        let inner = &mut self.inner;
        Ok(py
            .detach(|| inner.reset_ended(obs))
            .map_err(CoreErrorWrapper)?)
    }

    /// `[(index, summary dict)]` of the sub-envs whose episode ended on the last step.
    fn episode_infos<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Vec<(usize, Bound<'py, pyo3::types::PyDict>)>> {
        let mut out = Vec::new();
        for i in 0..self.inner.num_envs() {
            if let Some(e) = self.inner.env(i)
                && let Some(d) = episode_info(py, e)?
            {
                out.push((i, d));
            }
        }
        Ok(out)
    }

    /// Sub-env `index`'s own settings as JSON.
    fn env_settings_json(&self, index: usize) -> PyResult<String> {
        self.inner
            .env(index)
            .map(|e| to_json(e.settings()))
            .ok_or_else(|| PyValueError::new_err(format!("no sub-env {index}")))
    }
}

/// The default settings of SemiActive-v0 as JSON.
#[pyfunction]
fn semi_active_default_settings_json() -> String {
    to_json(&SemiActiveSettings::default())
}

/// Validates JSON settings of SemiActive-v0 and returns them complete, with the observation
/// field names and the action length: `(settings_json, observation_fields, action_dim)`.
#[pyfunction]
fn semi_active_resolve(settings_json: &str) -> PyResult<(String, Vec<String>, usize)> {
    let s = settings_from_json(settings_json)?;
    Ok((to_json(&s), s.observation_fields(), s.action_dim()))
}

/// A classical damping policy for SemiActive-v0, one state per row of a batch.
#[pyclass(module = "ridegym._ridegym")]
pub struct DampingBaseline {
    kind: String,
    params: Vec<f64>,
    settings: SemiActiveSettings,
    policies: Vec<Box<dyn DampingPolicy>>,
}

impl DampingBaseline {
    fn make(&self) -> PyResult<Box<dyn DampingPolicy>> {
        let p = &self.params;
        let need = |n: usize| -> PyResult<()> {
            if p.len() != n {
                return Err(PyValueError::new_err(format!(
                    "{} takes {n} parameters, got {}",
                    self.kind,
                    p.len()
                )));
            }
            Ok(())
        };
        let err = |e| crate::batch::policy_error(&e, "");
        Ok(match self.kind.as_str() {
            "passive" => {
                need(2)?;
                Box::new(Passive::of_coefficients(&self.settings, p[0], p[1]).map_err(err)?)
            }
            "skyhook-on-off" => {
                need(0)?;
                Box::new(SkyhookPolicy::new(Skyhook::OnOff).map_err(err)?)
            }
            "skyhook" => {
                need(2)?;
                Box::new(
                    SkyhookPolicy::new(Skyhook::Continuous {
                        c_sky: [p[0], p[1]],
                    })
                    .map_err(err)?,
                )
            }
            "groundhook" => {
                need(2)?;
                Box::new(Groundhook::new([p[0], p[1]]).map_err(err)?)
            }
            "hybrid" => {
                need(3)?;
                Box::new(Hybrid::new([p[0], p[1]], p[2]).map_err(err)?)
            }
            other => {
                return Err(CoreErrorWrapper(CoreError::invalid(
                    "kind",
                    other,
                    "passive, skyhook-on-off, skyhook, groundhook, hybrid",
                ))
                .into());
            }
        })
    }
}

#[pymethods]
impl DampingBaseline {
    /// A policy of `kind` with its parameters (passive: c_f, c_r in N s/m; skyhook: c_sky
    /// front, rear; groundhook: c_gnd front, rear; hybrid: gain front, rear, alpha) for envs
    /// of `settings_json`.
    #[new]
    #[pyo3(signature = (kind, params, settings_json = "{}"))]
    fn new(kind: &str, params: Vec<f64>, settings_json: &str) -> PyResult<Self> {
        let mut b = DampingBaseline {
            kind: kind.to_string(),
            params,
            settings: settings_from_json(settings_json)?,
            policies: Vec::new(),
        };
        let mut p = b.make()?;
        p.reset(&b.settings)
            .map_err(|e| crate::batch::policy_error(&e, ""))?;
        b.policies.push(p);
        Ok(b)
    }

    /// The policy's name.
    #[getter]
    fn name(&self) -> String {
        self.policies[0].name()
    }

    /// Actions for a batch of observations (N, obs_dim) into `out` (N, action_dim).
    fn act(
        &mut self,
        obs: PyReadonlyArray2<'_, f32>,
        mut out: PyReadwriteArray2<'_, f32>,
    ) -> PyResult<()> {
        let (n, d) = obs.as_array().dim();
        let a = self.settings.action_dim();
        let obs = obs
            .as_slice()
            .map_err(|_| PyValueError::new_err("`obs` must be C-contiguous"))?;
        let out = out.as_slice_mut().map_err(|_| slice_err("out"))?;
        check_len("out", out.len(), n * a)?;
        while self.policies.len() < n {
            let mut p = self.make()?;
            p.reset(&self.settings)
                .map_err(|e| crate::batch::policy_error(&e, ""))?;
            self.policies.push(p);
        }
        for (i, p) in self.policies.iter_mut().take(n).enumerate() {
            p.act(&obs[i * d..(i + 1) * d], &mut out[i * a..(i + 1) * a])
                .map_err(|e| crate::batch::policy_error(&e, ""))?;
        }
        Ok(())
    }
}

/// Adds the SemiActive-v0 classes and functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySemiActiveEnv>()?;
    m.add_class::<PySemiActiveVecEnv>()?;
    m.add_class::<DampingBaseline>()?;
    m.add_function(wrap_pyfunction!(semi_active_default_settings_json, m)?)?;
    m.add_function(wrap_pyfunction!(semi_active_resolve, m)?)?;
    Ok(())
}
