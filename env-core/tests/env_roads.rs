//! Roads as settings: `road = "iso8608:C"` with `road_seed` and `road_length_m`, a list of
//! `obstacles`, a `road_toml` file; typed refusals naming the user's key.

use ridegym_core::CoreError;
use ridegym_core::env::{Env, EpisodeSettings};
use ridegym_core::road::Side;
use serde_json::{Map, Value, json};

fn settings(v: Value) -> Result<EpisodeSettings, CoreError> {
    let Value::Object(m) = v else { unreachable!() };
    EpisodeSettings::from_map(&m)
}

fn field_of(r: Result<EpisodeSettings, CoreError>) -> String {
    match r {
        Err(CoreError::InvalidValue { field, .. }) => field,
        other => panic!("expected InvalidValue, got {other:?}"),
    }
}

/// Runs an episode at the cruise command; (observations, terminated, Wk RMS).
fn run(env: &mut Env) -> (Vec<Vec<f32>>, bool, f64) {
    let mut obs = vec![env.observation().to_vec()];
    loop {
        let s = env.step(0.0).expect("step");
        obs.push(env.observation().to_vec());
        if s.terminated || s.truncated {
            let summary = env.summary().expect("summary");
            assert!(summary.error.is_none(), "{:?}", summary.error);
            return (obs, s.terminated, summary.weighted_rms_m_per_s2);
        }
    }
}

#[test]
fn iso_road_setting_is_seeded_and_reproducible() {
    // Short and fast (the test's time): 12 m at 50 km/h after a 3 m run-in.
    let s = settings(
        json!({"road": "iso8608:D", "road_seed": 9, "road_length_m": 12.0,
                            "initial_speed_kmh": 50.0, "first_bump_x_m": 3.0}),
    )
    .unwrap();
    let mut a = Env::new(s.clone(), 0).unwrap();
    let road = a.simulation().road();
    assert_eq!(road.iso8608().map(|r| r.seed), Some(9));
    assert!(road.height_on(Side::Left, 11.0) != road.height_on(Side::Right, 11.0));
    let (obs_a, terminated, wk_a) = run(&mut a);
    assert!(terminated, "reaches the road's end");
    // A class D road at 25 km/h shakes the body: Wk RMS well above the flat road's zero.
    assert!(wk_a > 0.05, "{wk_a}");
    // The same settings and seed give the same episode, bit for bit (another env seed too:
    // the road's seed is fixed).
    let mut b = Env::new(s.clone(), 1).unwrap();
    let (obs_b, _, wk_b) = run(&mut b);
    assert_eq!((obs_a, wk_a), (obs_b, wk_b));
    // Without a seed each episode draws a new road from the env's RNG, reproducibly.
    let unseeded = EpisodeSettings {
        road_seed: None,
        ..s
    };
    let seeds = |env_seed: u64| {
        let mut e = Env::new(unseeded.clone(), env_seed).unwrap();
        let first = e.draw().road_seed;
        e.reset(None, None).unwrap();
        (first, e.draw().road_seed)
    };
    let (s1, s2) = seeds(4);
    assert_ne!(s1, s2);
    assert_eq!(seeds(4), (s1, s2));
}

#[test]
fn obstacles_setting_builds_the_road_from_the_front_axle_start() {
    let s = settings(json!({
        "road": "flat", "initial_speed_kmh": 50.0, "run_out_m": 0.0,
        "obstacles": [
            {"type": "pothole", "centre_x_m": 12.0, "depth_m": 0.04, "length_m": 0.5,
             "tracks": "right"},
            {"type": "hump", "centre_x_m": 6.0, "height_m": 0.075, "ramp_length_m": 0.9,
             "top_length_m": 2.5},
        ],
    }))
    .unwrap();
    let mut env = Env::new(s, 0).unwrap();
    let road = env.simulation().road();
    assert_eq!(road.bumps().len(), 2);
    assert_eq!(road.height_on(Side::Right, 12.0), -0.04);
    assert_eq!(road.height_on(Side::Left, 12.0), 0.0);
    // The front axle starts at x = 0 (the wheel centre; the hump starts at 3.85 m).
    let o = env.simulation().outputs();
    assert!(o.front_axle_x.abs() < 1e-9, "{}", o.front_axle_x);
    // The preview sees the hump first.
    assert!((env.observation()[5] - 3.85).abs() < 1e-5);
    let (_, terminated, _) = run(&mut env);
    assert!(terminated);
}

