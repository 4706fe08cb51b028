//! Four-bar linkage: Freudenstein's analytic position solution, independence of where the loop
//! is cut (cut joint at either end of the rocker, or the coupler removed as a rod), energy
//! conservation with springs, constraint residual after every update.

#[path = "support/rk4.rs"]
mod rk4;

use ridegym_core::multibody::{BodyDef, BodyId, GROUND, Joint, Mat3, Model, ModelBuilder, Vec3};
use rk4::rk4_step;
use std::f64::consts::PI;

const G: f64 = 9.81;
// Crank-rocker (Grashof: a + b < c + d, crank shortest).
const A: f64 = 0.2; // crank
const B: f64 = 0.7; // coupler
const C: f64 = 0.5; // rocker
const D: f64 = 0.6; // ground pivots O2 = 0, O4 = (D, 0, 0)

/// Freudenstein: K1 cos t4 - K2 cos t2 + K3 = cos(t2 - t4), solved for the open branch
/// (coupler-rocker joint above the ground line); returns (t3, t4) absolute.
fn freudenstein(t2: f64) -> (f64, f64) {
    let k1 = D / A;
    let k2 = D / C;
    let k3 = (A * A - B * B + C * C + D * D) / (2.0 * A * C);
    // (cos t2 - K1) cos t4 + sin t2 sin t4 = K3 - K2 cos t2
    let p = t2.cos() - k1;
    let q = t2.sin();
    let r = k3 - k2 * t2.cos();
    let t4 = q.atan2(p) + (r / (p * p + q * q).sqrt()).acos();
    let bx = D + C * t4.cos() - A * t2.cos();
    let by = C * t4.sin() - A * t2.sin();
    (by.atan2(bx), t4)
}

fn bar(mass: f64, len: f64) -> (f64, Vec3, Mat3) {
    // slender bar about its CG, axis x along the bar (small polar term keeps J definite)
    let i = mass * len * len / 12.0;
    let e = 1e-4 * mass;
    (
        mass,
        Vec3::new(len / 2.0, 0.0, 0.0),
        Mat3::from_diagonal(&Vec3::new(e, i, i + e)),
    )
}

fn body(name: &str, parent: Option<BodyId>, at: Vec3, mass: f64, len: f64) -> BodyDef {
    let (m, com, j) = bar(mass, len);
    BodyDef {
        placement: at,
        mass: m,
        com,
        inertia: j,
        ..BodyDef::new(name, parent, Joint::Revolute { axis: Vec3::z() })
    }
}

const M2: f64 = 1.0;
const M3: f64 = 2.0;
const M4: f64 = 1.5;

/// Cut at the coupler-rocker joint: crank, coupler on crank, rocker on ground; z = [t2, t3 - t2, t4].
fn model_cut_at_b(t2: f64, coupler_mass: f64) -> Model {
    let mut b = ModelBuilder::new(Vec3::new(0.0, -G, 0.0));
    let crank = b
        .add_body(body("crank", GROUND, Vec3::zeros(), M2, A))
        .unwrap();
    let coupler = b
        .add_body(body(
            "coupler",
            Some(crank),
            Vec3::new(A, 0.0, 0.0),
            coupler_mass,
            B,
        ))
        .unwrap();
    let rocker = b
        .add_body(body("rocker", GROUND, Vec3::new(D, 0.0, 0.0), M4, C))
        .unwrap();
    b.add_point_constraint(
        Some(coupler),
        Vec3::new(B, 0.0, 0.0),
        Some(rocker),
        Vec3::new(C, 0.0, 0.0),
    )
    .unwrap();
    b.prefer_independent(crank, 0).unwrap();
    let (t3, t4) = freudenstein(t2);
    // deliberately rough initial guess for the dependent angles
    b.build(&[t2, t3 - t2 + 0.05, t4 - 0.05]).unwrap()
}

