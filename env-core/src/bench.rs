//! The states and loops the benchmarks measure, written once: the criterion benches
//! (`benchmarks/benches/physics.rs`), `ridegym bench` and the Python vector-env benchmark
//! (`_ridegym.bench_rust_loop`) all time these, so their figures are of the same work.

use std::time::Instant;

use crate::CoreError;
use crate::env::{EpisodeSettings, VecEnv};
use crate::road::Road;
use crate::sim::{Integrator, PhysicsSchedule, SimSettings, Simulation};
use crate::vehicle::{VehicleConfig, VehicleModel};

/// The paper's vehicle on the paper's road at 25 km/h and 1 ms with `integrator`, at rest at
/// the start of the run.
pub fn paper_run_simulation(integrator: Integrator) -> Result<Simulation, CoreError> {
    paper_run_simulation_scheduled(integrator, PhysicsSchedule::Fixed)
}

/// [`paper_run_simulation`] on the physics schedule `schedule` (the obstacle schedule only
/// with Heun).
pub fn paper_run_simulation_scheduled(
    integrator: Integrator,
    schedule: PhysicsSchedule,
) -> Result<Simulation, CoreError> {
    Simulation::new(
        &VehicleConfig::paper_default(),
        &Road::paper_default(),
        &SimSettings {
            integrator,
            physics_schedule: schedule,
            ..SimSettings::default()
        },
    )
}

/// [`paper_run_simulation`] driven (constant cruise torque) until its front axle is on the
/// first bump's centre, so that the tyres and loops are in a representative state.
pub fn simulation_on_first_bump(integrator: Integrator) -> Result<Simulation, CoreError> {
    let mut sim = paper_run_simulation(integrator)?;
    let centre = sim.road().bumps()[0].centre_x;
    while sim.outputs().front_axle_x < centre {
        sim.step(0.0)?;
    }
    Ok(sim)
}

/// One derivative evaluation's inputs: the vehicle of [`simulation_on_first_bump`] (RK4) and
/// its state `[z_i; z_i']`.
pub struct EvaluationFixture {
    /// The vehicle model (evaluated in place).
    pub vehicle: VehicleModel,
    /// The state at which it is evaluated.
    pub state: Vec<f64>,
    /// The output buffer of the accelerations.
    pub accelerations: Vec<f64>,
}

impl EvaluationFixture {
    /// The fixture on the first bump.
    pub fn on_first_bump() -> Result<Self, CoreError> {
        let sim = simulation_on_first_bump(Integrator::Rk4)?;
        let n = sim.vehicle().dof();
        Ok(EvaluationFixture {
            vehicle: sim.vehicle().clone(),
            state: sim.state().to_vec(),
            accelerations: vec![0.0; n],
        })
    }

    /// One evaluation of the accelerations at the fixture's state.
    pub fn evaluate(&mut self) -> Result<(), CoreError> {
        let n = self.accelerations.len();
        let (q, qd) = self.state.split_at(n);
        self.vehicle.evaluate(q, qd, &mut self.accelerations)
    }
}

/// The whole 25 km/h run of `sim` (reset first) with the constant-speed driver; returns its
/// mean acceleration peak (m/s^2) so that the work cannot be optimised away.
pub fn run_paper_road(sim: &mut Simulation) -> Result<f64, CoreError> {
    sim.reset();
    Ok(sim.run(|_| 0.0, 0.1, 60.0, 0)?.summary.mean_accel_peak)
}

/// Wall time (s) of `steps` control steps of a vector env of `num_envs` sub-envs with
/// `settings` on `threads` threads, every action `action`, after a reset with `seed`.
pub fn vec_env_loop_s(
    settings: &EpisodeSettings,
    num_envs: usize,
    steps: usize,
    threads: usize,
    action: f32,
    seed: u64,
) -> Result<f64, CoreError> {
    let mut v = VecEnv::uniform(settings.clone(), num_envs, seed)?;
    v.set_num_threads(threads)?;
    let mut obs = vec![0.0; num_envs * v.obs_dim()];
    let (mut r, mut te, mut tr) = (
        vec![0.0; num_envs],
        vec![false; num_envs],
        vec![false; num_envs],
    );
    let actions = vec![action; num_envs];
    v.reset(Some(seed), None, &mut obs)?;
    let t0 = Instant::now();
    for _ in 0..steps {
        v.step(&actions, &mut obs, &mut r, &mut te, &mut tr)?;
    }
    Ok(t0.elapsed().as_secs_f64())
}
