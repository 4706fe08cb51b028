//! Episode-level properties: the time weight's default, termination, summaries.

use ridegym_core::env::{Env, EpisodeSettings, RewardMeasure};

/// Runs a whole episode with a constant action; returns (return, terminated, env).
fn run(settings: EpisodeSettings, action: f32) -> (f64, bool, Env) {
    let mut env = Env::new(settings, 0).expect("valid");
    let mut ret = 0.0;
    loop {
        let s = env.step(action).expect("step");
        ret += f64::from(s.reward);
        if s.terminated || s.truncated {
            return (ret, s.terminated, env);
        }
    }
}

#[test]
fn default_time_weight_makes_standing_still_worse_than_driving_through() {
    let s = EpisodeSettings::default();
    let (stop_return, stop_terminated, _) = run(s.clone(), -1.0);
    let (drive_return, drive_terminated, drive) = run(s.clone(), s.action_of_accel(0.0));
    assert!(
        !stop_terminated,
        "a stopped vehicle cannot reach the road's end"
    );
    assert!(drive_terminated, "coasting at 25 km/h passes the road");
    // Each step costs at least w * dt (the measure is >= 0), so standing still until the limit
    // returns at most -w * time_limit.
    assert!(stop_return <= -s.time_weight * s.time_limit_s + 1e-3);
    assert!(
        drive_return > stop_return,
        "drive {drive_return} vs stop {stop_return}"
    );
    let summary = drive.summary().expect("summary");
    assert!(summary.error.is_none());
    assert_eq!(summary.bump_accel_peaks_m_per_s2.len(), s.n_bumps);
    assert!(summary.traverse_time_s.is_some());
    // Summed rewards are the summary's return (f32 rounding per step: 1e-3 over ~150 steps).
    assert!((summary.episode_return - drive_return).abs() < 1e-3);
}

#[test]
fn terminates_when_the_rear_axle_passes_the_road_end() {
    let s = EpisodeSettings::default();
    let (_, terminated, env) = run(s.clone(), 1.0);
    assert!(terminated);
    let last_end = env
        .simulation()
        .road()
        .bumps()
        .last()
        .expect("bumps")
        .end_x();
    let rear = env.simulation().outputs().rear_axle_x;
    // Passed, and within one physics step of travel (speed * dt) of the threshold.
    let slack = env.simulation().outputs().speed * s.physics_step_s;
    assert!(rear > last_end + s.run_out_m && rear <= last_end + s.run_out_m + slack + 1e-12);
}

#[test]
fn truncates_at_the_time_limit() {
    let s = EpisodeSettings {
        time_limit_s: 3.0,
        ..EpisodeSettings::default()
    };
    let mut env = Env::new(s, 0).expect("valid");
    let mut n = 0;
    loop {
        n += 1;
        let r = env.step(-1.0).expect("step");
        if r.truncated {
            break;
        }
        assert!(!r.terminated);
    }
    // 3 s at 0.1 s per step.
    assert_eq!(n, 30);
    assert!(
        env.step(0.0).is_err(),
        "stepping an ended episode is an error"
    );
}

#[test]
fn reward_measures_follow_their_definitions_on_one_step() {
    // Over one step, mean |a| <= RMS (Cauchy-Schwarz), and w = 0 leaves only the measure.
    let base = EpisodeSettings {
        time_weight: 0.0,
        first_bump_x_m: 3.0,
        ..EpisodeSettings::default()
    };
    let step_reward = |m| {
        let mut env = Env::new(
            EpisodeSettings {
                reward_measure: m,
                ..base.clone()
            },
            0,
        )
        .expect("valid");
        let mut r = 0.0;
        for _ in 0..5 {
            r = env.step(1.0).expect("step").reward;
        }
        r
    };
    let mean_abs = step_reward(RewardMeasure::MeanAbs);
    let rms = step_reward(RewardMeasure::Rms);
    let wk = step_reward(RewardMeasure::WkRms);
    assert!(mean_abs < 0.0 && rms <= mean_abs && wk < 0.0);
}

#[test]
fn same_seed_same_randomised_episode() {
    let s = EpisodeSettings {
        bump_height_range_m: Some([0.02, 0.1]),
        ..EpisodeSettings::default()
    };
    let a = Env::new(s.clone(), 42).expect("valid");
    let b = Env::new(s.clone(), 42).expect("valid");
    let c = Env::new(s, 43).expect("valid");
    assert_eq!(a.draw(), b.draw());
    assert_ne!(a.draw().bump_height_m, c.draw().bump_height_m);
}

#[test]
fn episode_summary_agrees_with_the_cli_run_of_the_same_road() {
    // The env's episode-end info and `Simulation::run` (what `ridegym simulate` prints) measure
    // the same quantities by the same definitions; the roads sit at different absolute x, so
    // the trajectories agree to rounding, not bit for bit: 1e-6 relative on the peaks, and the
    // traverse time to one physics step.
    use ridegym_core::road::Road;
    use ridegym_core::sim::{SimSettings, Simulation};
    use ridegym_core::vehicle::VehicleConfig;
    let (_, terminated, env) = run(EpisodeSettings::default(), 0.0);
    assert!(terminated);
    let ep = env.summary().expect("summary at the end").clone();
    let mut sim = Simulation::new(
        &VehicleConfig::paper_default(),
        &Road::paper_default(),
        &SimSettings::default(),
    )
    .expect("builds");
    let cli = sim.run(|_| 0.0, 0.1, 60.0, 0).expect("runs").summary;
    let rel = |a: f64, b: f64| ((a - b) / b).abs();
    assert!(
        rel(ep.mean_bump_accel_peak_m_per_s2, cli.mean_accel_peak) < 1e-6,
        "{} vs {}",
        ep.mean_bump_accel_peak_m_per_s2,
        cli.mean_accel_peak
    );
    assert!(rel(ep.mean_bump_displacement_peak_m, cli.mean_displacement_peak) < 1e-6);
    let t = ep.traverse_time_s.expect("traversed");
    assert!(
        (t - cli.traverse_time_s).abs() <= 1.5e-3,
        "{t} vs {}",
        cli.traverse_time_s
    );
}

#[test]
fn cheap_setting_5_ms_step_runs_a_whole_episode() {
    // Regression: a physics step above 2.5 ms (below the Wk filter's 400 Hz) made every
    // reset fail; the comfort metrics now oversample, and the episode ends normally.
    let s = EpisodeSettings {
        physics_step_s: 0.005,
        control_period_s: 0.02,
        ..EpisodeSettings::default()
    };
    let (ret, terminated, env) = run(s, 0.0);
    assert!(terminated && ret.is_finite());
    let ep = env.summary().expect("summary");
    assert!(ep.error.is_none(), "{:?}", ep.error);
    assert!(ep.weighted_rms_m_per_s2.is_finite() && ep.weighted_rms_m_per_s2 > 0.0);
}
