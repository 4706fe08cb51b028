//! `ridegym.simulate` and `ridegym.simulate_batch`: episodes under a built-in policy
//! (`ridegym_control::batch`, the functions `ridegym simulate` calls), the batch on a local
//! rayon pool with the GIL released, its numbers written into numpy arrays allocated before it
//! runs.

use std::collections::HashMap;

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use ridegym_control::batch::{
    BatchItem, EpisodeResult, PolicySpec, SCALAR_FIELDS, check_batch, simulate, simulate_batch,
};
use ridegym_control::policy::PolicyError;
use ridegym_core::ErrorKind;

use crate::{settings_from_json, typed_error};

/// The exception class of a policy or runner error.
fn policy_error_kind(e: &PolicyError) -> ErrorKind {
    match e {
        PolicyError::Core(c) => c.kind(),
        // Bad policy settings, or what they lead to in the design.
        PolicyError::Invalid { .. } | PolicyError::Lqr(_) | PolicyError::Pid(_) => {
            ErrorKind::InvalidSetting
        }
        PolicyError::NotEnded(_) => ErrorKind::Simulation,
    }
}

/// `e` as its typed exception, its message after `prefix` (which item of a batch, if any).
pub(crate) fn policy_error(e: &PolicyError, prefix: &str) -> PyErr {
    typed_error(policy_error_kind(e), format!("{prefix}{e}"))
}

/// One episode of the JSON settings `settings_json` under `policy` (configured by
/// `policy_config_json`), env seed `seed`; returns the summary as JSON (the fields of
/// `ridegym simulate --json`). The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (settings_json, policy, seed, policy_config_json=None))]
fn simulate_json(
    py: Python<'_>,
    settings_json: &str,
    policy: &str,
    seed: u64,
    policy_config_json: Option<&str>,
) -> PyResult<String> {
    let settings = settings_from_json(settings_json)?;
    let spec = PolicySpec::parse(policy, policy_config_json).map_err(|e| policy_error(&e, ""))?;
    let result = py
        .detach(|| simulate(&settings, &spec, seed))
        .map_err(|e| policy_error(&e, ""))?;
    // Serialising plain data to a string cannot fail.
    Ok(serde_json::to_string(&result).unwrap_or_default())
}

/// The batch's items: item `i` has `settings_json[i]`, `policies[i]` (or the only policy) and
/// `seeds[i]`. Every refusal names its item's index; nothing has run when one is raised.
fn batch_items(
    settings_json: &[String],
    policies: &[String],
    seeds: &[u64],
    policy_config_json: Option<&str>,
) -> PyResult<Vec<BatchItem>> {
    let n = settings_json.len();
    if policies.len() != 1 && policies.len() != n {
        return Err(typed_error(
            ErrorKind::InvalidSetting,
            format!(
                "invalid value for `policy`: a list of {} names (allowed: one name, or one per item: {n})",
                policies.len()
            ),
        ));
    }
    if seeds.len() != n {
        return Err(typed_error(
            ErrorKind::InvalidSetting,
            format!(
                "invalid value for `seed`: a list of {} seeds (allowed: one per item: {n})",
                seeds.len()
            ),
        ));
    }
    let mut specs: HashMap<&str, PolicySpec> = HashMap::new();
    let mut items = Vec::with_capacity(n);
    for (i, json) in settings_json.iter().enumerate() {
        let settings = settings_from_json(json)
            .map_err(|e| typed_error(e.0.kind(), format!("settings[{i}]: {}", e.0)))?;
        let name = policies[if policies.len() == 1 { 0 } else { i }].as_str();
        let policy = match specs.get(name) {
            Some(p) => p.clone(),
            None => {
                let p = PolicySpec::parse(name, policy_config_json)
                    .map_err(|e| policy_error(&e, &format!("policy[{i}]: ")))?;
                specs.insert(name, p.clone());
                p
            }
        };
        items.push(BatchItem {
            settings,
            policy,
            seed: seeds[i],
        });
    }
    check_batch(&items).map_err(|(i, e)| policy_error(&e, &format!("settings[{i}]: ")))?;
    Ok(items)
}

/// Checks a batch (as `simulate_batch_arrays` would, item `i`'s refusal naming `settings[i]`)
/// without running it: what `ridegym.ray.sweep` does before any task is sent.
#[pyfunction]
#[pyo3(signature = (settings_json, policies, seeds, policy_config_json=None))]
fn check_batch_json(
    settings_json: Vec<String>,
    policies: Vec<String>,
    seeds: Vec<u64>,
    policy_config_json: Option<&str>,
) -> PyResult<()> {
    batch_items(&settings_json, &policies, &seeds, policy_config_json).map(|_| ())
}

