//! Physics benchmarks: one derivative evaluation of the 16-DOF vehicle, one RK4 step and one
//! Heun step, and a whole 25 km/h run over the five bumps with each (real-time factor =
//! simulated s / wall s). The states and loops are `ridegym_core::bench`'s, which
//! `ridegym bench` times too.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ridegym_core::bench::{
    EvaluationFixture, paper_run_simulation, run_paper_road, simulation_on_first_bump,
};
use ridegym_core::sim::Integrator;
use std::hint::black_box;

fn physics(c: &mut Criterion) {
    let mut evaluation = EvaluationFixture::on_first_bump().unwrap();
    let mut g = c.benchmark_group("vehicle");
    g.throughput(Throughput::Elements(1));
    g.bench_function("derivative_evaluation", |b| {
        b.iter(|| {
            evaluation.evaluate().unwrap();
            black_box(&evaluation.accelerations);
        })
    });
    // One step with RK4 (v0's default) and with Heun's method (v1's and the CLI's).
    for (name, integrator) in [
        ("rk4_step_1ms", Integrator::Rk4),
        ("heun2_step_1ms", Integrator::Heun2),
    ] {
        let mut sim = simulation_on_first_bump(integrator).unwrap();
        g.bench_function(name, |b| {
            b.iter(|| {
                sim.step(black_box(0.0)).unwrap();
            })
        });
    }
    g.sample_size(10);
    for (name, integrator) in [
        ("run_25kmh_five_bumps_sim_ms", Integrator::Rk4),
        ("run_25kmh_five_bumps_heun2_sim_ms", Integrator::Heun2),
    ] {
        let mut sim = paper_run_simulation(integrator).unwrap();
        run_paper_road(&mut sim).unwrap();
        // Throughput in simulated milliseconds: criterion's elements/s divided by 1000 is the
        // real-time factor.
        let simulated = sim.outputs().time;
        g.throughput(Throughput::Elements((simulated * 1000.0).round() as u64));
        g.bench_function(name, |b| {
            b.iter(|| black_box(run_paper_road(&mut sim).unwrap()))
        });
    }
    g.finish();
}

criterion_group!(benches, physics);
criterion_main!(benches);
