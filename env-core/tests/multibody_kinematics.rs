//! A branched tree with every joint type: velocities, joint-column rates and accelerations
//! against finite differences; the recursive mass matrix against a brute-force assembly;
//! kinetic energy; momentum of a free-floating system; R_z of a closed loop.

use nalgebra::{DMatrix, Unit};
use ridegym_core::multibody::{
    BodyDef, BodyId, GROUND, Joint, Mat3, Model, ModelBuilder, Rot3, Vec3,
};

struct Rng(u64);
impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
        lo + (hi - lo) * (x as f64 / (1u64 << 53) as f64)
    }
}

fn spd(d: [f64; 3], off: [f64; 3]) -> Mat3 {
    Mat3::new(
        d[0], off[0], off[1], off[0], d[1], off[2], off[1], off[2], d[2],
    )
}

/// The rod of [`closed_loop`]: its endpoints on bodies 0 and 5 (body frames, m).
fn closed_loop_rod() -> (Vec3, Vec3) {
    (Vec3::new(0.0, 0.3, 0.0), Vec3::new(0.2, 0.0, 0.0))
}

/// The tree of `defs` closed by a rod from body 0 to body 5 and a cut ball joint from body 4
/// to body 6, built at z = 0.1.
fn closed_loop(defs: Vec<BodyDef>) -> Model {
    let mut b = ModelBuilder::new(Vec3::new(0.0, 0.0, -9.81));
    for d in defs {
        b.add_body(d).unwrap();
    }
    let (pa, pb) = closed_loop_rod();
    b.add_distance_constraint(Some(BodyId(0)), pa, Some(BodyId(5)), pb, None)
        .unwrap();
    b.add_point_constraint(
        Some(BodyId(4)),
        Vec3::new(0.0, 0.0, 0.2),
        Some(BodyId(6)),
        Vec3::zeros(),
    )
    .unwrap();
    let n = b.n_coords();
    b.build(&vec![0.1; n]).unwrap()
}

/// Updates `m` to its independent coordinates moved by up to 0.05 and rates in [-1, 1]
/// (random, from `seed`); returns them.
fn perturbed_update(m: &mut Model, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng(seed);
    let zi: Vec<f64> = m
        .independent()
        .iter()
        .map(|&k| m.coordinates()[k] + rng.uniform(-0.05, 0.05))
        .collect();
    let vi: Vec<f64> = (0..m.n_independent())
        .map(|_| rng.uniform(-1.0, 1.0))
        .collect();
    m.update(&zi, &vi).unwrap();
    (zi, vi)
}

/// With a floating base the dynamics form the reduced mass matrix's root block apart (fixed
/// 6x6 products), with a spherical base (3 root coordinates) by the plain indexed entries;
/// either way the tree's `R_z^T M R_z` equals the brute-force product to round-off (the bound
/// as in tests/vehicle.rs).
#[test]
fn reduced_mass_matrix_by_tree_with_and_without_the_split_root_block() {
    for (base, split) in [(Joint::Floating, true), (Joint::Spherical, false)] {
        let mut defs = tree_defs();
        defs[0].joint = base;
        let mut m = closed_loop(defs);
        assert_eq!(m.reduced_mass_root_split(), split);
        perturbed_update(&mut m, 21);
        let (tree, brute) = (m.reduced_mass_matrix_by_tree(), m.reduced_mass_matrix());
        let rel = (&tree - &brute).norm() / brute.norm();
        assert!(rel < 1e-12, "{base:?}: {rel:e}");
    }
}

