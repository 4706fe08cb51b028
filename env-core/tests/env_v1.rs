//! SpeedBumps-v1 (V1-SPEC.md): the reward telescopes to the comparison's metric, the vehicle
//! cannot be braked to a standstill, observations stay inside their bounds, v0 is untouched.

use ridegym_core::env::{
    Env, EnvVersion, EpisodeSettings, OBS_DIM, OBS_DIM_V1, OBSERVATION_FIELDS_V1, RewardMeasure,
    observation_bounds,
};
use serde_json::{Map, Value, json};

fn v1(overrides: Value) -> EpisodeSettings {
    let Value::Object(mut m) = overrides else {
        panic!("a map")
    };
    m.insert("env_version".into(), json!("v1"));
    EpisodeSettings::from_map(&m).expect("allowed v1 settings")
}

/// Runs an episode with `policy(step)`, checking every observation against the v1 bounds;
/// returns (sum of rewards in f64, env at the end, smallest speed in m/s).
fn run(settings: EpisodeSettings, seed: u64, policy: impl Fn(u64) -> f32) -> (f64, Env, f64) {
    let (lo, hi) = observation_bounds(&settings);
    assert!(lo.iter().chain(&hi).all(|b| b.is_finite()));
    let mut env = Env::new(settings, seed).expect("env");
    assert_eq!(env.obs_dim(), OBS_DIM_V1);
    let (mut ret, mut min_speed) = (0.0, f64::INFINITY);
    for k in 0.. {
        for (i, o) in env.observation().iter().enumerate() {
            assert!(
                *o >= lo[i] && *o <= hi[i],
                "{} = {o} outside [{}, {}]",
                OBSERVATION_FIELDS_V1[i],
                lo[i],
                hi[i]
            );
        }
        let r = env.step(policy(k)).expect("step");
        ret += f64::from(r.reward);
        min_speed = min_speed.min(env.simulation().outputs().speed);
        if r.terminated || r.truncated {
            break;
        }
    }
    (ret, env, min_speed)
}

#[test]
fn v1_defaults_are_the_specs() {
    let s = v1(json!({}));
    assert_eq!(s.env_version, EnvVersion::V1);
    assert_eq!((s.a_brake_max_m_per_s2, s.a_drive_max_m_per_s2), (2.0, 2.0));
    assert_eq!(s.min_speed_kmh, 5.0);
    assert_eq!(s.reward_measure, RewardMeasure::Peak);
    assert_eq!(
        (s.comfort_scale_m_per_s2, s.time_weight_per_s),
        (10.0, 0.14)
    );
    // Symmetric: zero-mean exploration does not brake on average.
    assert_eq!(s.accel_of_action(-0.5), -s.accel_of_action(0.5));
    // v0 keeps its own.
    let v0 = EpisodeSettings::default();
    assert_eq!(v0.env_version, EnvVersion::V0);
    assert_eq!((v0.a_brake_max_m_per_s2, v0.min_speed_kmh), (4.0, 0.0));
}

#[test]
fn peak_reward_sums_to_minus_mean_peak_over_a_ref_minus_time_cost() {
    for (seed, settings) in [
        (0, v1(json!({}))),
        (
            1,
            v1(
                json!({"comfort_scale_m_per_s2": 3.0, "time_weight_per_s": 0.5, "n_bumps": 3,
                       "bump_height_range_m": [0.03, 0.08]}),
            ),
        ),
    ] {
        let (ret, env, _) = run(settings.clone(), seed, |k| ((k as f32) * 0.37).sin());
        let s = env.summary().expect("ended");
        let want = -s.mean_bump_accel_peak_m_per_s2 / settings.comfort_scale_m_per_s2
            - settings.time_weight_per_s * s.episode_time_s;
        // Rewards leave the env as f32 (relative rounding 6e-8 each) over a few hundred steps,
        // and the episode time is a sum of physics steps: 1e-5 of the return is ample and far
        // below any real mismatch (a bump peak of 1 m/s^2 moves it by 0.1 / n_bumps).
        assert!(
            (ret - want).abs() < 1e-5 * want.abs().max(1.0),
            "sum {ret} vs {want}"
        );
        // The f64 return the summary keeps matches to round-off.
        assert!((s.episode_return - want).abs() < 1e-9 * want.abs().max(1.0));
        assert!(s.mean_bump_accel_peak_m_per_s2 > 0.0);
    }
}