/// Cut at the rocker's ground pivot: crank, coupler, rocker on coupler (its frame from the
/// coupler joint towards O4); z = [t2, t3 - t2, t4 + pi - t3].
fn model_cut_at_o4(t2: f64) -> Model {
    let mut b = ModelBuilder::new(Vec3::new(0.0, -G, 0.0));
    let crank = b
        .add_body(body("crank", GROUND, Vec3::zeros(), M2, A))
        .unwrap();
    let coupler = b
        .add_body(body("coupler", Some(crank), Vec3::new(A, 0.0, 0.0), M3, B))
        .unwrap();
    let rocker = b
        .add_body(body("rocker", Some(coupler), Vec3::new(B, 0.0, 0.0), M4, C))
        .unwrap();
    b.add_point_constraint(
        Some(rocker),
        Vec3::new(C, 0.0, 0.0),
        GROUND,
        Vec3::new(D, 0.0, 0.0),
    )
    .unwrap();
    b.prefer_independent(crank, 0).unwrap();
    let (t3, t4) = freudenstein(t2);
    b.build(&[t2, t3 - t2 - 0.03, t4 + PI - t3 + 0.04]).unwrap()
}

/// Coupler removed as a rod between the crank tip and the rocker tip; z = [t2, t4].
fn model_rod(t2: f64) -> Model {
    let mut b = ModelBuilder::new(Vec3::new(0.0, -G, 0.0));
    let crank = b
        .add_body(body("crank", GROUND, Vec3::zeros(), M2, A))
        .unwrap();
    let rocker = b
        .add_body(body("rocker", GROUND, Vec3::new(D, 0.0, 0.0), M4, C))
        .unwrap();
    b.add_distance_constraint(
        Some(crank),
        Vec3::new(A, 0.0, 0.0),
        Some(rocker),
        Vec3::new(C, 0.0, 0.0),
        Some(B),
    )
    .unwrap();
    b.prefer_independent(crank, 0).unwrap();
    let (_, t4) = freudenstein(t2);
    b.build(&[t2, t4 + 0.1]).unwrap()
}