/// The body definitions, kept to compute reference quantities independently of the engine.
fn tree_defs() -> Vec<BodyDef> {
    let rot = |ax: Vec3, a: f64| Rot3::from_axis_angle(&Unit::new_normalize(ax), a);
    vec![
        BodyDef {
            placement: Vec3::new(0.1, -0.2, 0.3),
            placement_rotation: rot(Vec3::new(0.2, 1.0, -0.3), 0.4),
            mass: 5.0,
            com: Vec3::new(0.05, 0.02, -0.03),
            inertia: spd([0.5, 0.7, 0.9], [0.02, -0.01, 0.03]),
            ..BodyDef::new("base", GROUND, Joint::Floating)
        },
        BodyDef {
            placement: Vec3::new(0.3, 0.1, -0.2),
            placement_rotation: rot(Vec3::new(1.0, 0.0, 0.5), -0.3),
            mass: 1.2,
            com: Vec3::new(0.2, 0.0, 0.01),
            inertia: spd([0.01, 0.05, 0.06], [0.001, 0.0, -0.002]),
            ..BodyDef::new(
                "arm1",
                Some(BodyId(0)),
                Joint::Revolute {
                    axis: Vec3::new(1.0, 1.0, 0.3),
                },
            )
        },
        BodyDef {
            placement: Vec3::new(0.4, 0.0, 0.0),
            mass: 0.8,
            com: Vec3::new(0.15, 0.03, 0.0),
            inertia: spd([0.004, 0.02, 0.021], [0.0005, 0.0, 0.0]),
            ..BodyDef::new("arm2", Some(BodyId(1)), Joint::Spherical)
        },
        BodyDef {
            placement: Vec3::new(-0.2, 0.3, 0.1),
            mass: 0.0, // massless intermediate link
            ..BodyDef::new(
                "slider",
                Some(BodyId(0)),
                Joint::Prismatic {
                    axis: Vec3::new(0.0, 0.2, 1.0),
                },
            )
        },
        BodyDef {
            placement: Vec3::new(0.0, 0.1, 0.05),
            placement_rotation: rot(Vec3::new(0.0, 0.0, 1.0), 0.8),
            mass: 0.6,
            com: Vec3::new(0.01, 0.02, 0.03),
            inertia: spd([0.003, 0.004, 0.005], [0.0, 0.0001, 0.0]),
            ..BodyDef::new("pod", Some(BodyId(3)), Joint::Fixed)
        },
        BodyDef {
            placement: Vec3::new(0.3, 0.0, 0.05),
            mass: 0.5,
            com: Vec3::new(0.1, 0.0, 0.0),
            inertia: spd([0.001, 0.004, 0.004], [0.0, 0.0, 0.0]),
            ..BodyDef::new(
                "arm3",
                Some(BodyId(2)),
                Joint::Revolute {
                    axis: Vec3::new(0.0, 0.0, 1.0),
                },
            )
        },
        BodyDef {
            placement: Vec3::new(0.0, 0.0, 0.2),
            mass: 0.4,
            com: Vec3::new(0.0, 0.05, 0.0),
            inertia: spd([0.002, 0.001, 0.002], [0.0, 0.0, 0.0]),
            ..BodyDef::new("free", Some(BodyId(4)), Joint::Floating)
        },
    ]
}

fn tree(gravity: Vec3) -> (Model, Vec<BodyDef>) {
    let defs = tree_defs();
    let mut b = ModelBuilder::new(gravity);
    for d in &defs {
        b.add_body(d.clone()).unwrap();
    }
    let n = b.n_coords();
    (b.build(&vec![0.0; n]).unwrap(), defs)
}

fn random_state(rng: &mut Rng, n: usize) -> (Vec<f64>, Vec<f64>) {
    // angles kept away from the Cardan singularity b = +-90 deg
    let z = (0..n).map(|_| rng.uniform(-0.8, 0.8)).collect();
    let v = (0..n).map(|_| rng.uniform(-2.0, 2.0)).collect();
    (z, v)
}

fn at(m: &mut Model, z: &[f64], v: &[f64]) {
    m.update(z, v).unwrap();
}

fn axpy(z: &[f64], t: f64, v: &[f64]) -> Vec<f64> {
    z.iter().zip(v).map(|(a, b)| a + t * b).collect()
}

fn vee(s: &Mat3) -> Vec3 {
    Vec3::new(
        s[(2, 1)] - s[(1, 2)],
        s[(0, 2)] - s[(2, 0)],
        s[(1, 0)] - s[(0, 1)],
    ) * 0.5
}

