//! The accuracy contract of the default integration (method and step): the bump peaks of the
//! CG vertical acceleration against a reference run with RK4 at 0.125 ms (8x finer than the
//! default step; RK4's error falls 16x per halving, so the reference is ~4000x more accurate
//! than RK4 at 1 ms and serves as the exact solution here).

use ridegym_core::road::Road;
use ridegym_core::sim::{Integrator, PhysicsSchedule, SimSettings, Simulation};
use ridegym_core::vehicle::VehicleConfig;

/// The five bump peaks of a run, and the derivative evaluations it took.
fn run(
    cfg: &VehicleConfig,
    kmh: f64,
    step: Option<f64>,
    integrator: Option<Integrator>,
    schedule: PhysicsSchedule,
) -> (Vec<f64>, u64) {
    let mut s = SimSettings {
        initial_speed_m_per_s: kmh / 3.6,
        physics_schedule: schedule,
        ..SimSettings::default()
    };
    if let Some(h) = step {
        s.physics_step_s = h;
    }
    if let Some(i) = integrator {
        s.integrator = i;
    }
    let mut sim = Simulation::new(cfg, &Road::paper_default(), &s).expect("vehicle assembles");
    let r = sim.run(|_| 0.0, 0.1, 60.0, 0).expect("run completes");
    assert!(r.summary.completed);
    (r.summary.accel_peaks, sim.evaluations())
}

fn peaks(
    cfg: &VehicleConfig,
    kmh: f64,
    step: Option<f64>,
    integrator: Option<Integrator>,
) -> Vec<f64> {
    run(cfg, kmh, step, integrator, PhysicsSchedule::Fixed).0
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// The contract of issue 13: with the default settings (default step and integrator), the mean
/// of the five bump peaks is within 0.5% and every single peak within 1% of the reference, at
/// 25 and 45 km/h, for the stiff and the realistic tyre. Heun's method at the default step is
/// held to the same contract (it is the cheaper candidate default), and so is Heun with the
/// obstacle schedule (double steps away from the bumps, `PhysicsSchedule::Obstacle`), which
/// must also take fewer evaluations than the fixed schedule (else it would not be tested). The
/// errors of every method are printed (with --nocapture).
#[test]
fn accuracy_contract_against_rk4_eighth_ms() {
    let cases = [
        ("stiff tyre", VehicleConfig::paper_default()),
        ("realistic tyre", VehicleConfig::paper_realistic_tyre()),
    ];
    let mut failures = Vec::new();
    for (name, cfg) in &cases {
        for kmh in [25.0, 45.0] {
            let reference = peaks(cfg, kmh, Some(1.25e-4), Some(Integrator::Rk4));
            assert_eq!(reference.len(), 5, "five bump peaks");
            let errors = |p: &[f64]| {
                assert_eq!(p.len(), reference.len());
                let mean_err = (mean(p) - mean(&reference)).abs() / mean(&reference);
                let worst = p
                    .iter()
                    .zip(&reference)
                    .map(|(a, b)| (a - b).abs() / b)
                    .fold(0.0_f64, f64::max);
                (mean_err, worst)
            };
            for i in [Integrator::Rk4, Integrator::BogackiShampine3] {
                let (m, w) = errors(&peaks(cfg, kmh, None, Some(i)));
                eprintln!("{name} {kmh} km/h {i:?}: mean peak error {m:.2e}, worst peak {w:.2e}");
            }
            let heun = Some(Integrator::Heun2);
            let mut evaluations = [0; 3];
            for (c, (label, integrator, schedule)) in [
                ("default", None, PhysicsSchedule::Fixed),
                ("Heun2", heun, PhysicsSchedule::Fixed),
                ("Heun2 obstacle schedule", heun, PhysicsSchedule::Obstacle),
            ]
            .into_iter()
            .enumerate()
            {
                let (p, e) = run(cfg, kmh, None, integrator, schedule);
                evaluations[c] = e;
                let (m, w) = errors(&p);
                eprintln!(
                    "{name} {kmh} km/h {label}: mean peak error {m:.2e}, worst peak {w:.2e}, \
                     {e} evaluations"
                );
                if !(m < 0.005 && w < 0.01) {
                    failures.push(format!(
                        "{name} {kmh} km/h {label}: mean {m:.2e}, worst {w:.2e}"
                    ));
                }
            }
            // Heun takes 2 evaluations per step either way: fewer steps is the whole gain.
            assert!(
                evaluations[2] < evaluations[1],
                "{name} {kmh} km/h: the obstacle schedule took {} evaluations, fixed {}",
                evaluations[2],
                evaluations[1]
            );
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}
