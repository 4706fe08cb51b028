//! `ridegym/SemiActive-v0` (`ridegym_core::env::semi_active`): spaces, typed refusals that
//! leave the env usable, the reward's definition against the Wk RMS of the summary, the passive
//! special case against SpeedBumps-v1, and the vector env against single envs.

use ridegym_core::env::semi_active::{CommandMap, OBS_BOUND, OBSERVATION_FIELDS};
use ridegym_core::env::{Env, SemiActiveEnv, SemiActiveSettings, SemiActiveVecEnv};
use serde_json::{Map, Value, json};

fn settings(extra: Value) -> SemiActiveSettings {
    let mut m: Map<String, Value> = match extra {
        Value::Object(m) => m,
        _ => Map::new(),
    };
    // Short episodes keep the test quick: 40 m of ISO C at 45 km/h (about 3 s).
    m.entry("road_length_m").or_insert(json!(40.0));
    SemiActiveSettings::from_map(&m).expect("valid settings")
}

fn run(env: &mut SemiActiveEnv, action: &[f32]) -> (f64, u64) {
    let mut sum = 0.0;
    let mut n = 0;
    loop {
        let r = env.step(action).unwrap();
        sum += f64::from(r.reward);
        n += 1;
        for (i, v) in env.observation().iter().enumerate() {
            assert!(v.is_finite() && v.abs() <= OBS_BOUND, "obs[{i}] = {v}");
        }
        if r.terminated || r.truncated {
            return (sum, n);
        }
    }
}

#[test]
fn spaces_follow_the_settings() {
    let s = settings(json!({}));
    assert_eq!(s.action_dim(), 4);
    assert_eq!(s.obs_dim(), OBSERVATION_FIELDS.len());
    let s = settings(json!({"damper_action": "axle", "speed_action": true, "preview_points": 5}));
    assert_eq!(s.action_dim(), 3);
    assert_eq!(s.obs_dim(), OBSERVATION_FIELDS.len() + 10);
    assert_eq!(s.observation_fields().len(), s.obs_dim());
    let env = SemiActiveEnv::new(s, 0).unwrap();
    assert_eq!(env.observation().len(), env.obs_dim());
}

#[test]
fn the_return_is_minus_the_wk_mean_square_times_the_episode_time() {
    // The reward's definition (module docs) with a_ref = 1 m/s^2: the rewards sum to
    // -(Wk RMS)^2 x T, where the summary's Wk RMS comes from the same accumulator as SpeedBumps'.
    // f32 rewards summed over ~300 steps: relative 1e-5 covers their rounding.
    let mut env = SemiActiveEnv::new(settings(json!({})), 3).unwrap();
    let (sum, n) = run(&mut env, &[0.0; 4]);
    let s = env.summary().unwrap();
    let expected = -s.weighted_rms_m_per_s2.powi(2) * s.episode_time_s;
    assert!(n > 100, "{n} steps");
    assert!(s.weighted_rms_m_per_s2 > 0.05, "ISO C shakes the body");
    assert!(
        (sum - expected).abs() < 1e-5 * expected.abs(),
        "{sum} vs {expected}"
    );
    assert!((env.episode_return() - expected).abs() < 1e-9 * expected.abs());
}