fn wrap(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

/// Dependent angles solved by Newton-Raphson equal Freudenstein's closed form over a full
/// crank revolution, for a cut joint (planar point constraint: its out-of-plane equation is
/// detected as redundant) and for a removed rod.
#[test]
fn fourbar_dependent_positions_equal_freudenstein() {
    let mut cut = model_cut_at_b(0.3, M3);
    let mut rod = model_rod(0.3);
    assert_eq!(cut.n_independent(), 1);
    assert_eq!(cut.independent(), &[0]);
    assert_eq!(cut.n_constraint_equations(), 3);
    assert_eq!(rod.independent(), &[0]);
    for i in 0..73 {
        let t2 = 0.3 + 2.0 * PI * i as f64 / 72.0;
        let (t3, t4) = freudenstein(t2);
        cut.update(&[t2], &[0.0]).unwrap();
        rod.update(&[t2], &[0.0]).unwrap();
        let z = cut.coordinates();
        // NR converges to |Phi| < 1e-12 m; angle error = residual / lever arm (~0.5 m).
        assert!(wrap(z[0] + z[1] - t3).abs() < 1e-9, "t3 at t2={t2}");
        assert!(wrap(z[2] - t4).abs() < 1e-9, "t4 at t2={t2}");
        assert!(
            wrap(rod.coordinates()[1] - t4).abs() < 1e-9,
            "rod t4 at t2={t2}"
        );
        assert!(cut.constraint_residual() < 1e-10);
        assert!(rod.constraint_residual() < 1e-10);
    }
}

/// Cutting the loop at the coupler-rocker joint or at the rocker's ground pivot gives the
/// same motion over 2 s (same ODE in the crank angle: only NR tolerance and roundoff differ).
#[test]
fn fourbar_same_motion_whichever_joint_is_cut() {
    let t2 = 0.3;
    let mut ma = model_cut_at_b(t2, M3);
    let mut mb = model_cut_at_o4(t2);
    let (mut qa, mut va) = ([t2], [4.0]);
    let (mut qb, mut vb) = ([t2], [4.0]);
    let h = 1e-3;
    let mut worst = 0.0_f64;
    let mut check = |m: &Model| {
        assert!(
            m.constraint_residual() < 1e-10,
            "residual {}",
            m.constraint_residual()
        )
    };
    for _ in 0..2000 {
        rk4_step(&mut ma, &mut qa, &mut va, h, &mut check);
        rk4_step(&mut mb, &mut qb, &mut vb, h, &mut check);
        worst = worst
            .max((qa[0] - qb[0]).abs())
            .max((va[0] - vb[0]).abs() * 1e-1);
        // rocker angle from both
        ma.update(&qa, &va).unwrap();
        mb.update(&qb, &vb).unwrap();
        let za = ma.coordinates();
        let zb = mb.coordinates();
        let t4b = zb[0] + zb[1] + zb[2] - PI;
        assert!(wrap(za[2] - t4b).abs() < 1e-8);
    }
    eprintln!("four-bar cut at B vs cut at O4: max difference {worst:e}");
    assert!(worst < 1e-8, "{worst}");
}

/// A massless coupler removed as a rod gives the same motion as a massless coupler body
/// closed by a cut joint.
#[test]
fn fourbar_rod_equals_cut_joint_with_massless_coupler() {
    let t2 = 1.0;
    let mut ma = model_cut_at_b(t2, 0.0);
    let mut mc = model_rod(t2);
    let (mut qa, mut va) = ([t2], [-3.0]);
    let (mut qc, mut vc) = ([t2], [-3.0]);
    let mut worst = 0.0_f64;
    for _ in 0..2000 {
        rk4_step(&mut ma, &mut qa, &mut va, 1e-3, &mut |_| {});
        rk4_step(&mut mc, &mut qc, &mut vc, 1e-3, &mut |_| {});
        worst = worst.max((qa[0] - qc[0]).abs());
    }
    eprintln!("four-bar rod vs cut joint: max difference {worst:e}");
    assert!(worst < 1e-8, "{worst}");
}

/// Closed loop with a torsion spring on the crank and a preloaded point spring from the
/// ground to the coupler, no damping: energy drift < 1e-6 of the energy exchanged over 10 s
/// at 1 ms RK4, constraint residual < 1e-10 after every update.
#[test]
fn fourbar_with_springs_conserves_energy() {
    let mut b = ModelBuilder::new(Vec3::new(0.0, -G, 0.0));
    let crank = b
        .add_body(body("crank", GROUND, Vec3::zeros(), M2, A))
        .unwrap();
    let coupler = b
        .add_body(body("coupler", Some(crank), Vec3::new(A, 0.0, 0.0), M3, B))
        .unwrap();
    let rocker = b
        .add_body(body("rocker", GROUND, Vec3::new(D, 0.0, 0.0), M4, C))
        .unwrap();
    b.add_point_constraint(
        Some(coupler),
        Vec3::new(B, 0.0, 0.0),
        Some(rocker),
        Vec3::new(C, 0.0, 0.0),
    )
    .unwrap();
    b.add_joint_spring_damper(crank, 0, 3.0, 0.0, 0.5, 0.7)
        .unwrap();
    b.add_point_spring_damper(
        GROUND,
        Vec3::new(0.2, -0.4, 0.05),
        Some(coupler),
        Vec3::new(0.35, 0.0, 0.0),
        80.0,
        0.0,
        0.5,
        5.0,
    )
    .unwrap();
    b.prefer_independent(crank, 0).unwrap();
    let (t3, t4) = freudenstein(0.3);
    let mut m = b.build(&[0.3, t3 - 0.3, t4]).unwrap();
    let (mut q, mut v) = ([0.3], [6.0]);
    m.update(&q, &v).unwrap();
    let e0 = m.kinetic_energy() + m.potential_energy();
    let mut err = 0.0_f64;
    let mut kmax = 0.0_f64;
    let mut check = |m: &Model| {
        assert!(
            m.constraint_residual() < 1e-10,
            "residual {}",
            m.constraint_residual()
        )
    };
    for _ in 0..10_000 {
        rk4_step(&mut m, &mut q, &mut v, 1e-3, &mut check);
        m.update(&q, &v).unwrap();
        err = err.max((m.kinetic_energy() + m.potential_energy() - e0).abs());
        kmax = kmax.max(m.kinetic_energy());
    }
    eprintln!(
        "four-bar with springs: relative energy drift {:e}",
        err / kmax
    );
    assert!(err / kmax < 1e-6, "{}", err / kmax);
}