/// Point velocities and angular velocities from Z = T R_d z' equal central differences of
/// positions and rotations along z + t z'. h = 1e-6: truncation ~h^2 = 1e-12, roundoff
/// ~1e-16/1e-6 = 1e-10, so 1e-8 is tight but safe.
#[test]
fn velocities_match_finite_differences_of_positions() {
    let (mut m, defs) = tree(Vec3::zeros());
    let n = m.n_coords();
    let mut rng = Rng(77);
    let h = 1e-6;
    for _ in 0..20 {
        let (z, v) = random_state(&mut rng, n);
        let zero = vec![0.0; n];
        let mut pos = Vec::new();
        for s in [1.0, -1.0] {
            at(&mut m, &axpy(&z, s * h, &v), &zero);
            pos.push(
                (0..defs.len())
                    .map(|i| {
                        (
                            m.point_position(BodyId(i), defs[i].com),
                            m.body_rotation(BodyId(i)).into_inner(),
                        )
                    })
                    .collect::<Vec<_>>(),
            );
        }
        at(&mut m, &z, &v);
        for i in 0..defs.len() {
            let b = BodyId(i);
            let vfd = (pos[0][i].0 - pos[1][i].0) / (2.0 * h);
            assert!(
                (m.point_velocity(b, defs[i].com) - vfd).norm() < 1e-8,
                "body {i}"
            );
            let rdot = (pos[0][i].1 - pos[1][i].1) / (2.0 * h);
            let wfd = vee(&(rdot * m.body_rotation(b).into_inner().transpose()));
            assert!((m.angular_velocity(b) - wfd).norm() < 1e-8, "body {i} w");
        }
    }
}

/// d_i = b'_i z'_i (analytic, per joint type incl. Cardan angles) equals the central
/// difference of the joint columns b_k along the motion, sum_k (b_k(z+hz') - b_k(z-hz'))/2h z'_k.
#[test]
fn joint_velocity_products_match_finite_differences_of_columns() {
    let (mut m, defs) = tree(Vec3::zeros());
    let n = m.n_coords();
    let mut rng = Rng(99);
    let h = 1e-6;
    for _ in 0..20 {
        let (z, v) = random_state(&mut rng, n);
        let zero = vec![0.0; n];
        at(&mut m, &axpy(&z, h, &v), &zero);
        let bp: Vec<_> = (0..n).map(|k| m.joint_column(k)).collect();
        at(&mut m, &axpy(&z, -h, &v), &zero);
        let bm: Vec<_> = (0..n).map(|k| m.joint_column(k)).collect();
        at(&mut m, &z, &v);
        for i in 0..defs.len() {
            let b = BodyId(i);
            let nq = defs[i].joint.n_coords();
            let mut dfd = nalgebra::Vector6::zeros();
            for k in 0..nq {
                let c = m.coord_index(b, k);
                dfd += (bp[c] - bm[c]) / (2.0 * h) * v[c];
            }
            let d = m.joint_velocity_product(b);
            assert!(
                (d - dfd).norm() < 1e-7 * (1.0 + d.norm()),
                "body {i}: {d} vs {dfd}"
            );
        }
    }
}

/// Point and angular accelerations after accelerations() equal central differences of the
/// velocities along z(t) = z + t z' + t^2/2 z'', z'(t) = z' + t z''.
#[test]
fn accelerations_match_finite_differences_of_velocities() {
    let (mut m, defs) = tree(Vec3::new(0.0, 0.0, -9.81));
    let n = m.n_coords();
    let mut rng = Rng(5);
    let h = 1e-6;
    for _ in 0..10 {
        let (z, v) = random_state(&mut rng, n);
        at(&mut m, &z, &v);
        let mut acc = vec![0.0; n];
        m.accelerations(&mut acc).unwrap();
        assert_eq!(&acc[..], m.full_accelerations());
        let a_pt: Vec<_> = (0..defs.len())
            .map(|i| m.point_acceleration(BodyId(i), defs[i].com))
            .collect();
        let a_w: Vec<_> = (0..defs.len())
            .map(|i| m.angular_acceleration(BodyId(i)))
            .collect();
        let mut vel = Vec::new();
        for s in [1.0, -1.0] {
            let t = s * h;
            let zt: Vec<f64> = (0..n)
                .map(|k| z[k] + t * v[k] + 0.5 * t * t * acc[k])
                .collect();
            let vt = axpy(&v, t, &acc);
            at(&mut m, &zt, &vt);
            vel.push(
                (0..defs.len())
                    .map(|i| {
                        (
                            m.point_velocity(BodyId(i), defs[i].com),
                            m.angular_velocity(BodyId(i)),
                        )
                    })
                    .collect::<Vec<_>>(),
            );
        }
        for i in 0..defs.len() {
            let afd = (vel[0][i].0 - vel[1][i].0) / (2.0 * h);
            let wfd = (vel[0][i].1 - vel[1][i].1) / (2.0 * h);
            assert!(
                (a_pt[i] - afd).norm() < 1e-6 * (1.0 + afd.norm()),
                "body {i}"
            );
            assert!(
                (a_w[i] - wfd).norm() < 1e-6 * (1.0 + wfd.norm()),
                "body {i} w"
            );
        }
    }
}

