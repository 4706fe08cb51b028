//! Derivative evaluations per env step of SpeedBumps-v1's default episode (the vector env
//! benchmark's settings and its constant action 0.3), on each physics schedule:
//! `cargo run --release -p ridegym-core --example env_evaluations`.
//! Counts, not timings: they do not depend on the machine or its load.

use ridegym_core::env::{Env, EnvVersion, EpisodeSettings};
use ridegym_core::sim::PhysicsSchedule;

fn main() -> Result<(), ridegym_core::CoreError> {
    for schedule in [PhysicsSchedule::Fixed, PhysicsSchedule::Obstacle] {
        let settings = EpisodeSettings {
            physics_schedule: schedule,
            ..EpisodeSettings::defaults_for(EnvVersion::V1)
        };
        let mut env = Env::new(settings, 0)?;
        let mut steps = 0u64;
        while !env.is_ended() {
            env.step(0.3)?;
            steps += 1;
        }
        let evaluations = env.simulation().evaluations();
        let s = env.summary().expect("ended");
        println!(
            "{}: {steps} env steps, {evaluations} evaluations, {:.1} per env step; \
             mean bump peak {:.6} m/s^2, episode {:.3} s",
            schedule.setting_name(),
            evaluations as f64 / steps as f64,
            s.mean_bump_accel_peak_m_per_s2,
            s.episode_time_s
        );
    }
    Ok(())
}
