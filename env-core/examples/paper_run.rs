//! The paper's 25 km/h run once, for instruction counts:
//! `valgrind --tool=callgrind target/release/examples/paper_run [heun|rk4]`.
//! Callgrind's call count of `VehicleModel::evaluate` gives the evaluations, its inclusive
//! count divided by them the instructions per evaluation (see docs/performance.md).

use ridegym_core::bench::{paper_run_simulation, run_paper_road};
use ridegym_core::sim::Integrator;

fn main() -> Result<(), ridegym_core::CoreError> {
    let integrator = match std::env::args().nth(1).as_deref() {
        Some("rk4") => Integrator::Rk4,
        _ => Integrator::Heun2,
    };
    let mut sim = paper_run_simulation(integrator)?;
    let mean_peak = run_paper_road(&mut sim)?;
    println!(
        "{}: mean acceleration peak {mean_peak:?} m/s^2 over {:.2} s",
        integrator.name(),
        sim.outputs().time
    );
    Ok(())
}
