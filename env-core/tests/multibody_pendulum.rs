//! Simple and double pendulum against closed forms; RK4 energy conservation and its h^4 order.

#[path = "support/rk4.rs"]
mod rk4;

use ridegym_core::multibody::{BodyDef, BodyId, GROUND, Joint, Mat3, Model, ModelBuilder, Vec3};
use rk4::rk4_step;

const G: f64 = 9.81;

/// Tiny deterministic generator (xorshift64*) for random states, in [lo, hi).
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

/// Point-mass pendulum of length l swinging about the global y axis.
fn simple_pendulum(l: f64, m: f64) -> (Model, BodyId) {
    let mut b = ModelBuilder::new(Vec3::new(0.0, 0.0, -G));
    let p = b
        .add_body(BodyDef {
            mass: m,
            com: Vec3::new(0.0, 0.0, -l),
            ..BodyDef::new("bob", GROUND, Joint::Revolute { axis: Vec3::y() })
        })
        .unwrap();
    (b.build(&[0.0]).unwrap(), p)
}

/// Complete elliptic integral of the first kind K(k) by the arithmetic-geometric mean.
fn ellip_k(k: f64) -> f64 {
    let (mut a, mut b) = (1.0, (1.0 - k * k).sqrt());
    for _ in 0..40 {
        let an = 0.5 * (a + b);
        b = (a * b).sqrt();
        a = an;
    }
    std::f64::consts::PI / (2.0 * a)
}

/// theta'' of a point-mass pendulum is -g/L sin(theta) at any state (velocity does not enter).
#[test]
fn simple_pendulum_acceleration_equals_closed_form() {
    let l = 0.8;
    let (mut model, _) = simple_pendulum(l, 2.5);
    let mut acc = [0.0];
    for &(th, om) in &[
        (0.0, 0.0),
        (0.3, 1.0),
        (-1.2, -3.0),
        (2.9, 0.5),
        (-3.1, 7.0),
    ] {
        model.update(&[th], &[om]).unwrap();
        model.accelerations(&mut acc).unwrap();
        let exact = -G / l * f64::sin(th);
        // Roundoff of a handful of operations on O(10) numbers.
        assert!(
            (acc[0] - exact).abs() < 1e-12,
            "theta={th}: {} vs {exact}",
            acc[0]
        );
    }
}

/// Measured period from downward zero crossings of theta, linearly interpolated: at theta = 0
/// theta'' = 0, so the interpolation error is O(h^3) and far below the tolerance.
fn measure_period(l: f64, amp: f64, h: f64, periods: usize) -> f64 {
    let (mut model, _) = simple_pendulum(l, 1.0);
    let mut q = [amp];
    let mut v = [0.0];
    let mut t = 0.0;
    let mut crossings = Vec::new();
    while crossings.len() < periods + 1 {
        let q0 = q[0];
        rk4_step(&mut model, &mut q, &mut v, h, &mut |_| {});
        t += h;
        if q0 > 0.0 && q[0] <= 0.0 {
            crossings.push(t - h + h * q0 / (q0 - q[0]));
        }
    }
    (crossings[periods] - crossings[0]) / periods as f64
}

/// Small-amplitude period equals 2 pi sqrt(L/g) (1 + theta0^2/16) and a large-amplitude one
/// the exact elliptic-integral period 4 sqrt(L/g) K(sin(theta0/2)).
#[test]
fn simple_pendulum_period_matches_exact_values() {
    let l = 1.3;
    let w0 = (G / l).sqrt();
    // theta0 = 0.01: next term of the series is 11/3072 theta0^4 ~ 4e-11 relative.
    let small = measure_period(l, 0.01, 1e-3, 5);
    let t_small = 2.0 * std::f64::consts::PI / w0 * (1.0 + 0.01_f64.powi(2) / 16.0);
    // RK4 phase error at h w0 = 2.7e-3 is ~ (h w0)^4 / 120 per radian: ~1e-12.
    assert!(
        ((small - t_small) / t_small).abs() < 1e-9,
        "{small} vs {t_small}"
    );
    let amp = 2.0;
    eprintln!(
        "small-amplitude period error {:e}",
        (small - t_small) / t_small
    );
    let big = measure_period(l, amp, 1e-3, 3);
    let t_big = 4.0 / w0 * ellip_k((amp / 2.0).sin());
    eprintln!("large-amplitude period error {:e}", (big - t_big) / t_big);
    assert!(((big - t_big) / t_big).abs() < 1e-9, "{big} vs {t_big}");
}

/// Double pendulum of two rigid bodies on parallel revolute joints (y axis), the second placed
/// at the tip of the first; relative angle for the second joint.
struct Dp {
    m1: f64,
    m2: f64,
    l1: f64,
    c1: f64,
    c2: f64,
    i1: f64,
    i2: f64,
}