/// Brute force: M = sum_i m_i Jv_i^T Jv_i + Jw_i^T J_g,i Jw_i with the body Jacobians read as
/// velocities at unit coordinate rates (checked against finite differences above).
fn brute_mass(m: &mut Model, defs: &[BodyDef], z: &[f64]) -> DMatrix<f64> {
    let n = m.n_coords();
    let mut jv = vec![DMatrix::zeros(3, n); defs.len()];
    let mut jw = vec![DMatrix::zeros(3, n); defs.len()];
    for k in 0..n {
        let mut e = vec![0.0; n];
        e[k] = 1.0;
        at(m, z, &e);
        for i in 0..defs.len() {
            let v = m.point_velocity(BodyId(i), defs[i].com);
            let w = m.angular_velocity(BodyId(i));
            for r in 0..3 {
                jv[i][(r, k)] = v[r];
                jw[i][(r, k)] = w[r];
            }
        }
    }
    let mut out = DMatrix::zeros(n, n);
    for i in 0..defs.len() {
        let a = m.body_rotation(BodyId(i)).into_inner();
        let jg = a * defs[i].inertia * a.transpose();
        let jgd = DMatrix::from_iterator(3, 3, jg.iter().cloned());
        out += jv[i].transpose() * &jv[i] * defs[i].mass + jw[i].transpose() * jgd * &jw[i];
    }
    out
}

/// The recursive M equals the brute-force assembly to 1e-12 relative, is symmetric and
/// positive definite; 1/2 z'^T M z' equals the sum of body kinetic energies.
#[test]
fn mass_matrix_equals_brute_force_and_kinetic_energy() {
    let (mut m, defs) = tree(Vec3::zeros());
    let n = m.n_coords();
    let mut rng = Rng(31);
    for _ in 0..10 {
        let (z, v) = random_state(&mut rng, n);
        let mb = brute_mass(&mut m, &defs, &z);
        at(&mut m, &z, &v);
        let mm = m.mass_matrix();
        let scale = mm.abs().max();
        assert!(
            (&mm - &mb).abs().max() < 1e-12 * scale,
            "diff {}",
            (&mm - &mb).abs().max()
        );
        assert_eq!(mm, mm.transpose());
        assert!(mm.clone().cholesky().is_some(), "not positive definite");
        let vv = DMatrix::from_column_slice(n, 1, &v);
        let t_quad = 0.5 * (vv.transpose() * &mm * &vv)[(0, 0)];
        // independent sum over bodies from the definitions
        let mut t_sum = 0.0;
        for i in 0..defs.len() {
            let b = BodyId(i);
            let a = m.body_rotation(b).into_inner();
            let w = m.angular_velocity(b);
            let vg = m.point_velocity(b, defs[i].com);
            t_sum += 0.5 * defs[i].mass * vg.norm_squared()
                + 0.5 * w.dot(&(a * defs[i].inertia * a.transpose() * w));
        }
        assert!(
            (t_quad - t_sum).abs() < 1e-12 * t_sum,
            "{t_quad} vs {t_sum}"
        );
        assert!((m.kinetic_energy() - t_sum).abs() < 1e-12 * t_sum);
    }
}

