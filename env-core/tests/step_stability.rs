//! The physics step against the integrator's stability limit (issue 12, "allowed settings that
//! blow up"; issue 13, Heun's smaller region): settings whose linearised modes leave the
//! method's stability region at the chosen step are refused at reset, naming `physics_step_s`
//! and the largest stable step; the prediction is checked against runs of the simulation
//! itself, bypassing the check, for RK4 and for Heun.

use ridegym_core::CoreError;
use ridegym_core::env::{Env, EpisodeSettings};
use ridegym_core::road::Road;
use ridegym_core::sim::{Integrator, SimSettings, Simulation};
use ridegym_core::stability::{StepLimit, check_physics_step, step_limit};

fn settings(c_f: Option<f64>, c_r: Option<f64>, k_f: Option<f64>, step: f64) -> EpisodeSettings {
    EpisodeSettings {
        c_f,
        c_r,
        k_f,
        physics_step_s: step,
        ..EpisodeSettings::default()
    }
}

/// The paper's road and run at step `h` with the vehicle of `s`, built directly (no check),
/// with RK4.
fn simulation(s: &EpisodeSettings, h: f64) -> Result<Simulation, CoreError> {
    simulation_with(s, h, Integrator::Rk4)
}

/// As [`simulation`], integrated with `integrator`.
fn simulation_with(
    s: &EpisodeSettings,
    h: f64,
    integrator: Integrator,
) -> Result<Simulation, CoreError> {
    let sim_settings = SimSettings {
        physics_step_s: h,
        ..SimSettings::default()
    };
    let mut sim = Simulation::new(&s.vehicle_config()?, &Road::paper_default(), &sim_settings)?;
    sim.set_integrator(integrator);
    Ok(sim)
}

/// The limit of the modes that do not depend on the step: built at the longest allowed step,
/// 10 ms, where the wheel-spin modes (bounded by 1.5 / h; RK4's limit >= 18.6 ms, Heun's
/// 13.3 ms) cannot set it.
fn limit_of(s: &EpisodeSettings, integrator: Integrator) -> StepLimit {
    step_limit(&simulation_with(s, 1e-2, integrator).unwrap()).unwrap()
}

fn refusal(options: &EpisodeSettings) -> String {
    let mut env = Env::new(EpisodeSettings::default(), 7).unwrap();
    let err = env.reset(None, Some(options)).unwrap_err();
    // The refused reset leaves the env usable.
    assert!(env.step(0.0).is_ok());
    match &err {
        CoreError::InvalidValue { field, .. } => assert_eq!(field, "physics_step_s"),
        other => panic!("{other:?}"),
    }
    err.to_string()
}

/// The number after "at most " in a refusal (s).
fn stated_maximum(msg: &str) -> f64 {
    let rest = &msg[msg.find("at most ").expect(msg) + 8..];
    rest.split_whitespace().next().unwrap().parse().expect(msg)
}

#[test]
fn reported_blow_up_settings_are_refused_at_reset_with_the_stable_step() {
    // Issue 12: {c_f: 50000, physics_step_s: 0.005} failed after the first step and
    // {physics_step_s: 0.01, c_f: 20000} at step 4. Both are refused at reset now, naming
    // physics_step_s, the culprit c_f and the largest step that is accepted.
    for (c_f, h) in [(50000.0, 0.005), (20000.0, 0.01)] {
        let msg = refusal(&settings(Some(c_f), None, None, h));
        assert!(
            msg.contains("physics_step_s") && msg.contains(&format!("c_f = {c_f}")),
            "{msg}"
        );
        let max = stated_maximum(&msg);
        assert!(max > 0.0 && max < h, "{msg}");
        // The stated maximum is accepted (the control period 0.1 s is kept a multiple).
        let mut ok = settings(Some(c_f), None, None, max);
        ok.control_period_s = max * (0.1 / max).round();
        let mut env = Env::new(EpisodeSettings::default(), 7).unwrap();
        env.reset(None, Some(&ok)).unwrap();
    }
}

#[test]
fn default_settings_and_the_suspension_box_pass_at_1_ms() {
    let mut cases = vec![settings(None, None, None, 1e-3)];
    for k_f in [1000.0, 20000.0] {
        for c_f in [0.0, 50000.0] {
            for c_r in [0.0, 50000.0] {
                cases.push(settings(Some(c_f), Some(c_r), Some(k_f), 1e-3));
            }
        }
    }
    for s in &cases {
        let sim = simulation(s, 1e-3).unwrap();
        let limit = check_physics_step(&sim).unwrap_or_else(|e| panic!("{s:?}: {e}"));
        assert!(limit.allowed_step_s() >= 1e-3, "{limit:?}");
    }
    // And through the env itself.
    assert!(Env::new(cases[0].clone(), 1).is_ok());
    assert!(Env::new(cases[cases.len() - 1].clone(), 1).is_ok());
}

