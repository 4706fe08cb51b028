//! The scene a rendered frame shows, read off a running env: geometry against the vehicle and
//! road files, the strip chart's history, and that recording it leaves the trajectory alone.

use ridegym_core::env::{Env, EpisodeSettings, HISTORY_WINDOW_S};
use ridegym_core::road::Side;
use ridegym_render::Scene;
use serde_json::{Value, json};

fn settings(overrides: Value) -> EpisodeSettings {
    let Value::Object(m) = overrides else {
        panic!("a map")
    };
    EpisodeSettings::from_map(&m).expect("allowed settings")
}

#[test]
fn scene_geometry_matches_the_vehicle_and_the_road() {
    let mut env = Env::new(settings(json!({"n_bumps": 2})), 3).expect("env");
    let cfg = env.simulation().vehicle().config().clone();
    let r = cfg.tyre.radius_m;
    // Static tyre deflection: the heaviest corner's load over the radial stiffness.
    let deflection =
        0.6 * cfg.mass.total_kg * cfg.gravity_m_per_s2 / 2.0 / cfg.tyre.radial_stiffness_n_per_m;
    let mut scene = Scene::default();
    let mut peak_seen: f64 = 0.0;
    for _ in 0..40 {
        env.scene(&mut scene);
        // Two near (right) and two far wheels; the near ones' x differ by the wheelbase (the
        // front suspension moves the wheel along x by well under a centimetre).
        assert_eq!(scene.wheels.len(), 4);
        let near: Vec<_> = scene.wheels.iter().filter(|w| w.near).collect();
        assert_eq!(near.len(), 2);
        assert!(
            (near[0].x_m - near[1].x_m - cfg.wheelbase_m()).abs() < 0.01,
            "{near:?}"
        );
        for w in &scene.wheels {
            assert_eq!(w.radius_m, r);
        }
        // Rolling on flat road before the bumps: each wheel centre is one loaded radius up
        // (to within its deflection, plus 2 mm of the rigid-disc contact's dynamics).
        if env.simulation().outputs().front_axle_x < env.road_layout().bump_starts_m[0] - 1.0 {
            for w in &scene.wheels {
                assert!(
                    w.z_m <= r + 1e-3 && w.z_m >= r - deflection - 2e-3,
                    "wheel centre z {} for radius {r}, deflection {deflection}",
                    w.z_m
                );
            }
        }
        // The view spans 10 m around the CG, sampled evenly, the near track from the right.
        assert!((scene.road_x_m[0] - (scene.chassis.cg_x_m - 4.0)).abs() < 1e-9);
        let span = scene.road_x_m.last().unwrap() - scene.road_x_m[0];
        assert!((span - 10.0).abs() < 1e-9, "{span}");
        let road = env.simulation().road();
        let k = scene.road_x_m.len() / 2;
        assert_eq!(
            scene.road_z_m[k],
            road.height_on(Side::Right, scene.road_x_m[k])
        );
        if !scene.obstacles.is_empty() {
            peak_seen = peak_seen.max(scene.road_z_m.iter().cloned().fold(0.0, f64::max));
        }
        assert_eq!(scene.chassis.pitch_rad, env.simulation().outputs().pitch);
        env.step(0.0).expect("step");
    }
    // The arc's crest falls between samples 1.5 cm apart: on a 0.9 m chord of height h the
    // profile drops by less than 1 % of h within 7.5 mm of the top.
    let h = env.draw().bump_height_m;
    assert!(
        peak_seen <= h && peak_seen > 0.99 * h,
        "{peak_seen} for a bump of {h}"
    );
}

#[test]
fn history_holds_one_sample_per_physics_step_up_to_its_window() {
    let mut env = Env::new(settings(json!({})), 0).expect("env");
    let mut scene = Scene::default();
    env.scene(&mut scene);
    assert!(
        scene.speed_history_m_per_s.is_empty(),
        "no history until asked"
    );
    assert_eq!(scene.history_window_s, HISTORY_WINDOW_S);
    env.record_scene_history(Some(0.5)).expect("window");
    env.step(0.2).expect("step");
    env.scene(&mut scene);
    // The state it started from plus 100 physics steps of 1 ms.
    assert_eq!(scene.speed_history_m_per_s.len(), 101);
    assert_eq!(scene.accel_z_history_m_per_s2.len(), 101);
    let o = *env.simulation().outputs();
    assert_eq!(*scene.speed_history_m_per_s.last().unwrap(), o.speed);
    assert_eq!(
        *scene.accel_z_history_m_per_s2.last().unwrap(),
        o.cg_accel_z
    );
    for _ in 0..9 {
        env.step(0.2).expect("step");
    }
    env.scene(&mut scene);
    assert_eq!(scene.speed_history_m_per_s.len(), 500);
    assert_eq!(scene.history_dt_s, 1e-3);
    // A reset starts an empty history from the new episode's first state.
    env.reset(None, None).expect("reset");
    env.scene(&mut scene);
    assert_eq!(scene.speed_history_m_per_s.len(), 1);
}

#[test]
fn recording_the_scene_leaves_the_trajectory_bit_identical() {
    for version in ["v0", "v1"] {
        let s = settings(json!({"env_version": version, "n_bumps": 2}));
        let mut plain = Env::new(s.clone(), 11).expect("env");
        let mut watched = Env::new(s, 11).expect("env");
        watched.record_scene_history(Some(5.0)).expect("window");
        let mut scene = Scene::default();
        for k in 0..400u32 {
            let a = ((k as f32) * 0.37).sin();
            let rp = plain.step(a).expect("step");
            let rw = watched.step(a).expect("step");
            watched.scene(&mut scene);
            assert_eq!(rp, rw);
            let bits = |e: &Env| {
                e.observation()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&plain), bits(&watched), "{version} step {k}");
            if rp.terminated || rp.truncated {
                assert_eq!(plain.summary(), watched.summary());
                break;
            }
        }
    }
}

#[test]
fn a_history_window_out_of_range_is_refused_naming_render_history_s() {
    let mut env = Env::new(settings(json!({})), 0).expect("env");
    for bad in [0.0, -1.0, f64::NAN, 61.0] {
        let e = env.record_scene_history(Some(bad)).unwrap_err().to_string();
        assert!(
            e.contains("render_history_s") && e.contains("[0.1, 60]"),
            "{e}"
        );
    }
    env.record_scene_history(None).expect("off");
}
