//! `ridegym.robust`: the robust suspension study (`ridegym_study::robust`, the one
//! `ridegym optimize --robust FILE.toml` runs) from Python. Its two waves of simulations run
//! here on a rayon pool with the GIL released, or are handed to a Python callable (the Ray
//! tasks of `ridegym.robust.run`), each task of which runs `robust_simulate_wave_json`: the
//! same Rust function on the same inputs, so the result is the CLI's bit for bit.

use std::path::PathBuf;

use pyo3::prelude::*;
use ridegym_core::ErrorKind;
use ridegym_study::robust::{RobustSimulation, RobustStudy, Wave, run_robust, run_robust_with};
use ridegym_study::robust_file::study_of_text;
use ridegym_study::{StudyError, TrueResponse, write_robust_report};

use crate::typed_error;

/// The exception class of a study error: bad options are `InvalidSettingError`, a failed run
/// `SimulationError`, the rest `RideGymError`.
fn study_error(e: &StudyError) -> PyErr {
    let kind = match e {
        StudyError::InvalidOption { .. } | StudyError::TooFewSamples { .. } => {
            ErrorKind::InvalidSetting
        }
        StudyError::Simulation { .. } => ErrorKind::Simulation,
        _ => ErrorKind::Usage,
    };
    typed_error(kind, e.to_string())
}

fn parse_study(study_toml: &str, threads: Option<usize>) -> PyResult<RobustStudy> {
    study_of_text(study_toml, threads).map_err(|e| typed_error(ErrorKind::InvalidSetting, e))
}

/// Checks a robust-study file (TOML text) before anything runs; returns what its simulations
/// share, as JSON (for `robust_simulate_wave_json`), and the number of simulations it runs.
/// A bad key raises `InvalidSettingError` naming it, its value and the allowed range.
#[pyfunction]
fn robust_check(study_toml: &str) -> PyResult<(String, usize)> {
    let study = parse_study(study_toml, None)?;
    let simulation = serde_json::to_string(&study.simulation())
        .map_err(|e| typed_error(ErrorKind::Usage, e.to_string()))?;
    Ok((simulation, study.simulation_count()))
}

/// Runs the robust study of `study_toml` and returns its result as JSON (that of
/// `ridegym optimize --robust FILE --json`). `evaluate`: None runs the simulations here on
/// `threads` threads (None: one per core) with the GIL released; else it is called with each
/// wave as JSON (`{"scenarios": [...], "tasks": [[[k_f, c_f, c_r], scenario index], ...]}`) and
/// returns a JSON list with one `{"Ok": response}` or `{"Err": message}` per task, in order.
/// `out`: also write the report folder (study.md, CSVs, the Pareto plot) there.
#[pyfunction]
#[pyo3(signature = (study_toml, threads=None, evaluate=None, out=None))]
fn robust_run_json(
    py: Python<'_>,
    study_toml: &str,
    threads: Option<usize>,
    evaluate: Option<Py<PyAny>>,
    out: Option<PathBuf>,
) -> PyResult<String> {
    let study = parse_study(study_toml, threads)?;
    let result = match evaluate {
        None => py
            .detach(|| run_robust(&study, &|_, _| {}))
            .map_err(|e| study_error(&e))?,
        Some(f) => {
            // The callable's own exception, kept to be raised as it is.
            let mut raised: Option<PyErr> = None;
            let call = |wave: &Wave| -> PyResult<Vec<TrueResponse>> {
                let text = serde_json::to_string(wave)
                    .map_err(|e| typed_error(ErrorKind::Usage, e.to_string()))?;
                let reply: String = f.call1(py, (text,))?.extract(py)?;
                let slots: Vec<Result<TrueResponse, String>> = serde_json::from_str(&reply)
                    .map_err(|e| {
                        typed_error(ErrorKind::Usage, format!("robust evaluate's reply: {e}"))
                    })?;
                slots
                    .into_iter()
                    .enumerate()
                    .map(|(k, r)| {
                        r.map_err(|m| typed_error(ErrorKind::Simulation, format!("task {k}: {m}")))
                    })
                    .collect()
            };
            let r = run_robust_with(&study, &mut |wave| {
                call(wave).map_err(|e| {
                    let message = e.to_string();
                    raised = Some(e);
                    StudyError::ThreadPool(message)
                })
            });
            match (r, raised) {
                (Ok(r), _) => r,
                (Err(_), Some(e)) => return Err(e),
                (Err(e), None) => return Err(study_error(&e)),
            }
        }
    };
    if let Some(dir) = out {
        write_robust_report(&dir, &result, study.surrogate_terms).map_err(|e| study_error(&e))?;
    }
    serde_json::to_string(&result).map_err(|e| typed_error(ErrorKind::Usage, e.to_string()))
}

/// Simulates a wave (or a chunk of one: JSON as `robust_run_json` hands it to `evaluate`) of
/// the study whose shared part is `simulation_json` (from `robust_check`), on `threads` threads
/// (0: one per core) with the GIL released; returns one `{"Ok": response}` or
/// `{"Err": message}` per task, in order, as JSON. What a Ray task of `ridegym.robust.run` runs.
#[pyfunction]
fn robust_simulate_wave_json(
    py: Python<'_>,
    simulation_json: &str,
    wave_json: &str,
    threads: usize,
) -> PyResult<String> {
    let bad = |what: &str, e: serde_json::Error| {
        typed_error(ErrorKind::InvalidSetting, format!("{what}: {e}"))
    };
    let simulation: RobustSimulation =
        serde_json::from_str(simulation_json).map_err(|e| bad("simulation_json", e))?;
    let wave: Wave = serde_json::from_str(wave_json).map_err(|e| bad("wave_json", e))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| typed_error(ErrorKind::Usage, e.to_string()))?;
    let slots: Vec<Result<TrueResponse, String>> = py.detach(|| {
        pool.install(|| {
            simulation
                .simulate_wave(&wave)
                .into_iter()
                .map(|r| r.map_err(|e| e.to_string()))
                .collect()
        })
    });
    serde_json::to_string(&slots).map_err(|e| typed_error(ErrorKind::Usage, e.to_string()))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(robust_check, m)?)?;
    m.add_function(wrap_pyfunction!(robust_run_json, m)?)?;
    m.add_function(wrap_pyfunction!(robust_simulate_wave_json, m)?)?;
    Ok(())
}
