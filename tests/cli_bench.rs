//! `ridegym bench` runs headless with a tiny repeat count and writes JSON that parses with
//! every figure present and positive (speed itself is not tested: it is what the command
//! measures, on whatever machine).

use std::process::Command;

#[test]
fn bench_runs_with_one_repeat_and_its_json_parses() {
    let dir = std::env::temp_dir().join(format!("ridegym-bench-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("bench.json");
    let out = Command::new(env!("CARGO_BIN_EXE_ridegym"))
        .args([
            "bench",
            "--repeats",
            "1",
            "--num-envs",
            "1,2",
            "--vec-steps",
            "1",
        ])
        .args(["--threads", "2", "--quiet", "--json"])
        .arg(&json)
        .output()
        .unwrap();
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
    let vec_env = v["vec_env"].as_array().unwrap();
    // Two sizes at 1 and 2 threads.
    assert_eq!(vec_env.len(), 4, "{v}");
    assert!(
        vec_env.iter().all(|f| positive(&f["env_steps_per_s"])),
        "{v}"
    );
    // The Markdown table names every figure; --compare against the file reads it back.
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        stdout.contains("| heun 25 km/h real-time factor |"),
        "{stdout}"
    );
    let cmp = Command::new(env!("CARGO_BIN_EXE_ridegym"))
        .args([
            "bench",
            "--repeats",
            "1",
            "--num-envs",
            "1",
            "--vec-steps",
            "1",
        ])
        .args(["--threads", "1", "--quiet", "--compare"])
        .arg(&json)
        .output()
        .unwrap();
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