/// Free-floating tree, no gravity, internal springs: linear and angular momentum conserved
/// to 1e-9 relative over 1 s of RK4. RK4 in joint coordinates does not conserve momentum
/// exactly (momentum is not linear in z'); its error falls as h^4 (measured: 2.8e-6 at 1 ms
/// over 2 s, 16x less per halving), so the step is 0.1 ms, where it is ~1e-10.
#[test]
fn free_floating_tree_conserves_momentum() {
    let defs = tree_defs();
    let mut b = ModelBuilder::new(Vec3::zeros());
    for d in &defs {
        b.add_body(d.clone()).unwrap();
    }
    b.add_joint_spring_damper(BodyId(1), 0, 2.0, 0.0, 0.1, 0.0)
        .unwrap();
    b.add_joint_spring_damper(BodyId(3), 0, 50.0, 0.0, 0.0, 1.0)
        .unwrap();
    b.add_point_spring_damper(
        Some(BodyId(0)),
        Vec3::new(0.0, 0.2, 0.0),
        Some(BodyId(5)),
        Vec3::new(0.1, 0.0, 0.0),
        20.0,
        0.0,
        0.3,
        0.0,
    )
    .unwrap();
    let n = b.n_coords();
    let mut m = b.build(&vec![0.0; n]).unwrap();
    let mut rng = Rng(2024);
    let mut q: Vec<f64> = (0..n).map(|_| rng.uniform(-0.3, 0.3)).collect();
    let mut v: Vec<f64> = (0..n).map(|_| rng.uniform(-0.5, 0.5)).collect();
    m.update(&q, &v).unwrap();
    let p0 = m.linear_momentum();
    let h0 = m.angular_momentum(Vec3::new(0.3, -0.1, 0.2));
    let h = 1e-4;
    let mut acc = vec![0.0; n];
    for _ in 0..((1.0 / h) as usize) {
        let mut kq: Vec<Vec<f64>> = Vec::new();
        let mut kv: Vec<Vec<f64>> = Vec::new();
        for s in 0..4 {
            let c = [0.0, 0.5, 0.5, 1.0][s] * h;
            let (qs, vs) = if s == 0 {
                (q.clone(), v.clone())
            } else {
                (axpy(&q, c, &kq[s - 1]), axpy(&v, c, &kv[s - 1]))
            };
            m.update(&qs, &vs).unwrap();
            m.accelerations(&mut acc).unwrap();
            kq.push(vs);
            kv.push(acc.clone());
        }
        for i in 0..n {
            q[i] += h / 6.0 * (kq[0][i] + 2.0 * kq[1][i] + 2.0 * kq[2][i] + kq[3][i]);
            v[i] += h / 6.0 * (kv[0][i] + 2.0 * kv[1][i] + 2.0 * kv[2][i] + kv[3][i]);
        }
    }
    m.update(&q, &v).unwrap();
    let p1 = m.linear_momentum();
    let h1 = m.angular_momentum(Vec3::new(0.3, -0.1, 0.2));
    eprintln!(
        "momentum drift: linear {:e}, angular {:e}",
        (p1 - p0).norm() / p0.norm(),
        (h1 - h0).norm() / h0.norm()
    );
    assert!((p1 - p0).norm() < 1e-9 * p0.norm());
    assert!((h1 - h0).norm() < 1e-9 * h0.norm());
}

/// At random states of the free-floating tree with internal springs and joint torques, the
/// accelerations give zero momentum rates: sum m a_g = 0 and sum (g x m a_g + J_g w' +
/// w x J_g w) = 0 (about the origin), relative to the sum of the magnitudes of the terms.
#[test]
fn free_floating_tree_momentum_rates_vanish() {
    let defs = tree_defs();
    let mut b = ModelBuilder::new(Vec3::zeros());
    for d in &defs {
        b.add_body(d.clone()).unwrap();
    }
    b.add_joint_spring_damper(BodyId(2), 1, 7.0, 0.3, 0.1, 0.2)
        .unwrap();
    b.add_point_spring_damper(
        Some(BodyId(6)),
        Vec3::new(0.0, 0.2, 0.0),
        Some(BodyId(1)),
        Vec3::new(0.1, 0.0, 0.0),
        20.0,
        1.5,
        0.3,
        4.0,
    )
    .unwrap();
    let n = b.n_coords();
    let mut m = b.build(&vec![0.0; n]).unwrap();
    let mut rng = Rng(4242);
    let mut acc = vec![0.0; n];
    for _ in 0..20 {
        let (z, v) = random_state(&mut rng, n);
        m.update(&z, &v).unwrap();
        // an internal torque pair through a joint drive
        m.apply_joint_force(m.coord_index(BodyId(5), 0), 3.0);
        m.accelerations(&mut acc).unwrap();
        let (mut pdot, mut hdot) = (Vec3::zeros(), Vec3::zeros());
        let (mut ps, mut hs) = (0.0, 0.0);
        for i in 0..defs.len() {
            let bi = BodyId(i);
            let g = m.point_position(bi, defs[i].com);
            let a = m.body_rotation(bi).into_inner();
            let jg = a * defs[i].inertia * a.transpose();
            let w = m.angular_velocity(bi);
            let fa = m.point_acceleration(bi, defs[i].com) * defs[i].mass;
            let t = g.cross(&fa) + jg * m.angular_acceleration(bi) + w.cross(&(jg * w));
            pdot += fa;
            hdot += t;
            ps += fa.norm();
            hs += t.norm();
        }
        assert!(pdot.norm() < 1e-12 * ps, "{pdot}");
        assert!(hdot.norm() < 1e-12 * hs, "{hdot}");
    }
}

