//! The obstacle physics schedule (`physics_schedule = "obstacle"`) in the envs: bit-identical
//! at any thread count, never a double step across a control-period boundary, and its
//! refusals (a typed error naming the key, the value and what it accepts).

use ridegym_core::CoreError;
use ridegym_core::env::{Env, EnvVersion, EpisodeSettings, VecEnv};
use ridegym_core::road::Road;
use ridegym_core::sim::{Integrator, PhysicsSchedule, SimSettings, Simulation};
use ridegym_core::vehicle::VehicleConfig;
use serde_json::{Map, Value, json};

fn obstacle(s: EpisodeSettings) -> EpisodeSettings {
    EpisodeSettings {
        integrator: Integrator::Heun2,
        physics_schedule: PhysicsSchedule::Obstacle,
        ..s
    }
}

/// Short randomised episodes (as env_vec.rs) on the obstacle schedule.
fn short_settings(i: usize) -> EpisodeSettings {
    obstacle(EpisodeSettings {
        n_bumps: 1 + i % 3,
        first_bump_x_m: 4.0,
        bump_spacing_m: 6.0,
        bump_height_range_m: Some([0.03, 0.08]),
        initial_speed_range_kmh: Some([15.0, 40.0]),
        run_out_m: 2.0,
        time_limit_s: 2.0 + i as f64,
        ..EpisodeSettings::defaults_for(EnvVersion::V1)
    })
}