#[test]
fn wk_rms_and_vdv_rewards_telescope_to_the_episode_metrics() {
    for measure in ["wk_rms", "vdv"] {
        let settings = v1(json!({"reward_measure": measure, "n_bumps": 2}));
        let (_, env, _) = run(settings.clone(), 2, |_| 0.0);
        let s = env.summary().expect("ended");
        let metric = if measure == "vdv" {
            s.vdv_m_per_s1_75
        } else {
            s.weighted_rms_m_per_s2
        };
        let want = -metric / settings.comfort_scale_m_per_s2
            - settings.time_weight_per_s * s.episode_time_s;
        assert!(
            (s.episode_return - want).abs() < 1e-9 * want.abs().max(1.0),
            "{measure}"
        );
    }
}

#[test]
fn full_braking_cannot_stop_the_v1_vehicle() {
    // v0 brakes to rest and waits out the clock; v1's floor fades the brakes out at 5 km/h.
    let (_, env, min_speed) = run(v1(json!({})), 0, |_| -1.0);
    let s = env.summary().expect("ended");
    // The floor acts on the brakes only: a bump climb still costs kinetic energy. Lifting the
    // whole vehicle over a 0.06 m bump from the 1.39 m/s floor would leave
    // sqrt(1.39^2 - 2 * 9.81 * 0.06) = 0.87 m/s; only part of the mass rises and the cruise
    // torque (set for 25 km/h) pushes, so 0.7 m/s is a safe bound far above a standstill.
    assert!(min_speed > 0.7, "min speed {min_speed} m/s");
    assert!(s.traverse_time_s.is_some(), "it crosses every bump");
    assert!(env.episode_settings().max_control_steps() > s.episode_length);
    // The v0 env under the same command does stop (the bug v1 fixes).
    let mut v0 = Env::new(EpisodeSettings::default(), 0).expect("v0");
    assert_eq!(v0.obs_dim(), OBS_DIM);
    loop {
        let r = v0.step(-1.0).expect("step");
        if r.terminated || r.truncated {
            assert!(r.truncated, "v0 braked fully stops and times out");
            break;
        }
    }
}

#[test]
fn v1_observations_stay_inside_their_bounds_for_extreme_settings() {
    for overrides in [
        json!({"a_drive_max_m_per_s2": 10.0, "time_limit_s": 8.0}),
        json!({"preview_horizon_m": 1000.0, "bump_spacing_m": 100.0, "time_limit_s": 5.0}),
        json!({"preview_horizon_m": 1.0, "bump_height_m": 0.15, "bump_width_m": 0.5}),
        json!({"initial_speed_kmh": 1.0, "min_speed_kmh": 0.0, "time_limit_s": 5.0}),
    ] {
        run(v1(overrides), 5, |k| if k % 20 < 10 { 1.0 } else { -1.0 });
    }
}

#[test]
fn env_version_is_fixed_for_the_life_of_an_env() {
    let mut env = Env::new(v1(json!({})), 0).expect("v1");
    let e = env
        .reset(None, Some(&EpisodeSettings::default()))
        .expect_err("a v0 episode in a v1 env");
    assert!(e.to_string().contains("env_version"), "{e}");
    let e = v1(json!({}))
        .with_overrides(&Map::from_iter([("env_version".into(), json!("v0"))]))
        .expect_err("merge refuses the change");
    assert!(e.to_string().contains("env_version"), "{e}");
    // v0-only and v1-only measures are refused across.
    let bad =
        EpisodeSettings::from_map(&Map::from_iter([("reward_measure".into(), json!("peak"))]));
    assert!(
        bad.expect_err("peak on v0")
            .to_string()
            .contains("reward_measure")
    );
}

/// The first default w_time (0.2 /s) was documented as making the paper's 25 km/h the best
/// cruise; measured, it made 30-40 km/h the best, where speed planning has the least room.
/// The default is now the constant-speed curve's slope at 25 km/h: holding 25 km/h (action 0)
/// must return more than holding 3 km/h slower or faster. The margin is about 0.01 in return
/// (0.1 m/s^2 of mean peak, 0.6 %), above the integrators' 0.5 % accuracy contract.
#[test]
fn default_time_weight_makes_25_kmh_the_best_cruise() {
    let ret_at = |kmh: f64| run(v1(json!({ "initial_speed_kmh": kmh })), 0, |_| 0.0).0;
    let (slow, paper, fast) = (ret_at(22.0), ret_at(25.0), ret_at(28.0));
    assert!(
        paper > slow && paper > fast,
        "returns at 22, 25, 28 km/h: {slow}, {paper}, {fast}"
    );
}
