//! # ridegym-py
//!
//! The private native module `ridegym._ridegym` of the Python package `ridegym`: thin pyo3
//! classes over [`ridegym_core::env::Env`] and [`ridegym_core::env::VecEnv`] that write into
//! numpy arrays owned by the Python wrappers, with the GIL released while Rust steps.
//! Settings cross the boundary as JSON text (the Python side calls `json.dumps`, refusing first
//! what JSON cannot carry) and are merged by the core's `EpisodeSettings::with_overrides`, whose
//! refusals name the user's key, value and allowed range.
#![warn(missing_docs)]

mod baselines;
mod batch;
mod env_common;
mod render;
mod robust;
mod semi_active;

use numpy::{PyArray1, PyReadwriteArray1, PyReadwriteArray2, PyReadwriteArray3};
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};
use ridegym_core::env::{
    Env, EnvVersion, EpisodeSettings, EpisodeSummary, InfoValue, OBS_DIM, OBS_DIM_V1,
    OBSERVATION_FIELDS, OBSERVATION_FIELDS_V1, STEP_INFO_FIELDS, VecEnv, observation_bounds,
    observation_fields, setting_refusal,
};
use ridegym_core::{CoreError, ErrorKind};

/// A core error on its way to Python; `From<CoreErrorWrapper> for PyErr` is the one mapping.
#[derive(Debug)]
pub struct CoreErrorWrapper(pub CoreError);

impl From<CoreError> for CoreErrorWrapper {
    fn from(e: CoreError) -> Self {
        CoreErrorWrapper(e)
    }
}

static RIDEGYM_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static INVALID_SETTING_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static INVALID_ACTION_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();
static SIMULATION_ERROR: PyOnceLock<Py<PyType>> = PyOnceLock::new();

/// Creates the exception tree: `RideGymError(Exception)`, `InvalidSettingError(RideGymError,
/// ValueError)`, `InvalidActionError(RideGymError, ValueError)`, `SimulationError(RideGymError)`.
/// Made with `type(...)` because a Rust-defined exception has a single base.
fn make_exceptions(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    let type_ = py.import("builtins")?.getattr("type")?;
    let make = |name: &str, bases: Bound<'_, PyTuple>, doc: &str| -> PyResult<Py<PyType>> {
        let ns = PyDict::new(py);
        ns.set_item("__module__", "ridegym")?;
        ns.set_item("__doc__", doc)?;
        let t = type_.call1((name, bases, ns))?.cast_into::<PyType>()?;
        m.add(name, &t)?;
        Ok(t.unbind())
    };
    let base = make(
        "RideGymError",
        PyTuple::new(py, [py.get_type::<PyException>()])?,
        "Base class of every ridegym error.",
    )?;
    let base_b = base.bind(py).clone();
    let value_error = py.get_type::<PyValueError>();
    let setting = make(
        "InvalidSettingError",
        PyTuple::new(py, [base_b.clone(), value_error.clone()])?,
        "A setting or reset option is unknown or out of its allowed range (the message names it).",
    )?;
    let action = make(
        "InvalidActionError",
        PyTuple::new(py, [base_b.clone(), value_error])?,
        "An action is not finite (or has the wrong shape).",
    )?;
    let sim = make(
        "SimulationError",
        PyTuple::new(py, [base_b])?,
        "The simulation could not be built or went on.",
    )?;
    // A second import of the module (subinterpreters aside) keeps the first types.
    let _ = RIDEGYM_ERROR.set(py, base);
    let _ = INVALID_SETTING_ERROR.set(py, setting);
    let _ = INVALID_ACTION_ERROR.set(py, action);
    let _ = SIMULATION_ERROR.set(py, sim);
    Ok(())
}

impl From<CoreErrorWrapper> for PyErr {
    fn from(e: CoreErrorWrapper) -> PyErr {
        typed_error(e.0.kind(), e.0.to_string())
    }
}

/// The exception of class `kind` with `message`.
pub(crate) fn typed_error(kind: ErrorKind, message: String) -> PyErr {
    // The one mapping: core error kind -> exception class.
    let cell = match kind {
        ErrorKind::InvalidSetting => &INVALID_SETTING_ERROR,
        ErrorKind::InvalidAction => &INVALID_ACTION_ERROR,
        ErrorKind::Usage => &RIDEGYM_ERROR,
        ErrorKind::Simulation => &SIMULATION_ERROR,
    };
    Python::attach(|py| match cell.get(py) {
        Some(t) => PyErr::from_type(t.bind(py).clone(), message),
        // Only before module init, which cannot raise these.
        None => PyValueError::new_err(message),
    })
}

