//! No heap allocation per control step (mid-episode), counted by a wrapping allocator.
//!
//! Run without the libtest harness (`harness = false` in Cargo.toml): the count is
//! process-wide, and the harness's main thread allocates while a test runs (measured: five
//! allocations right after the test thread starts), which a faster step brought inside the
//! counted window.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use ridegym_core::env::{Env, EpisodeSettings, OBS_DIM, SemiActiveEnv, SemiActiveSettings, VecEnv};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn main() {
    env_steps_do_not_allocate();
    println!("env_steps_do_not_allocate ... ok");
    obstacle_schedule_steps_do_not_allocate();
    println!("obstacle_schedule_steps_do_not_allocate ... ok");
    random_road_with_obstacles_steps_do_not_allocate();
    println!("random_road_with_obstacles_steps_do_not_allocate ... ok");
    semi_active_steps_do_not_allocate();
    println!("semi_active_steps_do_not_allocate ... ok");
    // Last: the vector env starts a rayon pool whose worker threads outlive it (a dropped
    // pool's threads wind down on their own), and a worker's teardown allocating inside a
    // later test's counted window was the one-off failure of
    // random_road_with_obstacles_steps_do_not_allocate (1 allocation, under load, 2026-12-22).
    serial_vec_env_steps_do_not_allocate_per_sub_env();
    println!("serial_vec_env_steps_do_not_allocate_per_sub_env ... ok");
}

/// SemiActive-v0 with a road preview: the damper lags, the corner measurements and the preview
/// write into buffers sized at construction.
fn semi_active_steps_do_not_allocate() {
    let mut m = serde_json::Map::new();
    m.insert("preview_points".into(), 4.into());
    m.insert("road_seed".into(), 2.into());
    let mut env =
        SemiActiveEnv::new(SemiActiveSettings::from_map(&m).expect("valid"), 0).expect("valid");
    for k in 0..3 {
        env.step(&[0.2 * k as f32; 4]).expect("warm-up");
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    for k in 0..50 {
        env.step(&[(k % 3) as f32 - 1.0, 0.5, -0.5, 1.0])
            .expect("step");
    }
    assert_eq!(
        ALLOCS.load(Ordering::Relaxed) - before,
        0,
        "SemiActiveEnv::step allocated"
    );
}

/// The random profile and the obstacles are laid into the tracks' polylines at reset; the
/// contact search in the step only reads them.
fn random_road_with_obstacles_steps_do_not_allocate() {
    let settings = EpisodeSettings {
        road: "iso8608:C".into(),
        road_seed: Some(1),
        road_length_m: 60.0,
        first_bump_x_m: 3.0,
        initial_speed_kmh: 40.0,
        obstacles: serde_json::from_str(
            r#"[{"type": "pothole", "centre_x_m": 4.0, "depth_m": 0.05, "length_m": 0.4,
                 "tracks": "left"},
                {"type": "arc", "centre_x_m": 6.0, "height_m": 0.06, "width_m": 0.4}]"#,
        )
        .expect("obstacles"),
        ..EpisodeSettings::default()
    };
    let mut env = Env::new(settings, 0).expect("valid");
    // Three warm-up steps: the second step of the first such env in the process allocates
    // once (measured; with other envs run first it does not, so it is a one-time lazy
    // initialisation, not the step's).
    for _ in 0..3 {
        env.step(0.0).expect("warm-up");
    }
    // 1 s at 40 km/h from x = 3.3 m: over the pothole, the sampled arc and the random road.
    assert_steps_do_not_allocate(&mut env, 0.0, 10, "Env::step on a random road allocated");
}

/// Steps `env` `steps` times with `action` and asserts that no step allocated.
fn assert_steps_do_not_allocate(env: &mut Env, action: f32, steps: usize, what: &str) {
    let before = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..steps {
        env.step(action).expect("step");
    }
    assert_eq!(ALLOCS.load(Ordering::Relaxed) - before, 0, "{what}");
}

fn env_steps_do_not_allocate() {
    let mut env = Env::new(EpisodeSettings::default(), 0).expect("valid");
    env.step(0.3).expect("warm-up");
    assert_steps_do_not_allocate(&mut env, 0.3, 20, "Env::step allocated");
}

/// The obstacle schedule's double steps and interpolated grid outputs live in the simulation's
/// buffers: steps over the run-in (double steps) and onto the first bump (fine ones).
fn obstacle_schedule_steps_do_not_allocate() {
    let settings = EpisodeSettings {
        integrator: ridegym_core::sim::Integrator::Heun2,
        physics_schedule: ridegym_core::sim::PhysicsSchedule::Obstacle,
        ..EpisodeSettings::default()
    };
    let mut env = Env::new(settings, 0).expect("valid");
    env.step(0.3).expect("warm-up");
    assert_steps_do_not_allocate(
        &mut env,
        0.3,
        20,
        "Env::step on the obstacle schedule allocated",
    );
    assert!(
        env.step_info()[1] > 10.5,
        "the steps reached the first bump"
    );
}

fn serial_vec_env_steps_do_not_allocate_per_sub_env() {
    let n = 4;
    let mut v = VecEnv::uniform(EpisodeSettings::default(), n, 0).expect("valid");
    // One thread on a local pool: rayon's job queue may allocate on the multi-thread path.
    v.set_num_threads(1).expect("pool");
    let (mut obs, mut r, mut te, mut tr) = (
        vec![0.0; n * OBS_DIM],
        vec![0.0; n],
        vec![false; n],
        vec![false; n],
    );
    let acts = vec![0.3; n];
    v.step(&acts, &mut obs, &mut r, &mut te, &mut tr)
        .expect("warm-up");
    let before = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..20 {
        v.step(&acts, &mut obs, &mut r, &mut te, &mut tr)
            .expect("step");
    }
    let allocs = ALLOCS.load(Ordering::Relaxed) - before;
    // rayon's pool.install may box the job; bound it at a couple per call, not per sub-env.
    assert!(
        allocs <= 2 * 20,
        "VecEnv::step allocated {allocs} times in 20 steps"
    );
}
