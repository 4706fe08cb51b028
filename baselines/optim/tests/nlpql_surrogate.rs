//! NLPQL on the paper's use case: a quadratic response surface in 3 variables (front
//! suspension stiffness k_f [N m/rad], front and rear damping c_f, c_r [N s/m]) with the box
//! bounds of Algorithm 1 and one inequality `0.053 - z_c(x) >= 0` [m].

use nalgebra::{DMatrix, Matrix3, Vector3};
use ridegym_optim::nlpql::{
    FiniteDiff, NlpProblem, NlpqlOptions, NlpqlStatus, solve, solve_multistart,
};

/// Box of Algorithm 1: 4400 <= k_f <= 5300 N m/rad, 3400 <= c_f <= 5400 N s/m,
/// 5800 <= c_r <= 9000 N s/m.
const LOWER: [f64; 3] = [4400.0, 3400.0, 5800.0];
const UPPER: [f64; 3] = [5300.0, 5400.0, 9000.0];
/// Displacement limit z_0 + epsilon = 0.05 + 0.003 m.
const Z_LIMIT: f64 = 0.053;

/// `a(xi) = a0 + b^T xi + xi^T Q xi` (mean acceleration peak, m/s^2) and
/// `z_c(xi) = z0 + e^T xi + xi^T R xi` (mean displacement peak, m) in the scaled factors
/// `xi = (2 x - (lower + upper)) / (upper - lower)` in [-1, 1], as an RSM fit gives them.
#[derive(Clone)]
struct Surrogate {
    a0: f64,
    b: Vector3<f64>,
    q: Matrix3<f64>,
    z0: f64,
    e: Vector3<f64>,
    r: Matrix3<f64>,
    /// Optimise over the physical x (true) or the scaled xi (false).
    physical: bool,
    /// Whether to report the analytic derivatives.
    analytic: bool,
}

impl Surrogate {
    fn half_range(i: usize) -> f64 {
        0.5 * (UPPER[i] - LOWER[i])
    }
    fn xi(&self, x: &[f64]) -> Vector3<f64> {
        if self.physical {
            Vector3::from_fn(|i, _| (x[i] - 0.5 * (LOWER[i] + UPPER[i])) / Self::half_range(i))
        } else {
            Vector3::new(x[0], x[1], x[2])
        }
    }
    fn to_x(&self, xi: &Vector3<f64>) -> Vec<f64> {
        if self.physical {
            (0..3)
                .map(|i| 0.5 * (LOWER[i] + UPPER[i]) + xi[i] * Self::half_range(i))
                .collect()
        } else {
            xi.iter().copied().collect()
        }
    }
    /// d xi_i / d x_i.
    fn chain(&self, i: usize) -> f64 {
        if self.physical {
            1.0 / Self::half_range(i)
        } else {
            1.0
        }
    }
    fn a(&self, xi: &Vector3<f64>) -> f64 {
        self.a0 + self.b.dot(xi) + xi.dot(&(self.q * xi))
    }
    fn z(&self, xi: &Vector3<f64>) -> f64 {
        self.z0 + self.e.dot(xi) + xi.dot(&(self.r * xi))
    }
}

impl NlpProblem for Surrogate {
    fn dim(&self) -> usize {
        3
    }
    fn n_ineq(&self) -> usize {
        1
    }
    fn n_eq(&self) -> usize {
        0
    }
    fn objective(&self, x: &[f64]) -> f64 {
        self.a(&self.xi(x))
    }
    fn constraints(&self, x: &[f64], g: &mut [f64]) {
        g[0] = Z_LIMIT - self.z(&self.xi(x));
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        if self.physical {
            (LOWER.to_vec(), UPPER.to_vec())
        } else {
            (vec![-1.0; 3], vec![1.0; 3])
        }
    }
    fn gradient(&self, x: &[f64], out: &mut [f64]) -> bool {
        let xi = self.xi(x);
        let d = self.b + (self.q + self.q.transpose()) * xi;
        for i in 0..3 {
            out[i] = d[i] * self.chain(i);
        }
        self.analytic
    }
    fn constraint_jacobian(&self, x: &[f64], out: &mut DMatrix<f64>) -> bool {
        let xi = self.xi(x);
        let d = self.e + (self.r + self.r.transpose()) * xi;
        for i in 0..3 {
            out[(0, i)] = -d[i] * self.chain(i);
        }
        self.analytic
    }
}

/// A convex surrogate built backwards from its KKT point: with Q, R positive definite the
/// KKT conditions are sufficient, so `xi_star` is the unique global optimum. At xi_star the
/// displacement constraint is active with multiplier `mu` and c_r sits at its upper bound with
/// multiplier `lambda` (both in the scaled variables):
/// `grad a(xi*) + mu grad z(xi*) + lambda e_3 = 0`, `z(xi*) = 0.053`.
struct Constructed {
    surrogate: Surrogate,
    xi_star: Vector3<f64>,
    mu: f64,
    lambda: f64,
}