pub(crate) type CoreResult<T> = Result<T, CoreErrorWrapper>;

fn parse_error(what: &str, e: serde_json::Error) -> CoreErrorWrapper {
    CoreErrorWrapper(CoreError::Parse {
        what: what.to_string(),
        message: e.to_string(),
    })
}

/// The JSON object `json` (settings keys to values), refused naming `what` if it is not one.
pub(crate) fn json_map(
    json: &str,
    what: &str,
) -> CoreResult<serde_json::Map<String, serde_json::Value>> {
    match serde_json::from_str(json).map_err(|e| parse_error(what, e))? {
        serde_json::Value::Object(m) => Ok(m),
        other => Err(CoreErrorWrapper(CoreError::invalid(
            what,
            other,
            "a dict of episode settings",
        ))),
    }
}

/// Settings from a JSON object (fields not given take their defaults).
pub(crate) fn settings_from_json(json: &str) -> CoreResult<EpisodeSettings> {
    Ok(EpisodeSettings::from_map(&json_map(json, "settings")?)?)
}

/// `base` with the fields of the JSON object `overrides` replaced (the core's one merge).
fn merge_settings(base: &EpisodeSettings, overrides: &str) -> CoreResult<EpisodeSettings> {
    Ok(base.with_overrides(&json_map(overrides, "options")?)?)
}

fn settings_to_json(s: &EpisodeSettings) -> String {
    // Serialising plain data to a string cannot fail.
    serde_json::to_string(s).unwrap_or_default()
}

fn road_dict<'py>(py: Python<'py>, env: &Env) -> PyResult<Bound<'py, PyDict>> {
    let r = env.road_layout();
    let d = PyDict::new(py);
    d.set_item("bump_starts_m", r.bump_starts_m.to_vec())?;
    d.set_item("bump_height_m", r.bump_height_m)?;
    d.set_item("bump_width_m", r.bump_width_m)?;
    Ok(d)
}

pub(crate) fn slice_err(name: &str) -> PyErr {
    PyValueError::new_err(format!(
        "`{name}` must be a C-contiguous, writeable numpy array"
    ))
}

pub(crate) fn summary_dict<'py>(
    py: Python<'py>,
    s: &EpisodeSummary,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (key, value) in s.info_entries() {
        match value {
            InfoValue::Float(x) => d.set_item(key, x)?,
            InfoValue::Count(n) => d.set_item(key, n)?,
            InfoValue::Flag(b) => d.set_item(key, b)?,
            InfoValue::Text(t) => d.set_item(key, t)?,
            InfoValue::PerBump(xs) => d.set_item(key, PyArray1::from_slice(py, xs))?,
        }
    }
    Ok(d)
}

impl env_common::JsonEnv for Env {
    fn settings_from_json(json: &str) -> CoreResult<EpisodeSettings> {
        settings_from_json(json)
    }
    fn merge(base: &EpisodeSettings, overrides: &str) -> CoreResult<EpisodeSettings> {
        merge_settings(base, overrides)
    }
    fn to_json(s: &EpisodeSettings) -> String {
        settings_to_json(s)
    }
    fn own_settings(&self) -> &EpisodeSettings {
        self.settings()
    }
    fn running_settings(&self) -> &EpisodeSettings {
        self.episode_settings()
    }
    fn replace_settings(&mut self, s: EpisodeSettings) -> Result<(), CoreError> {
        self.set_settings(s)
    }
    fn info_dict<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.summary().map(|s| summary_dict(py, s)).transpose()
    }
}

/// One environment (see `ridegym.SpeedBumpsEnv` for the gymnasium wrapper).
#[pyclass(module = "ridegym._ridegym", name = "Env")]
pub struct PyEnv {
    inner: Env,
    /// The scene of the last `render` (its buffers are reused).
    scene: ridegym_render::Scene,
}

