//! `ridegym._ridegym.SemiActiveEnv`, `SemiActiveVecEnv` and `DampingBaseline`: SemiActive-v0
//! and its classical damping policies, for `ridegym.semi_active`.

use numpy::{
    PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1, PyReadwriteArray2, PyReadwriteArray3,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use ridegym_control::semi_active::{
    DampingPolicy, Groundhook, Hybrid, Passive, Skyhook, SkyhookPolicy,
};
use ridegym_control::semi_active_lqr::{ClippedLqr, LqrLimits};
use ridegym_core::CoreError;
use ridegym_core::env::{SemiActiveEnv, SemiActiveSettings, SemiActiveVecEnv};

use crate::env_common::{self, JsonEnv};
use crate::{CoreErrorWrapper, CoreResult, json_map, slice_err, summary_dict};
use pyo3::types::PyDict;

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
    /// The scene of the last `render` (its buffers are reused).
    scene: ridegym_render::Scene,
}

crate::env_common::env_pymethods!(PySemiActiveEnv {
    /// A new env from JSON settings, seeded with `seed`.
    #[new]
    fn new(settings_json: &str, seed: u64) -> PyResult<Self> {
        let s = settings_from_json(settings_json)?;
        Ok(PySemiActiveEnv {
            inner: SemiActiveEnv::new(s, seed).map_err(CoreErrorWrapper)?,
            scene: ridegym_render::Scene::default(),
        })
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
        env_common::step_one(py, &mut self.inner, action, &mut obs_out)
    }

    /// Action length.
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }

    /// The raw state after the last step (`STEP_INFO_FIELDS`).
    fn step_info(&self) -> Vec<f64> {
        self.inner.speed_bumps().step_info().to_vec()
    }

    /// Draws the current state into `out` (uint8, C-contiguous, shape (H, W, 3)), the GIL
    /// released: SpeedBumps' side view of the same vehicle and road.
    fn render(&mut self, py: Python<'_>, mut out: PyReadwriteArray3<'_, u8>) -> PyResult<()> {
        crate::render::render_into(py, self.inner.speed_bumps(), &mut self.scene, &mut out)
    }
});

impl JsonEnv for SemiActiveEnv {
    fn settings_from_json(json: &str) -> CoreResult<SemiActiveSettings> {
        settings_from_json(json)
    }
    fn merge(base: &SemiActiveSettings, overrides: &str) -> CoreResult<SemiActiveSettings> {
        merge(base, overrides)
    }
    fn to_json(s: &SemiActiveSettings) -> String {
        to_json(s)
    }
    fn own_settings(&self) -> &SemiActiveSettings {
        self.settings()
    }
    fn running_settings(&self) -> &SemiActiveSettings {
        self.episode_settings()
    }
    fn replace_settings(&mut self, s: SemiActiveSettings) -> Result<(), CoreError> {
        self.set_settings(s)
    }
    /// SpeedBumps' summary keys, with `episode_return` this env's.
    fn info_dict<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.summary()
            .map(|s| {
                let d = summary_dict(py, s)?;
                d.set_item("episode_return", self.episode_return())?;
                Ok(d)
            })
            .transpose()
    }
}

/// N SemiActive-v0 envs stepped in Rust (see `ridegym.SemiActiveVectorEnv`).
#[pyclass(module = "ridegym._ridegym", name = "SemiActiveVecEnv")]
pub struct PySemiActiveVecEnv {
    inner: SemiActiveVecEnv,
}

crate::env_common::vec_env_pymethods!(PySemiActiveVecEnv, PyReadonlyArray2 {
    /// One sub-env per JSON settings string, sub-env `i` seeded `seed + i`.
    #[new]
    #[pyo3(signature = (settings_json, seed, num_threads=0))]
    fn new(settings_json: Vec<String>, seed: u64, num_threads: usize) -> PyResult<Self> {
        Ok(PySemiActiveVecEnv {
            inner: env_common::new_vec(&settings_json, seed, num_threads)?,
        })
    }

    /// Action length.
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
});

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
            "lqr" => {
                need(3)?;
                Box::new(ClippedLqr::new(
                    LqrLimits::new(p[0], p[1], p[2]).map_err(err)?,
                ))
            }
            other => {
                return Err(CoreErrorWrapper(CoreError::invalid(
                    "kind",
                    other,
                    "passive, skyhook-on-off, skyhook, groundhook, hybrid, lqr",
                ))
                .into());
            }
        })
    }
}

#[pymethods]
impl DampingBaseline {
    /// A policy of `kind` with its parameters (passive: c_f, c_r in N s/m; skyhook: c_sky
    /// front, rear; groundhook: c_gnd front, rear; hybrid: gain front, rear, alpha; lqr: the
    /// limits force_n (N), travel_m (m), tyre_deflection_m (m)) for envs of `settings_json`.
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

    /// Starts a new episode for the rows `rows` (a stateful policy, the LQR's observer,
    /// forgets its estimate; the others have no state).
    fn reset_rows(&mut self, rows: Vec<usize>) -> PyResult<()> {
        for i in rows {
            if let Some(p) = self.policies.get_mut(i) {
                p.reset(&self.settings)
                    .map_err(|e| crate::batch::policy_error(&e, ""))?;
            }
        }
        Ok(())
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