#[test]
fn road_toml_setting_is_a_whole_road_file() {
    let text = "[iso8608]\nclass = \"B\"\nseed = 2\nlength_m = 30.0\n[[obstacle]]\ntype = \
                \"cushion\"\ncentre_x_m = 10.0\nheight_m = 0.07\nramp_length_m = 0.4\n\
                top_length_m = 1.5\ncentre_y_m = 0.85\nwidth_y_m = 1.0\n";
    let s = settings(json!({"road_toml": text})).unwrap();
    let env = Env::new(s, 0).unwrap();
    let road = env.simulation().road();
    assert!(road.iso8608().is_some());
    assert!(road.height_on(Side::Left, 10.0) - road.height_on(Side::Right, 10.0) > 0.05);
}

#[test]
fn bad_road_settings_name_the_key() {
    assert_eq!(field_of(settings(json!({"road": "iso8608:J"}))), "road");
    assert_eq!(field_of(settings(json!({"road": "ISO8608:C"}))), "road");
    assert_eq!(field_of(settings(json!({"road": 3}))), "road");
    assert_eq!(
        field_of(settings(json!({"road": "iso8608:C", "road_length_m": 5.0}))),
        "road_length_m"
    );
    assert_eq!(field_of(settings(json!({"road_seed": -1}))), "road_seed");
    let pothole = |x: f64, depth: f64| {
        json!({"obstacles": [{"type": "pothole", "centre_x_m": x, "depth_m": depth,
                              "length_m": 0.3}]})
    };
    assert_eq!(
        field_of(settings(pothole(10.0, -0.05))),
        "obstacles[0].depth_m"
    );
    // Before the front axle's start (+ 3 m).
    assert_eq!(field_of(settings(pothole(2.0, 0.05))), "obstacles");
    // Over a bump of the series (the first at 10-10.4 m).
    assert_eq!(field_of(settings(pothole(10.2, 0.05))), "obstacles[0]");
    assert_eq!(
        field_of(settings(
            json!({"obstacles": [{"type": "kerb", "centre_x_m": 5.0}]})
        )),
        "obstacles"
    );
    assert_eq!(
        field_of(settings(json!({"obstacles": "hump"}))),
        "obstacles"
    );
    assert_eq!(
        field_of(settings(
            json!({"road_toml": "[iso8608]\nclass = \"C\"\nseed = 1\nlength_m = 1.0\n"})
        )),
        "road_toml.iso8608.length_m"
    );
    assert!(matches!(
        settings(json!({"road_toml": "[iso8608]\nklass = \"C\"\n"})),
        Err(CoreError::Parse { .. })
    ));
    assert_eq!(
        field_of(settings(
            json!({"road_toml": "end_x_m = 50.0\n", "road": "flat"})
        )),
        "road_toml"
    );
}

#[test]
fn refused_road_reset_leaves_env_usable() {
    let mut env = Env::new(EpisodeSettings::default(), 0).unwrap();
    let mut bad = Map::new();
    bad.insert("road".into(), json!("iso8608:Z"));
    assert!(env.settings().with_overrides(&bad).is_err());
    let bad_settings = EpisodeSettings {
        road: "iso8608:Z".into(),
        ..EpisodeSettings::default()
    };
    assert!(env.reset(None, Some(&bad_settings)).is_err());
    let before = env.observation().to_vec();
    env.step(0.0).unwrap();
    assert_ne!(env.observation(), &before[..]);
    env.reset(Some(0), None).unwrap();
    assert_eq!(env.observation(), &before[..]);
}
