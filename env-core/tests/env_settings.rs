//! Validation of episode settings and actions: the error names the field, the env is unchanged.

use ridegym_core::CoreError;
use ridegym_core::env::{Env, EpisodeSettings};

fn field_of(e: CoreError) -> String {
    match e {
        CoreError::InvalidValue { field, .. } => field,
        other => panic!("expected InvalidValue, got {other:?}"),
    }
}

#[test]
fn each_out_of_range_field_is_named() {
    let d = EpisodeSettings::default;
    let cases: Vec<(&str, EpisodeSettings)> = vec![
        (
            "k_f",
            EpisodeSettings {
                k_f: Some(999.0),
                ..d()
            },
        ),
        (
            "k_f",
            EpisodeSettings {
                k_f: Some(f64::NAN),
                ..d()
            },
        ),
        (
            "c_f",
            EpisodeSettings {
                c_f: Some(-1.0),
                ..d()
            },
        ),
        (
            "c_r",
            EpisodeSettings {
                c_r: Some(50001.0),
                ..d()
            },
        ),
        (
            "initial_speed_kmh",
            EpisodeSettings {
                initial_speed_kmh: 81.0,
                ..d()
            },
        ),
        (
            "initial_speed_range_kmh",
            EpisodeSettings {
                initial_speed_range_kmh: Some([30.0, 20.0]),
                ..d()
            },
        ),
        ("n_bumps", EpisodeSettings { n_bumps: 0, ..d() }),
        (
            "bump_height_m",
            EpisodeSettings {
                bump_height_m: 0.5,
                ..d()
            },
        ),
        (
            "bump_height_range_m",
            EpisodeSettings {
                bump_height_range_m: Some([0.01, 0.9]),
                ..d()
            },
        ),
        (
            "bump_width_m",
            EpisodeSettings {
                bump_width_m: 0.0,
                ..d()
            },
        ),
        (
            "bump_spacing_m",
            EpisodeSettings {
                bump_spacing_m: 0.3,
                ..d()
            },
        ),
        (
            "bump_spacing_range_m",
            EpisodeSettings {
                bump_spacing_range_m: Some([5.0, 1000.0]),
                ..d()
            },
        ),
        (
            "first_bump_x_m",
            EpisodeSettings {
                first_bump_x_m: 1.0,
                ..d()
            },
        ),
        (
            "run_out_m",
            EpisodeSettings {
                run_out_m: -1.0,
                ..d()
            },
        ),
        (
            "physics_step_s",
            EpisodeSettings {
                physics_step_s: 0.1,
                ..d()
            },
        ),
        (
            "control_period_s",
            EpisodeSettings {
                control_period_s: 0.1005,
                ..d()
            },
        ),
        (
            "time_limit_s",
            EpisodeSettings {
                time_limit_s: 0.0,
                ..d()
            },
        ),
        (
            "time_weight",
            EpisodeSettings {
                time_weight: -1.0,
                ..d()
            },
        ),
        (
            "a_brake_max_m_per_s2",
            EpisodeSettings {
                a_brake_max_m_per_s2: 0.0,
                ..d()
            },
        ),
        (
            "a_drive_max_m_per_s2",
            EpisodeSettings {
                a_drive_max_m_per_s2: f64::INFINITY,
                ..d()
            },
        ),
        (
            "preview_horizon_m",
            EpisodeSettings {
                preview_horizon_m: 0.0,
                ..d()
            },
        ),
        (
            "vehicle.no.such.path",
            EpisodeSettings {
                vehicle: [("no.such.path".to_string(), 1.0.into())].into(),
                ..d()
            },
        ),
    ];
    for (field, s) in cases {
        let err = s.validate().expect_err(field);
        assert_eq!(field_of(err.clone()), field, "{err}");
        assert!(Env::new(s, 0).is_err(), "{field}: Env::new must refuse");
    }
    assert!(EpisodeSettings::default().validate().is_ok());
}