/// The simulation itself, built directly (no check), over the paper's five bumps at 25 km/h
/// with `integrator`: just inside the accepted step the whole run is finite; 25% beyond the
/// linearised limit the state blows up (the simulation reports a non-finite state).
fn check_limit_against_runs(s: &EpisodeSettings, integrator: Integrator) {
    let label = format!("{integrator:?} c_f {:?} c_r {:?}", s.c_f, s.c_r);
    let limit = limit_of(s, integrator);
    let inside = limit.allowed_step_s();
    let sim = simulation_with(s, inside, integrator).unwrap();
    assert!(check_physics_step(&sim).is_ok());
    let mut sim = sim;
    let run = sim
        .run(|_| 0.0, 0.1, 60.0, 0)
        .unwrap_or_else(|e| panic!("{label}: {inside} s inside the limit {limit:?} blew up: {e}"));
    assert!(run.summary.completed && run.summary.mean_accel_peak.is_finite());
    let outside = 1.25 * limit.max_stable_step_s;
    let mut sim = simulation_with(s, outside, integrator).unwrap();
    assert!(check_physics_step(&sim).is_err());
    match sim.run(|_| 0.0, 0.1, 60.0, 0) {
        Err(CoreError::NonFinite { .. }) => {}
        other => panic!("{label}: {outside} s outside the limit did not blow up: {other:?}"),
    }
}

#[test]
fn predicted_limit_separates_finite_episodes_from_blow_ups() {
    for (c_f, c_r) in [
        (Some(20000.0), None),
        (Some(50000.0), None),
        (None, Some(50000.0)),
    ] {
        check_limit_against_runs(&settings(c_f, c_r, None, 1e-3), Integrator::Rk4);
    }
}

#[test]
fn heun_at_its_accepted_step_near_the_edge_stays_finite_and_blows_up_past_its_limit() {
    // Heun's limit is its own (about 0.72 of RK4's for the real damper modes, 2 / 2.785): the
    // stiffest dampers at Heun's accepted step run the whole road finite, and past Heun's
    // limit (still inside RK4's for c_f = 50000: 1.25 x 1.79 ms < 2.49 ms) they blow up.
    for (c_f, c_r) in [(Some(50000.0), None), (None, Some(50000.0))] {
        let s = settings(c_f, c_r, None, 1e-3);
        check_limit_against_runs(&s, Integrator::Heun2);
    }
}

#[test]
fn heun_refuses_settings_rk4_accepts_naming_the_keys() {
    // Measured edges at 1 ms (README settings table): Heun refuses an undamped front corner
    // (c_f = 0) with k_f above about 7200 N m/rad (the airborne wheel's undamped mode, whose
    // growth under Heun exceeds NEUTRAL_GROWTH_PER_S), and a tyre stiffer than about 1.1e7 N/m;
    // at longer steps, the stiff dampers' real modes at 0.72 of RK4's limit.
    let mut stiff_tyre = settings(None, None, None, 1e-3);
    stiff_tyre
        .vehicle
        .insert("tyre.radial_stiffness_n_per_m".into(), 3e7.into());
    let cases = [
        (
            settings(Some(0.0), None, Some(20000.0), 1e-3),
            vec!["c_f = 0", "k_f = 20000"],
        ),
        (
            settings(Some(50000.0), None, None, 2e-3),
            vec!["c_f = 50000"],
        ),
        (
            stiff_tyre,
            vec!["vehicle.tyre.radial_stiffness_n_per_m = 30000000"],
        ),
    ];
    for (s, keys) in &cases {
        let h = s.physics_step_s;
        let rk4 = simulation_with(s, h, Integrator::Rk4).unwrap();
        check_physics_step(&rk4).unwrap_or_else(|e| panic!("RK4 refused {s:?}: {e}"));
        let heun = simulation_with(s, h, Integrator::Heun2).unwrap();
        let msg = match check_physics_step(&heun) {
            Err(e @ CoreError::InvalidValue { .. }) => e.to_string(),
            other => panic!("Heun accepted {s:?}: {other:?}"),
        };
        assert!(msg.contains("physics_step_s"), "{msg}");
        assert!(msg.contains("integrator = \"heun\""), "{msg}");
        for key in keys {
            assert!(msg.contains(key), "{key} not in {msg}");
        }
        assert!(stated_maximum(&msg) < h, "{msg}");
    }
}