#[test]
fn nan_damping_command_is_refused_naming_the_component_and_the_env_stays_usable() {
    let mut env = SemiActiveEnv::new(settings(json!({})), 1).unwrap();
    env.step(&[0.1; 4]).unwrap();
    let before: Vec<f32> = env.observation().to_vec();
    let e = env
        .step(&[0.0, 0.0, f32::NAN, 0.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("action[2]"), "{e}");
    let e = env.step(&[0.0; 3]).unwrap_err().to_string();
    assert!(e.contains("3 components"), "{e}");
    assert_eq!(
        env.observation(),
        &before[..],
        "a refused action changes nothing"
    );
    env.step(&[0.1; 4]).unwrap();
}

#[test]
fn bad_settings_name_their_key() {
    for (key, value) in [
        ("damper_action", json!("wheel")),
        ("preview_points", json!(21)),
        ("preview_spacing_m", json!(0.0)),
        ("speed_action", json!(1)),
        ("damper_command_map", json!("cubic")),
        ("initial_speed_kmh", json!(500.0)),
        (
            "vehicle",
            json!({"front.semi_active_damper.c_max_n_s_per_m": 1.0}),
        ),
    ] {
        let mut m = Map::new();
        m.insert(key.into(), value.clone());
        let e = SemiActiveSettings::from_map(&m).unwrap_err().to_string();
        let named = key.split('.').next().unwrap();
        assert!(
            e.contains(named) || e.contains("semi_active_damper"),
            "{key}: {e}"
        );
    }
}

#[test]
fn c_min_equal_c_max_runs_as_speed_bumps_v1_with_the_same_vehicle() {
    // The passive special case through the whole env: with c_min = c_max = the passive
    // coefficient, any damping action gives SpeedBumps-v1's trajectory bit for bit.
    let vehicle = json!({
        "front.semi_active_damper.c_min_n_s_per_m": 4400.0,
        "front.semi_active_damper.c_max_n_s_per_m": 4400.0,
        "rear.semi_active_damper.c_min_n_s_per_m": 7400.0,
        "rear.semi_active_damper.c_max_n_s_per_m": 7400.0,
    });
    let s = settings(json!({"vehicle": vehicle}));
    let mut sa = SemiActiveEnv::new(s.clone(), 5).unwrap();
    let mut sb = Env::new(s.episode.clone(), 5).unwrap();
    for k in 0..150 {
        let a = [(k % 7) as f32 / 3.5 - 1.0, 0.3, -0.8, 1.0];
        let r1 = sa.step(&a).unwrap();
        let r2 = sb.step(0.0).unwrap();
        assert_eq!(r1.terminated, r2.terminated);
        let (x, y) = (
            sa.speed_bumps().simulation().state(),
            sb.simulation().state(),
        );
        assert!(
            x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()),
            "step {k}"
        );
    }
}

#[test]
fn firm_and_soft_damping_differ_and_seeds_reproduce() {
    let s = settings(json!({"road_seed": 11}));
    let mut a = SemiActiveEnv::new(s.clone(), 0).unwrap();
    let (soft, _) = run(&mut a, &[-1.0; 4]);
    let mut b = SemiActiveEnv::new(s.clone(), 0).unwrap();
    let (firm, _) = run(&mut b, &[1.0; 4]);
    assert!(soft != firm);
    let mut c = SemiActiveEnv::new(s, 0).unwrap();
    let (again, _) = run(&mut c, &[-1.0; 4]);
    assert_eq!(soft.to_bits(), again.to_bits());
}