fn constructed(physical: bool, analytic: bool) -> Constructed {
    let xi_star = Vector3::new(0.2, -0.3, 1.0);
    let mu = 20.0;
    let lambda = 0.05;
    let q = Matrix3::new(0.08, 0.01, 0.0, 0.01, 0.05, 0.005, 0.0, 0.005, 0.03);
    let r = Matrix3::from_diagonal(&Vector3::new(5e-4, 8e-4, 2e-4));
    let e = Vector3::new(-2e-3, -4e-3, -1e-3);
    let z0 = Z_LIMIT - e.dot(&xi_star) - xi_star.dot(&(r * xi_star));
    let grad_z = e + 2.0 * r * xi_star;
    let b = -2.0 * q * xi_star - mu * grad_z - lambda * Vector3::new(0.0, 0.0, 1.0);
    Constructed {
        surrogate: Surrogate {
            a0: 1.5,
            b,
            q,
            z0,
            e,
            r,
            physical,
            analytic,
        },
        xi_star,
        mu,
        lambda,
    }
}

fn corners_and_centre(s: &Surrogate) -> Vec<Vec<f64>> {
    let mut starts = vec![s.to_x(&Vector3::zeros())];
    for k in 0..8 {
        let xi = Vector3::from_fn(|i, _| if k >> i & 1 == 1 { 0.9 } else { -0.9 });
        starts.push(s.to_x(&xi));
    }
    starts
}

// Scaled variables: the optimum is exact by construction, so the tolerance is the solver's
// own: 1e-8 in xi (KKT tolerance 1e-9 over curvatures of order 0.1) and 1e-10 in f.
#[test]
fn constructed_kkt_point_scaled_variables() {
    let c = constructed(false, true);
    let s = &c.surrogate;
    let r = solve(s, &s.to_x(&Vector3::zeros()), &NlpqlOptions::default()).expect("solve");
    assert_eq!(r.status, NlpqlStatus::Converged);
    let dx = (0..3)
        .map(|i| (r.x[i] - c.xi_star[i]).abs())
        .fold(0.0, f64::max);
    assert!(dx < 1e-8, "xi error {dx:e}: {:?}", r.x);
    assert!((r.f - s.a(&c.xi_star)).abs() < 1e-10);
    // Multipliers read from clarabel's duals match the ones the problem was built from.
    assert!(
        (r.multipliers[0] - c.mu).abs() < 1e-5 * c.mu,
        "mu {}",
        r.multipliers[0]
    );
    assert!(
        (r.upper_bound_multipliers[2] - c.lambda).abs() < 1e-6,
        "{:?}",
        r.upper_bound_multipliers
    );
    assert_eq!(r.active_inequalities, vec![0]);
}

// Physical units (x of order 1e3-1e4, gradients of order 1e-4), analytic and central
// differences, from the centre and 8 near-corner starts: the same optimum, to 1e-6 of each
// factor's range (xi error 2e-6) and 1e-9 in f. The stationarity test scales dL/dx_i by
// |x_i|, which makes it unit-independent (a bare ||grad L|| < 1e-9 would leave 1e-3 N s/m).
#[test]
fn constructed_kkt_point_physical_units() {
    for analytic in [true, false] {
        let c = constructed(true, analytic);
        let s = &c.surrogate;
        let options = NlpqlOptions {
            fd: FiniteDiff::Central,
            ..NlpqlOptions::default()
        };
        let ms = solve_multistart(s, &corners_and_centre(s), &options).expect("multistart");
        let best = ms.best().expect("a feasible result");
        let x_star = s.to_x(&c.xi_star);
        for (i, res) in ms.results.iter().enumerate() {
            let res = res.as_ref().expect("run");
            assert_eq!(res.status, NlpqlStatus::Converged, "start {i}");
            for k in 0..3 {
                let tol = 1e-6 * (UPPER[k] - LOWER[k]);
                assert!(
                    (res.x[k] - x_star[k]).abs() < tol,
                    "start {i}: {:?} vs {x_star:?}",
                    res.x
                );
            }
            assert!((res.f - s.a(&c.xi_star)).abs() < 1e-9);
        }
        // The constraint multiplier does not depend on the variables' units.
        assert!(
            (best.multipliers[0] - c.mu).abs() < 1e-4 * c.mu,
            "mu {}",
            best.multipliers[0]
        );
        assert!(best.constraints[0].abs() < 1e-9);
    }
}