/// Every observation, reward and flag of `steps` steps of a vector env, as bits.
fn run_vec(n: usize, threads: usize, steps: usize) -> (Vec<u32>, u64) {
    let mut v = VecEnv::new((0..n).map(short_settings).collect(), 7).expect("settings are valid");
    v.set_num_threads(threads).expect("pool builds");
    let dim = v.obs_dim();
    let mut obs = vec![0.0; n * dim];
    v.reset(Some(7), None, &mut obs).expect("reset");
    let (mut r, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let mut out: Vec<u32> = obs.iter().map(|x| x.to_bits()).collect();
    let mut evaluations = 0;
    for k in 0..steps {
        let acts: Vec<f32> = (0..n)
            .map(|i| ((k * 7 + i * 3) % 5) as f32 / 2.0 - 1.0)
            .collect();
        v.step(&acts, &mut obs, &mut r, &mut te, &mut tr)
            .expect("finite actions");
        out.extend(obs.iter().map(|x| x.to_bits()));
        out.extend(r.iter().map(|x| x.to_bits()));
        out.extend(te.iter().chain(&tr).map(|&b| u32::from(b)));
        evaluations += (0..n)
            .map(|i| v.env(i).expect("exists").simulation().evaluations())
            .sum::<u64>();
    }
    (out, evaluations)
}

#[test]
fn obstacle_schedule_is_bit_identical_on_1_and_2_threads() {
    let n = 5;
    let (one, e1) = run_vec(n, 1, 80);
    let (two, e2) = run_vec(n, 2, 80);
    assert_eq!(one, two, "1 thread against 2");
    assert_eq!(e1, e2);
}

/// A control period of an odd number of grid steps (5 ms at 1 ms): a double step spanning a
/// boundary would put the time after a control step one grid step off the fixed schedule's
/// (both add `physics_step_s` once per grid step, so the times are equal to the bit), and
/// would hold the old command into the new period.
#[test]
fn no_double_step_spans_a_control_period_boundary() {
    let base = EpisodeSettings {
        integrator: Integrator::Heun2,
        control_period_s: 0.005,
        n_bumps: 1,
        first_bump_x_m: 5.0,
        ..EpisodeSettings::default()
    };
    let mut fixed = Env::new(base.clone(), 1).expect("valid");
    let mut obst = Env::new(obstacle(base), 1).expect("valid");
    let mut k = 0;
    while !fixed.is_ended() && k < 400 {
        // A command that changes every control step.
        let a = if k % 2 == 0 { 0.5 } else { -0.5 };
        fixed.step(a).expect("step");
        obst.step(a).expect("step");
        let (tf, to) = (fixed.step_info()[0], obst.step_info()[0]);
        assert_eq!(
            tf.to_bits(),
            to.to_bits(),
            "control step {k}: {tf} against {to}"
        );
        // Every grid point's command is the control step's own.
        assert_eq!(
            obst.simulation().outputs().a_cmd,
            fixed.simulation().outputs().a_cmd
        );
        k += 1;
    }
    // Else the test would not have tested anything: the schedule did take double steps (at
    // most two per period of five grid steps, and the command changes every period: 0.82 of
    // the fixed schedule's evaluations, measured).
    let (ef, eo) = (
        fixed.simulation().evaluations(),
        obst.simulation().evaluations(),
    );
    assert!(
        eo * 10 < ef * 9,
        "obstacle {eo} evaluations against fixed {ef}"
    );
}

fn map(v: Value) -> Map<String, Value> {
    v.as_object().expect("an object").clone()
}

fn refusal(e: CoreError) -> (String, String, String) {
    match e {
        CoreError::InvalidValue {
            field,
            value,
            allowed,
        } => (field, value, allowed),
        other => panic!("not a typed refusal: {other:?}"),
    }
}

#[test]
fn the_schedule_is_fixed_by_default_and_bad_values_are_refused_by_name() {
    assert_eq!(
        EpisodeSettings::default().physics_schedule,
        PhysicsSchedule::Fixed
    );
    assert_eq!(
        EpisodeSettings::defaults_for(EnvVersion::V1).physics_schedule,
        PhysicsSchedule::Fixed
    );
    assert_eq!(
        SimSettings::default().physics_schedule,
        PhysicsSchedule::Fixed
    );
    let v1 = json!({"env_version": "v1", "physics_schedule": "obstacle"});
    let s = EpisodeSettings::from_map(&map(v1)).expect("v1 is Heun: accepted");
    assert_eq!(s.physics_schedule, PhysicsSchedule::Obstacle);
    for bad in [json!("multirate"), json!("Obstacle"), json!(2), json!(null)] {
        let e = EpisodeSettings::from_map(&map(json!({ "physics_schedule": bad })))
            .expect_err("refused");
        let (field, _, allowed) = refusal(e);
        assert_eq!(field, "physics_schedule");
        assert!(allowed.contains("\"fixed\", \"obstacle\""), "{allowed}");
    }
}

#[test]
fn the_obstacle_schedule_is_refused_with_rk4() {
    // v0's integrator is RK4.
    let e = EpisodeSettings::from_map(&map(json!({"physics_schedule": "obstacle"})))
        .expect_err("refused with rk4");
    let (field, value, allowed) = refusal(e);
    assert_eq!(field, "physics_schedule");
    assert!(
        value.contains("obstacle") && value.contains("rk4"),
        "{value}"
    );
    assert!(allowed.contains("integrator = \"heun\""), "{allowed}");
    let s = SimSettings {
        physics_schedule: PhysicsSchedule::Obstacle,
        ..SimSettings::default()
    };
    let e = Simulation::new(&VehicleConfig::paper_default(), &Road::paper_default(), &s)
        .expect_err("refused with rk4");
    assert_eq!(refusal(e).0, "physics_schedule");
}

/// c_f = 50000 N s/m: Heun's limit is about 1.6 ms (tests/env_settings.rs), so 1 ms is
/// accepted on the fixed schedule and its double step of 2 ms is refused, naming the key and
/// the largest step at which "obstacle" would pass.
#[test]
fn an_unstable_double_step_is_refused_and_the_fixed_schedule_accepted() {
    let s = EpisodeSettings {
        c_f: Some(50000.0),
        integrator: Integrator::Heun2,
        ..EpisodeSettings::default()
    };
    Env::new(s.clone(), 0).expect("fixed at 1 ms is stable");
    let e = Env::new(obstacle(s.clone()), 0).expect_err("2 ms is not");
    let (field, value, allowed) = refusal(e);
    assert_eq!(field, "physics_schedule");
    assert!(value.contains("obstacle"), "{value}");
    assert!(
        allowed.contains("\"fixed\" for these settings") && allowed.contains("at most"),
        "{allowed}"
    );
    // At half the step its double step is the fixed schedule's 1 ms: accepted.
    Env::new(
        obstacle(EpisodeSettings {
            physics_step_s: 5e-4,
            control_period_s: 0.1,
            ..s
        }),
        0,
    )
    .expect("a double step of 1 ms is stable");
}
