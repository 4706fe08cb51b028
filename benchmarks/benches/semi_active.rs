//! The step cost of SemiActive-v0 against SpeedBumps-v1 on the same episode settings
//! (SemiActive-v0's defaults: ISO 8608 class C, 200 m, 45 km/h, a 10 ms control period, Heun
//! at 1 ms), in one run: one control step of each, a constant action (the cruise held; for
//! SemiActive the mid-range damping command), the env reset when its episode ends. The
//! difference is the semi-active damper model (its lag states) and SemiActive's observation.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use ridegym_core::env::{Env, SemiActiveEnv, SemiActiveSettings};
use std::hint::black_box;

fn step_cost(c: &mut Criterion) {
    let semi = SemiActiveSettings::default();
    let mut g = c.benchmark_group("control_step_10ms");
    g.throughput(Throughput::Elements(1));
    let mut speed_bumps = Env::new(semi.episode.clone(), 0).unwrap();
    g.bench_function("speed_bumps_v1", |b| {
        b.iter(|| {
            if speed_bumps.is_ended() {
                speed_bumps.reset(None, None).unwrap();
            }
            black_box(speed_bumps.step(black_box(0.0)).unwrap());
        })
    });
    let mut semi_active = SemiActiveEnv::new(semi, 0).unwrap();
    let action = [0.0f32; 4];
    g.bench_function("semi_active_v0", |b| {
        b.iter(|| {
            if semi_active.is_ended() {
                semi_active.reset(None, None).unwrap();
            }
            black_box(semi_active.step(black_box(&action)).unwrap());
        })
    });
    g.finish();
}

criterion_group!(benches, step_cost);
criterion_main!(benches);