/// Runs a batch (see `batch_items`) on a local pool of `threads` threads (0: one per core)
/// with the GIL released, and returns a dict of arrays, one row per item: `scalars` (float64,
/// N x len(SCALAR_FIELDS)), `bump_accel_peaks_m_per_s2` and `bump_displacement_peaks_m`
/// (float64, N x the largest `n_bumps`, NaN-padded), `n_bumps` (int64), `seed` (uint64),
/// `completed` (bool); and lists `policy` (names) and `errors` (None, or the item's exception:
/// a refusal at its env's build, a simulation that failed). Results do not depend on
/// `threads`.
#[pyfunction]
#[pyo3(signature = (settings_json, policies, seeds, threads, policy_config_json=None))]
fn simulate_batch_arrays<'py>(
    py: Python<'py>,
    settings_json: Vec<String>,
    policies: Vec<String>,
    seeds: Vec<u64>,
    threads: usize,
    policy_config_json: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let items = batch_items(&settings_json, &policies, &seeds, policy_config_json)?;
    let n = items.len();
    let k = SCALAR_FIELDS.len();
    let width = items.iter().map(|i| i.settings.n_bumps).max().unwrap_or(0);
    let scalars = PyArray2::<f64>::zeros(py, [n, k], false);
    let accel = PyArray2::<f64>::zeros(py, [n, width], false);
    let disp = PyArray2::<f64>::zeros(py, [n, width], false);
    let counts = PyArray1::<i64>::zeros(py, n, false);
    let seed_out = PyArray1::<u64>::from_slice(py, &seeds);
    let completed = PyArray1::<bool>::zeros(py, n, false);
    let results = {
        let mut scalars_rw = scalars.readwrite();
        let mut accel_rw = accel.readwrite();
        let mut disp_rw = disp.readwrite();
        let mut counts_rw = counts.readwrite();
        let mut completed_rw = completed.readwrite();
        let slices = (
            scalars_rw.as_slice_mut(),
            accel_rw.as_slice_mut(),
            disp_rw.as_slice_mut(),
            counts_rw.as_slice_mut(),
            completed_rw.as_slice_mut(),
        );
        let (Ok(sc), Ok(ac), Ok(di), Ok(co), Ok(cp)) = slices else {
            // Freshly allocated arrays are contiguous; this is not reached.
            return Err(typed_error(
                ErrorKind::Usage,
                "batch arrays not contiguous".into(),
            ));
        };
        py.detach(|| {
            let results = simulate_batch(&items, threads)?;
            for (i, r) in results.iter().enumerate() {
                let row = i * width..(i + 1) * width;
                ac[row.clone()].fill(f64::NAN);
                di[row].fill(f64::NAN);
                match r {
                    Ok(r) => write_row(r, i, width, sc, ac, di, co, cp),
                    Err(_) => sc[i * k..(i + 1) * k].fill(f64::NAN),
                }
            }
            Ok::<_, PolicyError>(results)
        })
        .map_err(|e| policy_error(&e, ""))?
    };
    let mut names = Vec::with_capacity(n);
    let mut errors: Vec<Option<Py<PyAny>>> = Vec::with_capacity(n);
    for (i, (item, r)) in items.iter().zip(&results).enumerate() {
        names.push(item.policy.name());
        errors.push(match r {
            Err(e) => Some(
                policy_error(e, &format!("item {i}: "))
                    .into_value(py)
                    .into_any(),
            ),
            Ok(EpisodeResult { error: Some(e), .. }) => Some(
                typed_error(ErrorKind::Simulation, format!("item {i}: {e}"))
                    .into_value(py)
                    .into_any(),
            ),
            Ok(_) => None,
        });
    }
    let d = PyDict::new(py);
    d.set_item("scalars", scalars)?;
    d.set_item("bump_accel_peaks_m_per_s2", accel)?;
    d.set_item("bump_displacement_peaks_m", disp)?;
    d.set_item("n_bumps", counts)?;
    d.set_item("seed", seed_out)?;
    d.set_item("completed", completed)?;
    d.set_item("policy", names)?;
    d.set_item("errors", errors)?;
    Ok(d)
}

/// Writes result `r` into row `i` of the batch's arrays.
#[allow(clippy::too_many_arguments)]
fn write_row(
    r: &EpisodeResult,
    i: usize,
    width: usize,
    scalars: &mut [f64],
    accel: &mut [f64],
    disp: &mut [f64],
    counts: &mut [i64],
    completed: &mut [bool],
) {
    let k = SCALAR_FIELDS.len();
    scalars[i * k..(i + 1) * k].copy_from_slice(&r.scalars());
    let m = r.bump_accel_peaks_m_per_s2.len().min(width);
    accel[i * width..i * width + m].copy_from_slice(&r.bump_accel_peaks_m_per_s2[..m]);
    let m = r.bump_displacement_peaks_m.len().min(width);
    disp[i * width..i * width + m].copy_from_slice(&r.bump_displacement_peaks_m[..m]);
    counts[i] = r.bump_accel_peaks_m_per_s2.len() as i64;
    completed[i] = r.completed;
}

/// Adds the batch functions to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate_json, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_batch_arrays, m)?)?;
    m.add_function(wrap_pyfunction!(check_batch_json, m)?)?;
    m.add("SCALAR_FIELDS", SCALAR_FIELDS.to_vec())?;
    Ok(())
}
