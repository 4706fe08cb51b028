//! The vehicle-shaped closed-loop model: partition, constraint residual along a drive over a
//! bump, and a quick (ignored) timing of one update + accelerations.

mod multibody_common;
use multibody_common::*;
use ridegym_core::multibody::Model;

/// 22 coordinates, 6 constraint equations, 16 independent; the preferred lower-arm angles
/// stay independent and the knuckle angles are the dependent ones.
#[test]
fn vehicle_like_partition_keeps_lower_arms_independent() {
    let v = vehicle();
    let m = &v.model;
    assert_eq!(m.body_count(), 13);
    assert_eq!(m.n_coords(), 22);
    assert_eq!(m.n_independent(), 16);
    let knuckles: Vec<usize> = (0..m.body_count())
        .filter(|&i| m.body_name(ridegym_core::multibody::BodyId(i)) == "knuckle")
        .flat_map(|i| (0..3).map(move |k| (i, k)))
        .map(|(i, k)| m.coord_index(ridegym_core::multibody::BodyId(i), k))
        .collect();
    let mut dep = m.dependent().to_vec();
    dep.sort();
    assert_eq!(dep, knuckles);
}

/// Driving over a 60 mm bump at 10 m/s for 1.5 s: every update leaves |Phi| < 1e-10 (NR
/// tolerance 1e-12) and the motion stays bounded (chassis height within 0.3 m of the start).
#[test]
fn vehicle_like_drive_keeps_constraints_closed() {
    let mut v = vehicle();
    let (mut q, mut qd) = initial_state(&v, 10.0);
    let z0 = v.model.body_position(v.chassis).z;
    let mut rk = Rk4::new(q.len());
    let mut worst = 0.0_f64;
    let mut check = |m: &Model| worst = worst.max(m.constraint_residual());
    for _ in 0..1500 {
        rk.step(&mut v, &mut q, &mut qd, 1e-3, &mut check);
    }
    v.model.update(&q, &qd).unwrap();
    let z1 = v.model.body_position(v.chassis);
    eprintln!("vehicle-like: worst residual {worst:e}, chassis at {z1:?}");
    assert!(worst < 1e-10, "{worst}");
    assert!((z1.z - z0).abs() < 0.3 && z1.x > 14.0, "{z1:?}");
}

/// Quick timing of update + accelerations along a drive (no assertion on time).
#[test]
#[ignore]
fn vehicle_like_timing() {
    let mut v = vehicle();
    let (mut q, mut qd) = initial_state(&v, 10.0);
    let mut rk = Rk4::new(q.len());
    let steps: usize = std::env::var("MB_TIMING_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    // on-CPU time of this thread (Linux), robust to other processes sharing the cores
    let cpu_ns = || {
        std::fs::read_to_string("/proc/thread-self/schedstat")
            .ok()
            .and_then(|s| {
                s.split_whitespace()
                    .next()
                    .and_then(|x| x.parse::<f64>().ok())
            })
    };
    let c0 = cpu_ns();
    let t = std::time::Instant::now();
    for _ in 0..steps {
        rk.step(&mut v, &mut q, &mut qd, 1e-3, &mut |_| {});
    }
    let dt = t.elapsed().as_secs_f64();
    let evals = 4.0 * steps as f64;
    let cpu = match (c0, cpu_ns()) {
        (Some(a), Some(b)) => format!("{:.3}", (b - a) * 1e-3 / evals),
        _ => "n/a".into(),
    };
    eprintln!(
        "vehicle-like: {:.3} us wall, {cpu} us on-CPU per evaluation (update + tyres + accelerations)",
        dt / evals * 1e6
    );
}