#[test]
fn vec_env_rows_equal_single_envs_whatever_the_thread_count() {
    let s = settings(json!({"damper_action": "axle"}));
    let n = 3;
    let mut outs = Vec::new();
    for threads in [1, 2] {
        let mut v = SemiActiveVecEnv::new(vec![s.clone(); n], 7).unwrap();
        v.set_num_threads(threads).unwrap();
        let d = v.obs_dim();
        let mut obs = vec![0.0f32; n * d];
        let (mut rew, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
        v.reset(None, None, &mut obs).unwrap();
        let mut all = Vec::new();
        for k in 0..60 {
            let actions: Vec<f32> = (0..n * 2)
                .map(|i| ((i + k) % 5) as f32 / 2.0 - 1.0)
                .collect();
            v.step(&actions, &mut obs, &mut rew, &mut te, &mut tr)
                .unwrap();
            all.extend(obs.iter().map(|x| x.to_bits()));
            all.extend(rew.iter().map(|x| x.to_bits()));
        }
        let bad = [0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0];
        let e = v
            .step(&bad, &mut obs, &mut rew, &mut te, &mut tr)
            .unwrap_err();
        assert!(e.to_string().contains("action[1]") && e.to_string().contains("sub-env 0"));
        outs.push(all);
    }
    assert_eq!(outs[0], outs[1]);
    // Row 1 equals a single env seeded 7 + 1.
    let mut single = SemiActiveEnv::new(s, 8).unwrap();
    let d = single.obs_dim();
    for k in 0..60 {
        let a: Vec<f32> = (2..4).map(|i| ((i + k) % 5) as f32 / 2.0 - 1.0).collect();
        single.step(&a).unwrap();
        let row: Vec<u32> = single.observation().iter().map(|x| x.to_bits()).collect();
        let per_step = 3 * d + 3;
        let start = k * per_step + d;
        assert_eq!(&outs[0][start..start + d], &row[..], "step {k}");
    }
}

/// The log command map against its definition, computed apart: the coefficient the damper
/// model reaches (`SemiActiveDamperConfig::coefficient`, linear in the command) equals
/// c_min (c_max / c_min)^s, s = (a + 1) / 2, and `action` inverts `command`. Bound 1e-12
/// relative: one pow, one log and a few roundings of order 1e-16 each.
#[test]
fn log_command_map_reaches_the_geometric_coefficient_and_inverts() {
    let range = ridegym_core::vehicle::VehicleConfig::paper_default()
        .front
        .semi_active_damper
        .expect("the paper vehicle has semi-active dampers");
    let (lo, hi) = (range.c_min_n_s_per_m, range.c_max_n_s_per_m);
    let ratio = hi / lo;
    for k in 0..=40 {
        let a = -1.0 + 2.0 * f64::from(k) / 40.0;
        let s = (a + 1.0) / 2.0;
        let u = CommandMap::Log.command(a, ratio);
        let c = range.coefficient(u, -0.1);
        let want = lo * ratio.powf(s);
        assert!((c - want).abs() <= 1e-12 * want, "a {a}: {c} vs {want}");
        let back = CommandMap::Log.action(u, ratio);
        assert!((back - a).abs() <= 1e-12, "a {a}: inverse {back}");
        // The linear map is the identity on s.
        assert!((CommandMap::Linear.command(a, ratio) - s).abs() <= 1e-15);
    }
    // The middle of the action range is the geometric mean of the coefficient range.
    let mid = range.coefficient(CommandMap::Log.command(0.0, ratio), -0.1);
    assert!((mid - (lo * hi).sqrt()).abs() <= 1e-9 * mid, "{mid}");
    // A passive damper (ratio 1): both maps agree.
    assert_eq!(
        CommandMap::Log.command(0.3, 1.0),
        CommandMap::Linear.command(0.3, 1.0)
    );
}

/// The env applies the map: under `"log"`, action 0 commands the geometric mean (observed as
/// the normalised command, last observation fields), under `"linear"` one half.
#[test]
fn the_env_commands_through_the_chosen_map() {
    let v = ridegym_core::vehicle::VehicleConfig::paper_default();
    let f = v.front.semi_active_damper.unwrap();
    let r = v.rear.semi_active_damper.unwrap();
    let u_geo = |d: ridegym_core::vehicle::SemiActiveDamperConfig| {
        let c = (d.c_min_n_s_per_m * d.c_max_n_s_per_m).sqrt();
        d.command_of(c)
    };
    for (map, want) in [
        ("linear", [0.5, 0.5, 0.5, 0.5]),
        ("log", [u_geo(f), u_geo(f), u_geo(r), u_geo(r)]),
    ] {
        let mut env = SemiActiveEnv::new(settings(json!({"damper_command_map": map})), 0).unwrap();
        env.reset(Some(0), None).unwrap();
        env.step(&[0.0; 4]).unwrap();
        let obs = env.observation();
        let n = OBSERVATION_FIELDS.len();
        for i in 0..4 {
            let got = f64::from(obs[n - 4 + i]);
            assert!(
                (got - want[i]).abs() < 1e-6,
                "{map} corner {i}: {got} vs {}",
                want[i]
            );
        }
    }
}

#[test]
fn log_command_map_refuses_a_damper_that_opens_to_zero() {
    let m: Map<String, Value> = serde_json::from_value(json!({
        "damper_command_map": "log",
        "vehicle": {"front.semi_active_damper.c_min_n_s_per_m": 0.0},
    }))
    .unwrap();
    let e = SemiActiveSettings::from_map(&m).unwrap_err().to_string();
    assert!(
        e.contains("damper_command_map") && e.contains("c_min_n_s_per_m > 0"),
        "{e}"
    );
}