#[test]
fn bad_reset_options_and_bad_actions_leave_the_env_unchanged() {
    let mut env = Env::new(EpisodeSettings::default(), 5).expect("valid");
    let mut twin = env.clone();
    for _ in 0..3 {
        env.step(0.5).expect("step");
        twin.step(0.5).expect("step");
    }
    let bad = EpisodeSettings {
        bump_height_m: -1.0,
        ..EpisodeSettings::default()
    };
    assert_eq!(
        field_of(env.reset(None, Some(&bad)).expect_err("bad")),
        "bump_height_m"
    );
    for bad in [f32::NAN, f32::INFINITY] {
        assert!(matches!(
            env.step(bad).expect_err("non-finite action"),
            CoreError::InvalidAction { .. }
        ));
    }
    // The untouched twin is the reference: same observation and same next step, bit for bit.
    assert_eq!(env.observation(), twin.observation());
    for _ in 0..5 {
        assert_eq!(env.step(0.2).expect("step"), twin.step(0.2).expect("step"));
    }
    assert_eq!(env.observation(), twin.observation());
}

#[test]
fn out_of_range_actions_are_clipped() {
    let mut a = Env::new(EpisodeSettings::default(), 0).expect("valid");
    let mut b = a.clone();
    assert_eq!(a.step(7.0).expect("step"), b.step(1.0).expect("step"));
    assert_eq!(a.step(-3.0).expect("step"), b.step(-1.0).expect("step"));
    assert_eq!(a.observation(), b.observation());
    // Observation 9 is the last a_cmd: -a_brake_max at action -1.
    assert_eq!(a.observation()[9], -4.0);
}

#[test]
fn action_mapping_is_the_documented_zero_centred_piecewise_linear_map() {
    let s = EpisodeSettings::default();
    assert_eq!(s.accel_of_action(-1.0), -4.0);
    assert_eq!(s.accel_of_action(1.0), 2.0);
    // 0 holds the cruise torque; each half scales to its own limit.
    assert_eq!(s.accel_of_action(0.0), 0.0);
    assert_eq!(s.accel_of_action(0.5), 1.0);
    assert_eq!(s.accel_of_action(-0.5), -2.0);
    assert!(s.accel_of_action(s.action_of_accel(0.0)).abs() < 1e-6);
}

#[test]
fn road_preview_matches_the_road() {
    let s = EpisodeSettings::default();
    let env = Env::new(s.clone(), 0).expect("valid");
    let o = env.observation();
    let front = env.simulation().outputs().front_axle_x;
    let first_start = env.simulation().road().bumps()[0].start_x();
    assert!((f64::from(o[5]) - (first_start - front)).abs() < 1e-5);
    // The series is regular, so the second start is one spacing further.
    assert!((f64::from(o[6]) - (first_start - front + s.bump_spacing_m)).abs() < 1e-5);
    assert_eq!(o[10], 1.0);
    // Beyond the horizon the distance reads as the horizon.
    let far = Env::new(
        EpisodeSettings {
            first_bump_x_m: 150.0,
            ..s
        },
        0,
    )
    .expect("valid");
    assert_eq!(far.observation()[5], 50.0);
}

#[test]
fn settings_round_trip_through_serde_and_reject_unknown_fields() {
    let s = EpisodeSettings {
        k_f: Some(6000.0),
        n_bumps: 3,
        ..EpisodeSettings::default()
    };
    let text = toml::to_string(&s).expect("serialises");
    let back: EpisodeSettings = toml::from_str(&text).expect("parses");
    assert_eq!(back, s);
    assert!(toml::from_str::<EpisodeSettings>("no_such_setting = 1.0").is_err());
}

