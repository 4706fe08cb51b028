//! Regression tests of issue 12's env-facing bugs: observations outside their space, refusals
//! that named an internal field or none, vector vehicle fields that could not be set, and the
//! shared settings merge and summary-to-info mapping.

use ridegym_core::CoreError;
use ridegym_core::env::{
    Env, EpisodeSettings, InfoValue, OBS_DIM, OBSERVATION_FIELDS, observation_bounds,
};
use serde_json::{Map, Value, json};

fn map(v: Value) -> Map<String, Value> {
    match v {
        Value::Object(m) => m,
        other => panic!("not a map: {other}"),
    }
}

/// Runs an episode with the constant `action`, asserting after every step that the observation
/// lies inside the space every sub-env shares (the bounds of the default settings); returns
/// the smallest speed observed and the largest |obs| per field.
fn run_inside_bounds(overrides: Value, action: f32) -> f32 {
    let settings = EpisodeSettings::default()
        .with_overrides(&map(overrides))
        .expect("allowed settings");
    let (lo, hi) = observation_bounds(&EpisodeSettings::default());
    assert!(lo.iter().chain(&hi).all(|b| b.is_finite()), "finite bounds");
    let mut env = Env::new(settings, 3).expect("env");
    let mut min_speed = f32::INFINITY;
    loop {
        let o = *env.observation();
        for i in 0..OBS_DIM {
            assert!(
                o[i] >= lo[i] && o[i] <= hi[i],
                "{} = {} outside [{}, {}]",
                OBSERVATION_FIELDS[i],
                o[i],
                lo[i],
                hi[i]
            );
        }
        min_speed = min_speed.min(o[0]);
        let r = env.step(action).expect("step");
        if r.terminated || r.truncated {
            return min_speed;
        }
    }
}

#[test]
fn last_accel_cmd_stays_inside_the_space_with_a_drive_limit_of_10() {
    // Was 3.19 against a bound of 2.0 (the bound came from sub-env 0's limit).
    run_inside_bounds(
        json!({"a_drive_max_m_per_s2": 10.0, "time_limit_s": 5.0}),
        1.0,
    );
}

#[test]
fn bump_distances_stay_inside_the_space_with_a_1000_m_horizon() {
    // Were above 50 (the default horizon) with a 1000 m horizon and 100 m spacing.
    run_inside_bounds(
        json!({"preview_horizon_m": 1000.0, "bump_spacing_m": 100.0, "time_limit_s": 3.0}),
        0.0,
    );
}

#[test]
fn speed_is_never_negative_from_1_kmh_or_braking_fully_from_5_kmh() {
    // Were -0.0012 m/s and -0.069 m/s.
    let crawl = run_inside_bounds(json!({"initial_speed_kmh": 1.0, "time_limit_s": 10.0}), 0.0);
    let stop = run_inside_bounds(
        json!({"initial_speed_kmh": 5.0, "time_limit_s": 10.0}),
        -1.0,
    );
    assert!(crawl >= 0.0 && stop >= 0.0);
    // Full braking from 5 km/h does come to rest (the clip is hit, not avoided).
    assert_eq!(stop, 0.0);
}

#[test]
fn observation_bounds_do_not_depend_on_the_settings() {
    let base = observation_bounds(&EpisodeSettings::default());
    for v in [
        json!({"a_drive_max_m_per_s2": 10.0, "a_brake_max_m_per_s2": 0.1}),
        json!({"preview_horizon_m": 1.0}),
        json!({"preview_horizon_m": 1000.0}),
    ] {
        let s = EpisodeSettings::default()
            .with_overrides(&map(v))
            .expect("ok");
        assert_eq!(observation_bounds(&s), base);
    }
}

/// The key named by a refusal.
fn field(e: &CoreError) -> &str {
    match e {
        CoreError::InvalidValue { field, .. } => field,
        other => panic!("expected InvalidValue, got {other:?}"),
    }
}

#[test]
fn narrow_bump_refusal_names_the_users_keys_not_series_height() {
    // Was refused naming the road's internal `series.height_m`.
    let e = EpisodeSettings::default()
        .with_overrides(&map(json!({"bump_width_m": 0.1})))
        .expect_err("0.06 m is more than half of 0.1 m");
    let text = e.to_string();
    assert_eq!(field(&e), "bump_height_m", "{text}");
    assert!(
        text.contains("bump_width_m") && !text.contains("series"),
        "{text}"
    );
    let e = EpisodeSettings::default()
        .with_overrides(&map(
            json!({"bump_width_m": 0.3, "bump_height_range_m": [0.01, 0.2]}),
        ))
        .expect_err("range reaches beyond half the width");
    assert_eq!(field(&e), "bump_height_range_m", "{e}");
    // Just below the rule is allowed.
    EpisodeSettings::default()
        .with_overrides(&map(json!({"bump_width_m": 0.1, "bump_height_m": 0.049})))
        .expect("0.049 < 0.05");
}