crate::env_common::env_pymethods!(PyEnv {
    /// A new env from JSON settings, seeded with `seed`.
    #[new]
    fn new(settings_json: &str, seed: u64) -> PyResult<Self> {
        let settings = settings_from_json(settings_json)?;
        Ok(PyEnv {
            inner: Env::new(settings, seed).map_err(CoreErrorWrapper)?,
            scene: ridegym_render::Scene::default(),
        })
    }

    /// One control step: writes the observation into `obs_out`, returns
    /// `(reward, terminated, truncated)`.
    fn step(
        &mut self,
        py: Python<'_>,
        action: f32,
        mut obs_out: PyReadwriteArray1<'_, f32>,
    ) -> PyResult<(f32, bool, bool)> {
        env_common::step_one(py, &mut self.inner, &[action], &mut obs_out)
    }

    /// The raw physical state after the last step or reset, `STEP_INFO_FIELDS` in order.
    fn step_info(&self) -> Vec<f64> {
        self.inner.step_info().to_vec()
    }

    /// The running episode's road as a dict: `bump_starts_m` (list), `bump_height_m`,
    /// `bump_width_m`.
    fn road<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        road_dict(py, &self.inner)
    }

    /// Draws the current state into `out` (uint8, C-contiguous, shape (H, W, 3)), the GIL
    /// released.
    fn render(&mut self, py: Python<'_>, mut out: PyReadwriteArray3<'_, u8>) -> PyResult<()> {
        render::render_into(py, &self.inner, &mut self.scene, &mut out)
    }
});

/// N environments stepped in Rust (see `ridegym.SpeedBumpsVectorEnv`).
#[pyclass(module = "ridegym._ridegym", name = "VecEnv")]
pub struct PyVecEnv {
    inner: VecEnv,
    /// The scene of the last `render` (its buffers are reused).
    scene: ridegym_render::Scene,
}

crate::env_common::vec_env_pymethods!(PyVecEnv, PyReadonlyArray1 {
    /// One sub-env per JSON settings string, sub-env `i` seeded `seed + i`; `num_threads` 0
    /// steps on rayon's global pool, else on a local pool of that many threads.
    #[new]
    #[pyo3(signature = (settings_json, seed, num_threads=0))]
    fn new(settings_json: Vec<String>, seed: u64, num_threads: usize) -> PyResult<Self> {
        Ok(PyVecEnv {
            inner: env_common::new_vec(&settings_json, seed, num_threads)?,
            scene: ridegym_render::Scene::default(),
        })
    }

    /// Writes every sub-env's raw physical state (`STEP_INFO_FIELDS`) into `out` (float64,
    /// shape (N, 5)).
    fn step_infos(&self, mut out: PyReadwriteArray2<'_, f64>) -> PyResult<()> {
        let out = out.as_slice_mut().map_err(|_| slice_err("out"))?;
        self.inner.step_infos(out).map_err(CoreErrorWrapper)?;
        Ok(())
    }

    /// Records every sub-env's last `window_s` seconds of speed and CG vertical acceleration
    /// for `render` (None stops); the trajectories are unchanged.
    #[pyo3(signature = (window_s=None))]
    fn record_scene_history(&mut self, window_s: Option<f64>) -> PyResult<()> {
        for i in 0..self.inner.num_envs() {
            if let Some(e) = self.inner.env_mut(i) {
                e.record_scene_history(window_s).map_err(CoreErrorWrapper)?;
            }
        }
        Ok(())
    }

    /// Draws sub-env `index`'s current state into `out` (uint8, C-contiguous, shape
    /// (H, W, 3)), the GIL released.
    fn render(
        &mut self,
        py: Python<'_>,
        index: usize,
        mut out: PyReadwriteArray3<'_, u8>,
    ) -> PyResult<()> {
        let e = env_common::sub_env(&self.inner, index)?;
        render::render_into(py, e, &mut self.scene, &mut out)
    }

    /// Sub-env `index`'s running road (as `Env.road`).
    fn road<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        road_dict(py, env_common::sub_env(&self.inner, index)?)
    }
});

/// The default settings of `env_version` ("v0" or "v1"; v0 if None) as JSON.
#[pyfunction]
#[pyo3(signature = (env_version=None))]
fn default_settings_json(env_version: Option<&str>) -> PyResult<String> {
    let version = match env_version {
        None => EnvVersion::V0,
        Some(v) => serde_json::from_value(serde_json::Value::from(v))
            .map_err(|_| CoreErrorWrapper(setting_refusal("env_version", format!("{v:?}"))))?,
    };
    Ok(settings_to_json(&EpisodeSettings::defaults_for(version)))
}

