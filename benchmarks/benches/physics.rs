//! Physics benchmarks: one derivative evaluation of the 16-DOF vehicle, one RK4 step (the
//! default) and one Heun step, and a whole 25 km/h run over the five bumps with each
//! (real-time factor = simulated s / wall s).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ridegym_core::road::Road;
use ridegym_core::sim::{Integrator, SimSettings, Simulation};
use ridegym_core::vehicle::VehicleConfig;
use std::hint::black_box;

fn physics(c: &mut Criterion) {
    let cfg = VehicleConfig::paper_default();
    let road = Road::paper_default();
    let settings = SimSettings::default();
    let mut sim = Simulation::new(&cfg, &road, &settings).unwrap();
    // Drive onto the first bump so the tyres and loops are in a representative state.
    while sim.outputs().front_axle_x < road.bumps()[0].centre_x {
        sim.step(0.0).unwrap();
    }
    let n = sim.vehicle().dof();
    let y = sim.state().to_vec();
    let mut vm = sim.vehicle().clone();
    let mut acc = vec![0.0; n];

    let mut g = c.benchmark_group("vehicle");
    g.throughput(Throughput::Elements(1));
    g.bench_function("derivative_evaluation", |b| {
        b.iter(|| {
            vm.evaluate(black_box(&y[..n]), black_box(&y[n..]), &mut acc)
                .unwrap();
            black_box(&acc);
        })
    });
    // One step with the default integrator (RK4) and with Heun's method.
    let mut heun = sim.clone();
    heun.set_integrator(Integrator::Heun2);
    g.bench_function("rk4_step_1ms", |b| {
        b.iter(|| {
            sim.step(black_box(0.0)).unwrap();
        })
    });
    g.bench_function("heun2_step_1ms", |b| {
        b.iter(|| {
            heun.step(black_box(0.0)).unwrap();
        })
    });
    let mut run_sim = Simulation::new(&cfg, &road, &settings).unwrap();
    let simulated = {
        let r = run_sim.run(|_| 0.0, 0.1, 60.0, 0).unwrap();
        r.summary.final_time_s
    };
    // Throughput in simulated milliseconds: criterion's elements/s divided by 1000 is the
    // real-time factor.
    g.throughput(Throughput::Elements((simulated * 1000.0).round() as u64));
    g.sample_size(10);
    g.bench_function("run_25kmh_five_bumps_sim_ms", |b| {
        b.iter(|| {
            run_sim.reset();
            black_box(
                run_sim
                    .run(|_| 0.0, 0.1, 60.0, 0)
                    .unwrap()
                    .summary
                    .mean_accel_peak,
            )
        })
    });
    let mut heun_run = run_sim.clone();
    heun_run.set_integrator(Integrator::Heun2);
    g.bench_function("run_25kmh_five_bumps_heun2_sim_ms", |b| {
        b.iter(|| {
            heun_run.reset();
            black_box(
                heun_run
                    .run(|_| 0.0, 0.1, 60.0, 0)
                    .unwrap()
                    .summary
                    .mean_accel_peak,
            )
        })
    });
    g.finish();
}

criterion_group!(benches, physics);
criterion_main!(benches);
