//! The shipped pretrained policy run in Rust reproduces the episode the Python package recorded
//! when it exported the weights (`ridegym/rl/weights/ppo.meta.json`, `reference_episode`:
//! `gymnasium.make(env_id)`'s default settings, seed 0, deterministic actions).

use ridegym_control::mlp::{MlpPolicy, run_mlp_episode};
use ridegym_core::env::{Env, EpisodeSettings};

const META: &str = include_str!("../../../py-bindings/python/ridegym/rl/weights/ppo.meta.json");

/// The env id's default settings, as `gymnasium.make(env_id)` builds them.
fn settings_of(env_id: &str) -> EpisodeSettings {
    match env_id {
        "ridegym/SpeedBumps-v0" => EpisodeSettings::default(),
        "ridegym/SpeedBumps-v1" => EpisodeSettings::defaults_for(ridegym_core::env::EnvVersion::V1),
        other => panic!("no Rust settings for {other}"),
    }
}

/// Same episode, same mean peak and traverse time. Both forward passes are float64 on the same
/// decimal weights, so the actions agree to summation order (~1e-16) before each is rounded to
/// the f32 the env takes; an f32 rounding can differ in its last bit (6e-8 relative) when the
/// two sums straddle a rounding boundary, and the physics carries such a difference through the
/// episode without chaos (damped suspension, one bump every ~1.5 s), giving peak differences
/// far below 1e-4 relative, the tolerance asked here.
#[test]
fn pretrained_policy_matches_the_python_reference_episode() {
    let meta: serde_json::Value = serde_json::from_str(META).unwrap();
    let env_id = meta["env_id"].as_str().unwrap();
    let reference = &meta["reference_episode"];
    assert_eq!(reference["seed"].as_u64(), Some(0));
    let policy = MlpPolicy::pretrained().unwrap();
    assert_eq!(policy.env_id, env_id);
    let mut env = Env::new(settings_of(env_id), 0).unwrap();
    let summary = run_mlp_episode(&mut env, &policy).unwrap();
    let want_peak = reference["mean_bump_accel_peak_m_per_s2"].as_f64().unwrap();
    let got_peak = summary.mean_bump_accel_peak_m_per_s2;
    assert!(
        (got_peak / want_peak - 1.0).abs() < 1e-4,
        "mean peak {got_peak} vs Python {want_peak}"
    );
    let want_time = reference["traverse_time_s"].as_f64();
    match (summary.traverse_time_s, want_time) {
        (Some(t), Some(w)) => assert!((t / w - 1.0).abs() < 1e-4, "traverse {t} vs {w}"),
        (got, want) => assert_eq!(got, want, "finished in one and not the other"),
    }
    let peaks: Vec<f64> = reference["bump_accel_peaks_m_per_s2"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(peaks.len(), summary.bump_accel_peaks_m_per_s2.len());
    for (g, w) in summary.bump_accel_peaks_m_per_s2.iter().zip(&peaks) {
        assert!((g / w - 1.0).abs() < 1e-4, "peak {g} vs {w}");
    }
}

/// `reproduce --rl`'s row: the learned run at 25 km/h is the reference episode (the protocol's
/// 25 km/h settings are the env's defaults with the initial suspension, which are the paper's
/// vehicle's own values), and the table sets it beside method A with the change against A.
#[test]
fn learned_row_is_the_reference_episode_beside_method_a() {
    use ridegym_control::learned::{learned_markdown, run_learned_all};
    use ridegym_control::protocol::{Method, ProtocolConfig, run_protocol};

    // The reference episode was recorded on the policy's env defaults; the protocol keeps its
    // own physics, so it is given that env's integrator (as `reproduce`, whose default is v1's).
    let mut config = ProtocolConfig {
        speeds_kmh: vec![25.0],
        ..ProtocolConfig::default()
    };
    config.base.integrator = settings_of(
        serde_json::from_str::<serde_json::Value>(META).unwrap()["env_id"]
            .as_str()
            .unwrap(),
    )
    .integrator;
    let result = run_protocol(&config).unwrap();
    let policy = MlpPolicy::pretrained().unwrap();
    let runs = run_learned_all(&result, &policy).unwrap();
    assert_eq!(runs.len(), 1);
    let meta: serde_json::Value = serde_json::from_str(META).unwrap();
    let want = meta["reference_episode"]["mean_bump_accel_peak_m_per_s2"]
        .as_f64()
        .unwrap();
    assert!((runs[0].mean_peak_m_per_s2 / want - 1.0).abs() < 1e-4);
    let a = result.tables[0].run(Method::A).unwrap().mean_peak_m_per_s2;
    let md = learned_markdown(&result, &runs);
    let change = 100.0 * (runs[0].mean_peak_m_per_s2 - a) / a;
    let row = format!(
        "| Mean value | {a:.2} | {:.2} ({change:+.2}%) |",
        runs[0].mean_peak_m_per_s2
    );
    assert!(md.contains(&row), "{md}\nwanted {row}");
}