/// A nonconvex surrogate (Q indefinite), whose unconstrained minimum over the box (a corner)
/// violates the displacement limit.
fn nonconvex() -> Surrogate {
    Surrogate {
        a0: 1.2,
        b: Vector3::new(-0.10, 0.05, -0.08),
        q: Matrix3::new(0.06, 0.03, 0.0, 0.03, -0.04, 0.01, 0.0, 0.01, 0.05),
        z0: 0.052,
        e: Vector3::new(0.004, -0.003, 0.002),
        r: Matrix3::new(5e-4, 0.0, -1.5e-4, 0.0, 3e-4, 0.0, -1.5e-4, 0.0, 4e-4),
        physical: true,
        analytic: true,
    }
}

// Against a 201^3 grid over the box (spacing h = 0.01 in xi). No feasible grid point may beat
// the NLPQL optimum (beyond rounding, 1e-12). Conversely a feasible grid point lies within half
// a grid diagonal of the optimum (the feasible set is full-dimensional there), so the grid
// minimum exceeds f* by at most L h sqrt(3) / 2 with L the largest |grad a| over the box;
// xi itself is not compared with the grid point since a is flat along the constraint surface.
#[test]
fn nonconvex_surrogate_against_grid_search() {
    let s = nonconvex();
    let options = NlpqlOptions::default();
    let ms = solve_multistart(&s, &corners_and_centre(&s), &options).expect("multistart");
    let best = ms.best().expect("feasible").clone();
    assert_eq!(best.status, NlpqlStatus::Converged);
    let best_xi = s.xi(&best.x);

    let n = 201;
    let h = 2.0 / (n - 1) as f64;
    let mut grid_best = (f64::INFINITY, Vector3::zeros());
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let xi = Vector3::new(
                    -1.0 + i as f64 * h,
                    -1.0 + j as f64 * h,
                    -1.0 + k as f64 * h,
                );
                if s.z(&xi) <= Z_LIMIT {
                    let a = s.a(&xi);
                    if a < grid_best.0 {
                        grid_best = (a, xi);
                    }
                }
            }
        }
    }
    let corner_min = s.a(&Vector3::new(1.0, -1.0, 1.0));
    assert!(
        s.z(&Vector3::new(1.0, -1.0, 1.0)) > Z_LIMIT,
        "the constraint must matter"
    );
    assert!(corner_min < best.f);
    eprintln!(
        "nlpql f = {:.9} at xi = {best_xi:?}; grid f = {:.9} at {:?}",
        best.f, grid_best.0, grid_best.1
    );
    assert!(best.f <= grid_best.0 + 1e-12);
    // |grad a| <= |b| + 2 ||Q||_F sqrt(3) over the box |xi_i| <= 1.
    let lipschitz = s.b.norm() + 2.0 * s.q.norm() * 3f64.sqrt();
    assert!(grid_best.0 - best.f <= lipschitz * h * 3f64.sqrt() / 2.0);
    assert!(
        best.constraints[0].abs() < 1e-9,
        "constraint active: {}",
        best.constraints[0]
    );
    assert_eq!(best.active_inequalities, vec![0]);
}

// scipy's SLSQP on the same nonconvex surrogate in scaled variables (the `surrogate_nonconvex`
// entry of tests/data/slsqp_reference.json, written by tests/data/slsqp_reference.py from
// xi = 0): an independent SQP code, to 1e-6 in xi and f.
#[test]
fn nonconvex_surrogate_agrees_with_scipy_slsqp() {
    let mut s = nonconvex();
    s.physical = false;
    let text = include_str!("data/slsqp_reference.json");
    let at = text.find("\"surrogate_nonconvex\":").expect("entry");
    let xs = &text[at..];
    let open = xs.find("\"x\":").expect("x") + 4;
    let arr = &xs[open..];
    let (a, b) = (arr.find('[').expect("["), arr.find(']').expect("]"));
    let x_ref: Vec<f64> = arr[a + 1..b]
        .split(',')
        .map(|v| v.trim().parse().expect("num"))
        .collect();
    let fat = xs.find("\"f\":").expect("f") + 4;
    let fs = xs[fat..].trim_start();
    let f_ref: f64 = fs[..fs.find([',', '\n']).expect("end")]
        .trim()
        .parse()
        .expect("num");
    let r = solve(&s, &[0.0; 3], &NlpqlOptions::default()).expect("solve");
    assert_eq!(r.status, NlpqlStatus::Converged);
    for i in 0..3 {
        assert!((r.x[i] - x_ref[i]).abs() < 1e-6, "{:?} vs {x_ref:?}", r.x);
    }
    assert!((r.f - f_ref).abs() < 1e-6);
}
