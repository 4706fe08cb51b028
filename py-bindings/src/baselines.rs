//! `ridegym._ridegym.BaselinePolicy`: the Rust baselines (constant, PID, LQR) behind the
//! Python `ridegym.baselines` classes, one policy state per row of a batch of observations.

use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use ridegym_control::batch::PolicySpec;
use ridegym_control::policy::{Policy, PolicyError};
use ridegym_core::CoreError;
use ridegym_core::env::{EpisodeSettings, OBS_DIM};

use crate::CoreErrorWrapper;

fn policy_err(e: PolicyError) -> PyErr {
    crate::batch::policy_error(&e, "")
}

fn json_err(what: &str, e: serde_json::Error) -> PyErr {
    CoreErrorWrapper(CoreError::Parse {
        what: what.to_string(),
        message: e.to_string(),
    })
    .into()
}

/// One policy kind with its configuration, and one policy state per sub-env.
#[pyclass(module = "ridegym._ridegym")]
pub struct BaselinePolicy {
    kind: String,
    config_json: String,
    settings: Vec<EpisodeSettings>,
    policies: Vec<Box<dyn Policy>>,
}

impl BaselinePolicy {
    fn make(&self) -> Result<Box<dyn Policy>, PyErr> {
        // The one dispatch from a name to a policy (also `ridegym simulate`'s).
        PolicySpec::parse(&self.kind, Some(&self.config_json))
            .and_then(|spec| spec.build())
            .map_err(policy_err)
    }

    fn settings_of(&self, i: usize) -> EpisodeSettings {
        self.settings
            .get(i)
            .or(self.settings.last())
            .cloned()
            .unwrap_or_default()
    }

    fn ensure(&mut self, n: usize) -> PyResult<()> {
        while self.policies.len() < n {
            let mut p = self.make()?;
            let s = self.settings_of(self.policies.len());
            p.reset(&s).map_err(policy_err)?;
            self.policies.push(p);
        }
        Ok(())
    }
}

#[pymethods]
impl BaselinePolicy {
    /// A policy of `kind` (constant, pid, lqr) with its settings as JSON (`null` or empty:
    /// defaults).
    #[new]
    #[pyo3(signature = (kind, config_json = None))]
    fn new(kind: &str, config_json: Option<&str>) -> PyResult<Self> {
        let mut p = BaselinePolicy {
            kind: kind.to_string(),
            config_json: config_json.unwrap_or("null").to_string(),
            settings: vec![EpisodeSettings::default()],
            policies: Vec::new(),
        };
        p.make()?;
        p.ensure(1)?;
        Ok(p)
    }

    /// The policy's name.
    fn name(&self) -> String {
        self.policies
            .first()
            .map_or(self.kind.clone(), |p| p.name().to_string())
    }

    /// Sets the episode settings (JSON list, one per sub-env, or one object for all) and resets
    /// every policy state with them.
    fn set_settings(&mut self, settings_json: &str) -> PyResult<()> {
        let v: serde_json::Value =
            serde_json::from_str(settings_json).map_err(|e| json_err("episode settings", e))?;
        let list = match v {
            serde_json::Value::Array(a) => a,
            other => vec![other],
        };
        let mut settings = Vec::with_capacity(list.len());
        for item in list {
            let s: EpisodeSettings =
                serde_json::from_value(item).map_err(|e| json_err("episode settings", e))?;
            s.validate().map_err(CoreErrorWrapper)?;
            settings.push(s);
        }
        if settings.is_empty() {
            return Err(PyValueError::new_err("settings: at least one"));
        }
        self.settings = settings;
        let n = self.policies.len().max(self.settings.len());
        self.policies.clear();
        self.ensure(n)
    }

    /// Resets the state of sub-env `index` (all if None) for a new episode.
    #[pyo3(signature = (index = None))]
    fn reset(&mut self, index: Option<usize>) -> PyResult<()> {
        match index {
            Some(i) => {
                self.ensure(i + 1)?;
                let s = self.settings_of(i);
                self.policies[i].reset(&s).map_err(policy_err)
            }
            None => {
                for i in 0..self.policies.len() {
                    let s = self.settings_of(i);
                    self.policies[i].reset(&s).map_err(policy_err)?;
                }
                Ok(())
            }
        }
    }

    /// Actions (float32, one per row) for a batch of observations (n x OBS_DIM float32).
    /// Row `i` is reset first if `episode_start[i]`.
    #[pyo3(signature = (obs, episode_start = None))]
    fn predict_batch<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        episode_start: Option<PyReadonlyArray1<'py, bool>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let view = obs.as_array();
        let (n, d) = view.dim();
        if d != OBS_DIM {
            return Err(PyValueError::new_err(format!(
                "observations must have {OBS_DIM} columns, got {d}"
            )));
        }
        self.ensure(n)?;
        let starts: Option<Vec<bool>> = episode_start.map(|a| a.as_array().to_vec());
        if let Some(s) = &starts
            && s.len() != n
        {
            return Err(PyValueError::new_err(format!(
                "episode_start must have {n} entries, got {}",
                s.len()
            )));
        }
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            if starts.as_ref().is_some_and(|s| s[i]) {
                let s = self.settings_of(i);
                self.policies[i].reset(&s).map_err(policy_err)?;
            }
            let mut row = [0.0f32; OBS_DIM];
            for (j, v) in row.iter_mut().enumerate() {
                *v = view[(i, j)];
            }
            out.push(self.policies[i].act(&row).map_err(policy_err)?);
        }
        Ok(PyArray1::from_vec(py, out))
    }
}

/// Adds the baselines' classes to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<BaselinePolicy>()
}
