//! The server's episode-end infos come from the core's summary-to-info mapping: the same keys
//! as the in-process infos (remote infos lacked `bump_height_m`, `bump_spacing_m` and
//! `initial_speed_kmh`), zeros where the mask is false (they held NaN).

use ridegym::server::backend::{BackendFactory, StepBuffers};
use ridegym::server::protocol::{NdArray, Settings};
use ridegym::server::ridegym_backend::{RideGymFactory, SPEED_BUMPS_ENV_ID};
use serde_json::json;

fn f64s(a: &NdArray) -> Vec<f64> {
    a.data
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect()
}

fn settings(v: serde_json::Value) -> Settings {
    match v {
        serde_json::Value::Object(m) => Settings(m),
        other => panic!("{other}"),
    }
}

#[test]
fn remote_infos_carry_the_drawn_values_and_zeros_where_masked() {
    // Sub-env 0 ends after one control step (a 1 s limit, one 1 s step); sub-env 1 runs on.
    let maps = [
        settings(json!({"time_limit_s": 1.0, "control_period_s": 1.0, "bump_height_m": 0.05})),
        settings(json!({"initial_speed_kmh": 30.0})),
    ];
    let mut env = RideGymFactory
        .make(SPEED_BUMPS_ENV_ID, 2, &maps)
        .expect("valid settings");
    let obs_dim = env.spaces().obs_low.len();
    let mut obs = vec![0.0; 2 * obs_dim];
    env.reset(Some(4), None, &mut obs).expect("reset");
    let (mut r, mut te, mut tr) = (vec![0.0; 2], vec![false; 2], vec![false; 2]);
    let infos = env
        .step(
            &[0.0, 0.0],
            StepBuffers {
                obs: &mut obs,
                reward: &mut r,
                terminated: &mut te,
                truncated: &mut tr,
            },
        )
        .expect("step");
    assert!(tr[0] && !tr[1] && !te[1]);
    for (key, want) in [
        ("bump_height_m", 0.05),
        ("bump_spacing_m", 10.0),
        ("initial_speed_kmh", 25.0),
    ] {
        let values = f64s(infos.get(key).unwrap_or_else(|| panic!("{key} missing")));
        assert_eq!(values, vec![want, 0.0], "{key}");
        let mask = &infos[&format!("_{key}")];
        assert_eq!(mask.data, vec![1, 0], "{key} mask");
    }
    // Per-bump rows: zeros in the row of the sub-env that did not end.
    let peaks = f64s(&infos["bump_accel_peaks_m_per_s2"]);
    assert_eq!(peaks.len(), 2 * 5);
    assert!(peaks[5..].iter().all(|&x| x == 0.0), "{peaks:?}");
}
