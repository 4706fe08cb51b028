//! The paper's 25 km/h run once, for instruction counts:
//! `valgrind --tool=callgrind target/release/examples/paper_run [heun|rk4|heun-obstacle]`
//! (`heun-obstacle`: Heun on the obstacle physics schedule).
//! Callgrind's call count of `VehicleModel::evaluate` gives the evaluations, its inclusive
//! count divided by them the instructions per evaluation (see docs/performance.md).

use ridegym_core::bench::{paper_run_simulation_scheduled, run_paper_road};
use ridegym_core::sim::{Integrator, PhysicsSchedule};

fn main() -> Result<(), ridegym_core::CoreError> {
    let (integrator, schedule) = match std::env::args().nth(1).as_deref() {
        Some("rk4") => (Integrator::Rk4, PhysicsSchedule::Fixed),
        Some("heun-obstacle") => (Integrator::Heun2, PhysicsSchedule::Obstacle),
        _ => (Integrator::Heun2, PhysicsSchedule::Fixed),
    };
    let mut sim = paper_run_simulation_scheduled(integrator, schedule)?;
    let mean_peak = run_paper_road(&mut sim)?;
    println!(
        "{} ({} schedule): mean acceleration peak {mean_peak:?} m/s^2 over {:.2} s, {} evaluations",
        integrator.name(),
        schedule.setting_name(),
        sim.outputs().time,
        sim.evaluations()
    );
    Ok(())
}