/// The observation field names of JSON settings' version.
#[pyfunction]
fn observation_fields_of(settings_json: &str) -> PyResult<Vec<&'static str>> {
    let s = settings_from_json(settings_json)?;
    Ok(observation_fields(s.env_version).to_vec())
}

/// Validates JSON settings (fields not given take their defaults) and returns them complete.
#[pyfunction]
fn resolve_settings_json(settings_json: &str) -> PyResult<String> {
    Ok(settings_to_json(&settings_from_json(settings_json)?))
}

/// The refusal message of the value `value_text` (as the user wrote it) for the settings key
/// `key`: names the key, the value and what the key accepts. For values Python cannot send as
/// JSON (NaN, inf, bytes, sets).
#[pyfunction]
fn setting_refusal_message(key: &str, value_text: &str) -> String {
    setting_refusal(key, value_text).to_string()
}

/// `(low, high)` of the observation space for JSON settings, as lists of OBS_DIM floats.
#[pyfunction]
fn observation_bounds_of(settings_json: &str) -> PyResult<(Vec<f32>, Vec<f32>)> {
    let s = settings_from_json(settings_json)?;
    let (lo, hi) = observation_bounds(&s);
    Ok((lo, hi))
}

/// Env steps per second of a pure-Rust loop: a VecEnv of `num_envs` sub-envs on `threads`
/// threads (0: the global pool) stepped `steps` times with a constant action (the GIL is
/// released). The denominator of the Python binding's overhead ratio.
#[pyfunction]
#[pyo3(signature = (num_envs, steps, threads, settings_json=None, action=0.3, seed=0))]
fn bench_rust_loop(
    py: Python<'_>,
    num_envs: usize,
    steps: usize,
    threads: usize,
    settings_json: Option<&str>,
    action: f32,
    seed: u64,
) -> PyResult<f64> {
    let settings = match settings_json {
        Some(j) => settings_from_json(j)?,
        None => EpisodeSettings::default(),
    };
    let elapsed = py
        .detach(|| {
            ridegym_core::bench::vec_env_loop_s(&settings, num_envs, steps, threads, action, seed)
        })
        .map_err(CoreErrorWrapper)?;
    Ok((num_envs * steps) as f64 / elapsed.max(1e-12))
}

/// The native module.
#[pymodule]
fn _ridegym(m: &Bound<'_, PyModule>) -> PyResult<()> {
    make_exceptions(m)?;
    m.add_class::<PyEnv>()?;
    m.add_class::<PyVecEnv>()?;
    baselines::register(m)?;
    batch::register(m)?;
    robust::register(m)?;
    semi_active::register(m)?;
    m.add_function(wrap_pyfunction!(default_settings_json, m)?)?;
    m.add_function(wrap_pyfunction!(resolve_settings_json, m)?)?;
    m.add_function(wrap_pyfunction!(observation_bounds_of, m)?)?;
    m.add_function(wrap_pyfunction!(setting_refusal_message, m)?)?;
    m.add_function(wrap_pyfunction!(observation_fields_of, m)?)?;
    m.add("OBSERVATION_FIELDS_V1", OBSERVATION_FIELDS_V1.to_vec())?;
    m.add("OBS_DIM_V1", OBS_DIM_V1)?;
    m.add("STEP_INFO_FIELDS", STEP_INFO_FIELDS.to_vec())?;
    m.add_function(wrap_pyfunction!(bench_rust_loop, m)?)?;
    m.add("OBSERVATION_FIELDS", OBSERVATION_FIELDS.to_vec())?;
    m.add("OBS_DIM", OBS_DIM)?;
    m.add(
        "RENDER_WIDTH_RANGE",
        (
            *ridegym_render::FRAME_WIDTH_RANGE.start(),
            *ridegym_render::FRAME_WIDTH_RANGE.end(),
        ),
    )?;
    m.add(
        "RENDER_HEIGHT_RANGE",
        (
            *ridegym_render::FRAME_HEIGHT_RANGE.start(),
            *ridegym_render::FRAME_HEIGHT_RANGE.end(),
        ),
    )?;
    m.add(
        "RENDER_SIZE",
        (
            ridegym_render::DEFAULT_HEIGHT,
            ridegym_render::DEFAULT_WIDTH,
        ),
    )?;
    m.add("RENDER_HISTORY_S", ridegym_core::env::HISTORY_WINDOW_S)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
