//! `ridegym bench` runs headless with a tiny repeat count and writes JSON that parses with
//! every figure present and positive (speed itself is not tested: it is what the command
//! measures, on whatever machine). The study's time is skipped here (`--no-study`: it is the
//! minute-long study of `reproduce`, whose own tests cover it).

use std::process::{Command, Output};

/// `ridegym bench` with one repeat of one control step, quiet, and `extra` arguments.
fn bench(extra: &[&str], file: Option<(&str, &std::path::Path)>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ridegym"));
    c.args(["bench", "--repeats", "1", "--vec-steps", "1", "--quiet"])
        .args(extra);
    if let Some((flag, path)) = file {
        c.arg(flag).arg(path);
    }
    c.output().unwrap()
}

#[test]
fn bench_runs_with_one_repeat_and_its_json_parses() {
    let dir = std::env::temp_dir().join(format!("ridegym-bench-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("bench.json");
    let out = bench(
        &[
            "--num-envs",
            "1,2",
            "--server-seconds",
            "0.2",
            "--no-study",
            "--threads",
            "2",
            "--physics-schedule",
            "obstacle",
        ],
        Some(("--json", &json)),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap())
        .expect("the --json file parses");
    let positive = |x: &serde_json::Value| x.as_f64().is_some_and(|x| x.is_finite() && x > 0.0);
    assert!(positive(&v["derivative_evaluation_us"]), "{v}");
    assert!(positive(&v["run_25kmh_simulated_s"]), "{v}");
    let integrators: Vec<&str> = v["integrators"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            for key in ["step_us", "run_25kmh_wall_s", "run_25kmh_real_time_factor"] {
                assert!(positive(&f[key]), "{key}: {f}");
            }
            f["integrator"].as_str().unwrap()
        })
        .collect();
    assert_eq!(integrators, ["rk4", "heun"]);
    // Heun's run on the obstacle schedule: its figures, and fewer evaluations (counts).
    let o = &v["heun_obstacle_schedule"];
    for key in ["run_25kmh_wall_s", "run_25kmh_real_time_factor"] {
        assert!(positive(&o[key]), "{key}: {o}");
    }
    let (obst, fixed) = (
        o["evaluations"].as_u64().unwrap(),
        o["fixed_schedule_evaluations"].as_u64().unwrap(),
    );
    assert!(0 < obst && obst < fixed, "{o}");
    assert_eq!(v["vec_env_physics_schedule"], "obstacle", "{v}");
    let vec_env = v["vec_env"].as_array().unwrap();
    // Two sizes at 1 and 2 threads.
    assert_eq!(vec_env.len(), 4, "{v}");
    assert!(
        vec_env.iter().all(|f| positive(&f["env_steps_per_s"])),
        "{v}"
    );
    // The server against in-process at both sizes, and the 1-env round trip.
    let server = v["server"].as_array().unwrap();
    assert_eq!(server.len(), 2, "{v}");
    for f in server {
        assert!(positive(&f["in_process_env_steps_per_s"]), "{f}");
        assert!(positive(&f["remote_env_steps_per_s"]), "{f}");
    }
    assert!(positive(&v["server_step_round_trip_us"]), "{v}");
    assert!(v["study"].is_null(), "--no-study: {v}");
    // The Markdown table names every figure; --compare against the file reads it back.
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        stdout.contains("| heun 25 km/h real-time factor |")
            && stdout.contains("| vector env (heun, obstacle schedule) N = 2, 2 thread(s) |"),
        "{stdout}"
    );
    let cmp = bench(
        &[
            "--num-envs",
            "1",
            "--server-seconds",
            "0",
            "--no-study",
            "--threads",
            "1",
        ],
        Some(("--compare", &json)),
    );
    assert!(
        cmp.status.success(),
        "{}",
        String::from_utf8_lossy(&cmp.stderr)
    );
    assert!(
        String::from_utf8(cmp.stdout)
            .unwrap()
            .contains("this / old")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Regression: `--compare` must read the JSON of a run made before the server and study
/// figures existed (their keys absent), showing `-` for what the old run lacks.
#[test]
fn compare_reads_a_bench_json_without_the_server_and_study_keys() {
    let dir = std::env::temp_dir().join(format!("ridegym-bench-old-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let old = dir.join("old.json");
    std::fs::write(
        &old,
        r#"{"unix_time_s": 0, "load_average_1min": null, "cpus": 2, "repeats": 1,
            "run_25kmh_simulated_s": 10.97, "derivative_evaluation_us": 5.0,
            "integrators": [], "vec_env_integrator": "heun", "vec_env": []}"#,
    )
    .unwrap();
    let out = bench(
        &[
            "--num-envs",
            "1",
            "--server-seconds",
            "0.1",
            "--no-study",
            "--threads",
            "1",
        ],
        Some(("--compare", &old)),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let row = stdout
        .lines()
        .find(|l| l.starts_with("| server (v0) N = 1, remote |"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(row.trim_end().ends_with("| - |"), "{row}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A bad `--physics-schedule` gets the setting's refusal (key, value, allowed values), and the
/// obstacle schedule with RK4 the settings' own (before anything is measured).
#[test]
fn bad_physics_schedule_flags_are_refused_by_name() {
    let out = bench(&["--physics-schedule", "multirate"], None);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("physics_schedule")
            && err.contains("multirate")
            && err.contains("\"obstacle\""),
        "{err}"
    );
    let out = bench(
        &[
            "--physics-schedule",
            "obstacle",
            "--integrator",
            "rk4",
            "--num-envs",
            "1",
            "--server-seconds",
            "0",
            "--no-study",
        ],
        None,
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("physics_schedule") && err.contains("integrator = \"heun\""),
        "{err}"
    );
}