/// Closed loop (tree plus a rod and a cut ball joint): z' = R_z z'_i satisfies the velocity
/// constraints (central differences of the rod length and the joint gap along z + t z'
/// vanish), and 1/2 z'_i^T (R_z^T M R_z) z'_i equals the kinetic energy.
#[test]
fn closed_loop_velocity_transform_is_consistent() {
    let (pa, pb) = closed_loop_rod();
    let mut m = closed_loop(tree_defs());
    let n = m.n_coords();
    assert_eq!(m.n_independent(), n - 4);
    let ni = m.n_independent();
    let (zi, vi) = perturbed_update(&mut m, 8);
    assert!(m.constraint_residual() < 1e-10);
    let z = m.coordinates().to_vec();
    let v = m.velocities().to_vec();
    let len =
        |m: &Model| (m.point_position(BodyId(5), pb) - m.point_position(BodyId(0), pa)).norm();
    let gap = |m: &Model| {
        m.point_position(BodyId(6), Vec3::zeros())
            - m.point_position(BodyId(4), Vec3::new(0.0, 0.0, 0.2))
    };
    let h = 1e-6;
    let mut probe = m.clone();
    let mut vals = Vec::new();
    for s in [1.0, -1.0] {
        // set the full configuration directly: all coordinates through an open copy
        let defs2 = tree_defs();
        let mut ob = ModelBuilder::new(Vec3::zeros());
        for d in &defs2 {
            ob.add_body(d.clone()).unwrap();
        }
        let mut open = ob.build(&vec![0.0; n]).unwrap();
        open.update(&axpy(&z, s * h, &v), &vec![0.0; n]).unwrap();
        vals.push((len(&open), gap(&open)));
    }
    assert!(((vals[0].0 - vals[1].0) / (2.0 * h)).abs() < 1e-8);
    assert!(((vals[0].1 - vals[1].1) / (2.0 * h)).norm() < 1e-8);
    probe.update(&zi, &vi).unwrap();
    let mr = probe.reduced_mass_matrix();
    assert_eq!(mr.nrows(), ni);
    // the factorisation reads only the structural envelope: nothing non-zero outside it
    assert_eq!(probe.reduced_mass_envelope_excess(), 0.0);
    assert!((&mr - mr.transpose()).abs().max() < 1e-14 * mr.abs().max());
    // The dynamics accumulate it by the tree with the loop bodies' equivalent columns (here
    // a rod and a cut ball joint across branches): equal to the brute-force product to
    // round-off (the bound as in tests/vehicle.rs).
    let tree = probe.reduced_mass_matrix_by_tree();
    let rel = (&tree - &mr).norm() / mr.norm();
    assert!(rel < 1e-12, "{rel:e}");
    assert!(mr.clone().cholesky().is_some());
    let vv = DMatrix::from_column_slice(ni, 1, &vi);
    let t = 0.5 * (vv.transpose() * &mr * &vv)[(0, 0)];
    assert!(
        (t - probe.kinetic_energy()).abs() < 1e-12 * t,
        "{t} vs {}",
        probe.kinetic_energy()
    );
}