#[test]
fn mistyped_settings_name_the_key_the_value_and_the_allowed_range() {
    // A string k_f was "invalid type: string ..., expected f64 at line 1 column 14".
    for (v, key, value, allowed) in [
        (json!({"k_f": "4901"}), "k_f", "\"4901\"", "[1000, 20000]"),
        (
            json!({"n_bumps": 2.5}),
            "n_bumps",
            "2.5",
            "integer in [1, 50]",
        ),
        (
            json!({"reward_measure": 3}),
            "reward_measure",
            "3",
            "wk_rms",
        ),
        (
            json!({"bump_spacing_range_m": [1.0]}),
            "bump_spacing_range_m",
            "[1.0]",
            "[0.5, 100]",
        ),
        (json!({"no_such": 1}), "no_such", "1", "k_f"),
        (
            json!({"vehicle": {"chassis.mass_kg": "x"}}),
            "vehicle.chassis.mass_kg",
            "\"x\"",
            "number",
        ),
    ] {
        let e = EpisodeSettings::default()
            .with_overrides(&map(v.clone()))
            .expect_err("bad");
        let CoreError::InvalidValue {
            field,
            value: got,
            allowed: why,
        } = &e
        else {
            panic!("{v}: {e:?}")
        };
        assert_eq!(field, key, "{e}");
        assert_eq!(got, value, "{e}");
        assert!(why.contains(allowed), "{v}: {e}");
    }
}

#[test]
fn vector_vehicle_fields_can_be_overridden() {
    // Was "expected f64": a vector field could not be set at all.
    let s = EpisodeSettings::default()
        .with_overrides(&map(
            json!({"vehicle": {"chassis.inertia_kg_m2": [900.0, 3100.0, 3300.0]}}),
        ))
        .expect("three positive moments");
    let v = s.vehicle_config().expect("vehicle");
    assert_eq!(v.chassis.inertia_kg_m2, [900.0, 3100.0, 3300.0]);
    // It reaches the simulation: a stiffer pitch inertia changes the trajectory.
    let mut a = Env::new(s, 0).expect("env");
    let mut b = Env::new(EpisodeSettings::default(), 0).expect("env");
    for _ in 0..40 {
        a.step(0.0).expect("step");
        b.step(0.0).expect("step");
    }
    assert_ne!(a.observation(), b.observation());
    // The wrong length is refused naming the path and the length it needs.
    let e = EpisodeSettings::default()
        .with_overrides(&map(
            json!({"vehicle": {"chassis.inertia_kg_m2": [1.0, 2.0]}}),
        ))
        .expect_err("two of three");
    assert_eq!(field(&e), "vehicle.chassis.inertia_kg_m2");
    assert!(e.to_string().contains("a list of 3 numbers"), "{e}");
}

#[test]
fn merge_keeps_the_base_and_merges_the_vehicle_map_path_by_path() {
    let base = EpisodeSettings::default()
        .with_overrides(&map(
            json!({"n_bumps": 3, "vehicle": {"mass.total_kg": 2600.0}}),
        ))
        .expect("ok");
    let merged = base
        .with_overrides(&map(
            json!({"c_r": 5000.0, "vehicle": {"chassis.inertia_kg_m2": [900.0, 3000.0, 3200.0]}}),
        ))
        .expect("ok");
    assert_eq!(merged.n_bumps, 3);
    assert_eq!(merged.c_r, Some(5000.0));
    assert_eq!(merged.vehicle.len(), 2, "{:?}", merged.vehicle);
}

#[test]
fn episode_infos_carry_the_drawn_episode_values() {
    // Remote infos lacked bump_height_m, bump_spacing_m and initial_speed_kmh.
    let s = EpisodeSettings::default()
        .with_overrides(&map(json!({"bump_height_range_m": [0.03, 0.05], "initial_speed_kmh": 40.0, "time_limit_s": 2.0})))
        .expect("ok");
    let mut env = Env::new(s, 9).expect("env");
    while !env.is_ended() {
        env.step(0.0).expect("step");
    }
    let summary = env.summary().expect("ended");
    let entries = summary.info_entries();
    let get = |k: &str| entries.iter().find(|(key, _)| *key == k).map(|(_, v)| *v);
    assert_eq!(
        get("bump_height_m"),
        Some(InfoValue::Float(summary.draw.bump_height_m))
    );
    assert!((0.03..=0.05).contains(&summary.draw.bump_height_m));
    assert_eq!(get("initial_speed_kmh"), Some(InfoValue::Float(40.0)));
    assert_eq!(get("bump_spacing_m"), Some(InfoValue::Float(10.0)));
    assert_eq!(get("error"), Some(InfoValue::Flag(false)));
    assert_eq!(get("error_message"), None);
}