fn double_pendulum(p: &Dp) -> Model {
    let mut b = ModelBuilder::new(Vec3::new(0.0, 0.0, -G));
    // Products of inertia off the joint axis: they must not change planar motion.
    let j1 = Mat3::new(0.7, 0.05, 0.02, 0.05, p.i1, -0.03, 0.02, -0.03, 0.4);
    let j2 = Mat3::new(0.2, 0.01, 0.0, 0.01, p.i2, 0.02, 0.0, 0.02, 0.3);
    let a = b
        .add_body(BodyDef {
            mass: p.m1,
            com: Vec3::new(0.0, 0.0, -p.c1),
            inertia: j1,
            ..BodyDef::new("upper", GROUND, Joint::Revolute { axis: Vec3::y() })
        })
        .unwrap();
    b.add_body(BodyDef {
        placement: Vec3::new(0.0, 0.0, -p.l1),
        mass: p.m2,
        com: Vec3::new(0.0, 0.0, -p.c2),
        inertia: j2,
        ..BodyDef::new(
            "lower",
            Some(a),
            Joint::Revolute {
                axis: Vec3::y() * 3.0,
            },
        )
    })
    .unwrap();
    b.build(&[0.0, 0.0]).unwrap()
}

/// Lagrange's equations in absolute angles t1, t2 (from the downward vertical, about +y):
/// returns (t1'', t2'').
fn dp_closed_form(p: &Dp, t1: f64, t2: f64, w1: f64, w2: f64) -> (f64, f64) {
    let a11 = p.m1 * p.c1 * p.c1 + p.i1 + p.m2 * p.l1 * p.l1;
    let a22 = p.m2 * p.c2 * p.c2 + p.i2;
    let a12 = p.m2 * p.l1 * p.c2;
    let dl = t1 - t2;
    let (s, c) = dl.sin_cos();
    let r1 = -a12 * s * w2 * w2 - (p.m1 * p.c1 + p.m2 * p.l1) * G * t1.sin();
    let r2 = a12 * s * w1 * w1 - p.m2 * p.c2 * G * t2.sin();
    let det = a11 * a22 - a12 * a12 * c * c;
    (
        (r1 * a22 - a12 * c * r2) / det,
        (a11 * r2 - a12 * c * r1) / det,
    )
}

const DP: Dp = Dp {
    m1: 1.7,
    m2: 0.9,
    l1: 0.6,
    c1: 0.35,
    c2: 0.4,
    i1: 0.031,
    i2: 0.012,
};

/// Engine accelerations equal the closed-form Lagrange equations at random states.
#[test]
fn double_pendulum_accelerations_equal_lagrange() {
    let mut model = double_pendulum(&DP);
    let mut rng = Rng(0x1234_5678_9abc_def1);
    let mut acc = [0.0; 2];
    for _ in 0..200 {
        let (t1, p2) = (rng.uniform(-3.1, 3.1), rng.uniform(-3.1, 3.1));
        let (w1, wp2) = (rng.uniform(-6.0, 6.0), rng.uniform(-6.0, 6.0));
        model.update(&[t1, p2], &[w1, wp2]).unwrap();
        model.accelerations(&mut acc).unwrap();
        let (e1, e2) = dp_closed_form(&DP, t1, t1 + p2, w1, w1 + wp2);
        // Accelerations are O(100) rad/s^2; 1e-10 leaves room for the ill-conditioned 2x2
        // solve near det -> small while still catching any modelling error.
        assert!((acc[0] - e1).abs() < 1e-10, "{} vs {e1}", acc[0]);
        assert!(
            (acc[0] + acc[1] - e2).abs() < 1e-10,
            "{} vs {e2}",
            acc[0] + acc[1]
        );
    }
}

fn energy(m: &Model) -> f64 {
    m.kinetic_energy() + m.potential_energy()
}

/// Max |E - E0| over a run of `t_end` s with step h, and the max kinetic energy (the energy
/// exchanged, used as the scale of relative drift because E0 depends on the datum).
fn dp_energy_error(h: f64, t_end: f64) -> (f64, f64) {
    let mut model = double_pendulum(&DP);
    let mut q = [1.0, -0.5];
    let mut v = [0.0, 1.5];
    model.update(&q, &v).unwrap();
    let e0 = energy(&model);
    let mut err = 0.0_f64;
    let mut kmax = 0.0_f64;
    let steps = (t_end / h).round() as usize;
    for _ in 0..steps {
        rk4_step(&mut model, &mut q, &mut v, h, &mut |_| {});
        model.update(&q, &v).unwrap();
        err = err.max((energy(&model) - e0).abs());
        kmax = kmax.max(model.kinetic_energy());
    }
    (err, kmax)
}

/// With no damping, total energy drifts less than 1e-6 (relative to the energy exchanged)
/// over 10 s at 1 ms RK4.
#[test]
fn double_pendulum_energy_conserved_over_10_s() {
    let (err, scale) = dp_energy_error(1e-3, 10.0);
    eprintln!("double pendulum: relative energy drift {:e}", err / scale);
    assert!(err / scale < 1e-6, "relative drift {}", err / scale);
}

/// RK4 energy error falls about 2^4 = 16x per halving of the step (ratio in [12, 20]).
#[test]
fn double_pendulum_rk4_energy_error_order_four() {
    let (e1, _) = dp_energy_error(0.02, 2.0);
    let (e2, _) = dp_energy_error(0.01, 2.0);
    let ratio = e1 / e2;
    eprintln!("double pendulum: RK4 energy error ratio {ratio} ({e1:e}, {e2:e})");
    assert!(
        (12.0..=20.0).contains(&ratio),
        "ratio {ratio} ({e1:e}, {e2:e})"
    );
}
