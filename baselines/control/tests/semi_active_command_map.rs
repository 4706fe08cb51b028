//! The classical damping laws compute a normalised command and write it through the settings'
//! `damper_command_map` (its inverse), so a law's episode must not depend on the map: under
//! `"log"` and `"linear"` a law gives the same Wk RMS up to the f32 quantisation of the
//! action, per corner and per axle.
//!
//! Groundhook and hybrid are left out of the episode check: they switch on the sign of the
//! wheel's velocity, and the episode is so sensitive to that switch that a 1e-7 relative change
//! of the hybrid's gain (2000 N s/m) already moves its Wk RMS by about 1 % (measured
//! 2026-12-22 on this road: 0.3821, 0.3775 at +1e-7, 0.3853 at -1e-7, 0.3874 at +1e-6). Their
//! write path is the same function as the others' (`write_action`, unit-tested in the crate).
//! That sensitivity is also the noise floor of their tuned figures.

use ridegym_control::semi_active::{
    DampingPolicy, Passive, Skyhook, SkyhookPolicy, run_damping_episode,
};
use ridegym_control::semi_active_lqr::{ClippedLqr, LqrLimits};
use ridegym_core::env::{SemiActiveEnv, SemiActiveSettings};
use serde_json::{Map, Value, json};

fn settings(map: &str, action: &str) -> SemiActiveSettings {
    let m: Map<String, Value> = serde_json::from_value(json!({
        // 40 m of ISO C at 45 km/h (3.2 s): short, and long enough for every law to act.
        "road_length_m": 40.0,
        "damper_command_map": map,
        "damper_action": action,
    }))
    .unwrap();
    SemiActiveSettings::from_map(&m).expect("valid settings")
}

fn laws(s: &SemiActiveSettings) -> Vec<Box<dyn DampingPolicy>> {
    vec![
        Box::new(Passive::of_coefficients(s, 1513.0, 1500.0).unwrap()),
        Box::new(
            SkyhookPolicy::new(Skyhook::Continuous {
                c_sky: [2000.0, 3000.0],
            })
            .unwrap(),
        ),
        Box::new(SkyhookPolicy::new(Skyhook::OnOff).unwrap()),
        Box::new(ClippedLqr::new(
            LqrLimits::new(1000.0, 0.05, 0.003).unwrap(),
        )),
    ]
}

fn wk_rms(s: &SemiActiveSettings, law: usize) -> (String, f64) {
    let mut env = SemiActiveEnv::new(s.clone(), 7).unwrap();
    let mut p = laws(s).swap_remove(law);
    let e = run_damping_episode(&mut env, p.as_mut(), Some(7)).unwrap();
    assert!(e.summary.error.is_none(), "{:?}", e.summary.error);
    (p.name(), e.summary.weighted_rms_m_per_s2)
}

/// Bound: the action is float32, so a command written through either map and read back
/// differs from the law's by up to ~1e-7 of the coefficient (a few ulps of a, times
/// dc/da / c = ln(c_max / c_min) / 2 ~ 1.3 under the log map, ~3 near c_min under the linear
/// one); the episode's Wk RMS moves by less (measured: at most 9e-9 relative). 1e-6 relative
/// is that quantisation's order, and far below any difference between laws (percent).
#[test]
fn every_classical_law_gives_the_same_episode_under_either_command_map() {
    for action in ["corner", "axle"] {
        let (lin, log) = (settings("linear", action), settings("log", action));
        for law in 0..laws(&lin).len() {
            let (name, a) = wk_rms(&lin, law);
            let (_, b) = wk_rms(&log, law);
            let rel = (a - b).abs() / a;
            assert!(
                rel <= 1e-6,
                "{name} ({action}): linear {a} vs log {b} ({rel:.1e})"
            );
        }
    }
}
