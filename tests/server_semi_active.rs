//! The server serves `ridegym/SemiActive-v0` as SpeedBumps: its backend's observations and
//! rewards are the in-process vector env's bit for bit, its spaces are the env's, bad settings
//! and NaN actions are refused naming them, and the episode-end infos carry SemiActive's return.

use ridegym::server::backend::{BackendErrorKind, BackendFactory, StepBuffers};
use ridegym::server::protocol::Settings;
use ridegym::server::ridegym_backend::{RideGymFactory, SEMI_ACTIVE_ENV_ID};
use ridegym_core::env::{SemiActiveSettings, SemiActiveVecEnv};
use serde_json::json;

fn settings(v: serde_json::Value) -> Settings {
    match v {
        serde_json::Value::Object(m) => Settings(m),
        other => panic!("{other}"),
    }
}

#[test]
fn served_semi_active_equals_the_in_process_vector_env_bit_for_bit() {
    assert!(
        RideGymFactory
            .env_ids()
            .iter()
            .any(|id| id == SEMI_ACTIVE_ENV_ID)
    );
    let map = json!({"damper_action": "axle", "road_length_m": 12.0});
    let n = 2;
    let mut served = RideGymFactory
        .make(SEMI_ACTIVE_ENV_ID, n, &vec![settings(map.clone()); n])
        .expect("valid settings");
    let local_settings = SemiActiveSettings::from_map(map.as_object().unwrap()).unwrap();
    let mut local = SemiActiveVecEnv::new(vec![local_settings.clone(); n], 0).unwrap();
    let spaces = served.spaces();
    assert_eq!(spaces.obs_low.len(), local_settings.obs_dim());
    assert_eq!(spaces.action_low.len(), 2, "axle: two components");
    let d = local.obs_dim();
    let (mut obs_s, mut obs_l) = (vec![0.0; n * d], vec![0.0; n * d]);
    served.reset(Some(9), None, &mut obs_s).unwrap();
    local.reset(Some(9), None, &mut obs_l).unwrap();
    assert_eq!(obs_s, obs_l);
    let (mut r_s, mut te_s, mut tr_s) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let (mut r_l, mut te_l, mut tr_l) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let mut ended_return = None;
    for k in 0..400 {
        let actions: Vec<f32> = (0..2 * n)
            .map(|i| ((i + k) % 5) as f32 / 2.0 - 1.0)
            .collect();
        let infos = served
            .step(
                &actions,
                StepBuffers {
                    obs: &mut obs_s,
                    reward: &mut r_s,
                    terminated: &mut te_s,
                    truncated: &mut tr_s,
                },
            )
            .unwrap();
        local
            .step(&actions, &mut obs_l, &mut r_l, &mut te_l, &mut tr_l)
            .unwrap();
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&obs_s), bits(&obs_l), "obs, step {k}");
        assert_eq!(bits(&r_s), bits(&r_l), "reward, step {k}");
        assert_eq!((&te_s, &tr_s), (&te_l, &tr_l), "flags, step {k}");
        // The per-step raw state, as SpeedBumps' (sub-env 0's time).
        let t = &infos["time_s"];
        let t0 = f64::from_le_bytes(t.data[..8].try_into().unwrap());
        let want_t = local.env(0).unwrap().speed_bumps().step_info()[0];
        assert_eq!(t0.to_bits(), want_t.to_bits(), "time_s, step {k}");
        if (te_s[0] || tr_s[0]) && ended_return.is_none() {
            let r = &infos["episode_return"];
            let got = f64::from_le_bytes(r.data[..8].try_into().unwrap());
            let want = local.env(0).unwrap().episode_return();
            ended_return = Some((got, want));
        }
    }
    let (got, want) = ended_return.expect("a 12 m road (from 10 m before it) ends within 4 s");
    // SemiActive's own return (minus the Wk mean square times T), not SpeedBumps-v1's.
    assert_eq!(got.to_bits(), want.to_bits());
}

#[test]
fn served_semi_active_refuses_bad_settings_and_nan_actions_naming_them() {
    let e = RideGymFactory
        .make(
            SEMI_ACTIVE_ENV_ID,
            1,
            &[settings(json!({"preview_points": 99}))],
        )
        .err()
        .expect("refused");
    assert_eq!(e.kind, BackendErrorKind::BadSettings);
    assert!(e.message.contains("preview_points"), "{}", e.message);
    let mut served = RideGymFactory
        .make(SEMI_ACTIVE_ENV_ID, 1, &[settings(json!({}))])
        .unwrap();
    let d = served.spaces().obs_low.len();
    let mut obs = vec![0.0; d];
    served.reset(Some(1), None, &mut obs).unwrap();
    let (mut r, mut te, mut tr) = (vec![0.0], vec![false], vec![false]);
    let e = served
        .step(
            &[0.0, f32::NAN, 0.0, 0.0],
            StepBuffers {
                obs: &mut obs,
                reward: &mut r,
                terminated: &mut te,
                truncated: &mut tr,
            },
        )
        .expect_err("refused");
    assert_eq!(e.kind, BackendErrorKind::InvalidArgument);
    assert!(e.message.contains("action[1]"), "{}", e.message);
}