#[test]
fn integrator_setting_names_its_key_and_allowed_values() {
    use ridegym_core::env::EnvVersion;
    use ridegym_core::sim::Integrator;
    use serde_json::{Map, Value, json};
    // v0 keeps RK4 (its trajectories bit for bit); v1 defaults to Heun.
    assert_eq!(EpisodeSettings::default().integrator, Integrator::Rk4);
    let v1 = EpisodeSettings::defaults_for(EnvVersion::V1);
    assert_eq!(v1.integrator, Integrator::Heun2);
    let map = |v: Value| -> Map<String, Value> { v.as_object().unwrap().clone() };
    let s = EpisodeSettings::from_map(&map(json!({"integrator": "heun"}))).unwrap();
    assert_eq!(s.integrator, Integrator::Heun2);
    let s = v1
        .with_overrides(&map(json!({"integrator": "rk4"})))
        .unwrap();
    assert_eq!(s.integrator, Integrator::Rk4);
    for bad in [json!("rk45"), json!("RK4"), json!(4), json!(null)] {
        match EpisodeSettings::from_map(&map(json!({ "integrator": bad }))) {
            Err(CoreError::InvalidValue { field, allowed, .. }) => {
                assert_eq!(field, "integrator");
                assert_eq!(allowed, "one of \"rk4\", \"heun\"");
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    // A method that exists in the core but is not a setting is refused by name too.
    let bs3 = EpisodeSettings {
        integrator: Integrator::BogackiShampine3,
        ..EpisodeSettings::default()
    };
    assert_eq!(field_of(bs3.validate().unwrap_err()), "integrator");
}

#[test]
fn heun_reset_refuses_a_step_rk4_accepts_and_the_env_stays_usable() {
    // c_f = 50000 at 2 ms: inside RK4's region (at most 2.24 ms), outside Heun's (1.61 ms).
    let s = EpisodeSettings {
        c_f: Some(50000.0),
        physics_step_s: 2e-3,
        ..EpisodeSettings::default()
    };
    let mut env = Env::new(s.clone(), 3).unwrap();
    let heun = EpisodeSettings {
        integrator: ridegym_core::sim::Integrator::Heun2,
        ..s
    };
    let err = env.reset(None, Some(&heun)).unwrap_err();
    let msg = err.to_string();
    assert_eq!(field_of(err), "physics_step_s");
    assert!(
        msg.contains("c_f = 50000") && msg.contains("integrator = \"heun\""),
        "{msg}"
    );
    assert!(env.step(0.0).is_ok());
    // The reset with the integrator changed rebuilds (the integrator is part of the build key).
    assert!(Env::new(heun, 3).is_err());
}

#[test]
fn integrator_setting_reaches_the_simulation() {
    // The same episode under each setting against a Simulation stepped directly with that
    // method: equal bit for bit, and the two methods differ.
    use ridegym_core::road::Road;
    use ridegym_core::sim::{Integrator, SimSettings, Simulation};
    let mut last = Vec::new();
    for integrator in [Integrator::Rk4, Integrator::Heun2] {
        let s = EpisodeSettings {
            integrator,
            control_period_s: 1e-3,
            ..EpisodeSettings::default()
        };
        let mut env = Env::new(s, 0).unwrap();
        let mut sim = Simulation::new(
            &ridegym_core::vehicle::VehicleConfig::paper_default(),
            &Road::from_toml_str(
                "[series]\ncount = 5\nheight_m = 0.06\nwidth_m = 0.4\nspacing_m = 10.0\nfirst_bump_x_m = 10.2\n",
            )
            .unwrap(),
            &SimSettings {
                integrator,
                ..SimSettings::default()
            },
        )
        .unwrap();
        let mut speeds = Vec::new();
        for _ in 0..300 {
            env.step(0.0).unwrap();
            sim.step(0.0).unwrap();
            speeds.push(env.step_info()[3]);
            assert_eq!(env.step_info()[3].to_bits(), sim.outputs().speed.to_bits());
        }
        assert_ne!(speeds, last);
        last = speeds;
    }
}
