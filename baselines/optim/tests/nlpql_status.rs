//! NLPQL's status codes, typed errors, multipliers and multistart on small problems whose
//! answers are known in closed form.

use nalgebra::DMatrix;
use ridegym_optim::OptimError;
use ridegym_optim::nlpql::{NlpProblem, NlpqlOptions, NlpqlStatus, solve, solve_multistart};

const INF: f64 = f64::INFINITY;

/// An analytic gradient.
type GradFn = fn(&[f64], &mut [f64]);

/// A problem from closures; derivatives by finite differences unless given.
struct Closure<F, G> {
    n: usize,
    n_ineq: usize,
    n_eq: usize,
    lower: Vec<f64>,
    upper: Vec<f64>,
    f: F,
    g: G,
    grad: Option<GradFn>,
}

impl<F: Fn(&[f64]) -> f64, G: Fn(&[f64], &mut [f64])> NlpProblem for Closure<F, G> {
    fn dim(&self) -> usize {
        self.n
    }
    fn n_ineq(&self) -> usize {
        self.n_ineq
    }
    fn n_eq(&self) -> usize {
        self.n_eq
    }
    fn objective(&self, x: &[f64]) -> f64 {
        (self.f)(x)
    }
    fn constraints(&self, x: &[f64], g: &mut [f64]) {
        (self.g)(x, g)
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lower.clone(), self.upper.clone())
    }
    fn gradient(&self, x: &[f64], out: &mut [f64]) -> bool {
        match self.grad {
            Some(d) => {
                d(x, out);
                true
            }
            None => false,
        }
    }
    fn constraint_jacobian(&self, _x: &[f64], _out: &mut DMatrix<f64>) -> bool {
        false
    }
}

fn no_constraints(_: &[f64], _: &mut [f64]) {}

// x1 + x2 >= 3 cannot hold in the box [0, 1]^2 (the largest x1 + x2 is 2).
#[test]
fn linear_constraint_out_of_the_box_is_infeasible() {
    let p = Closure {
        n: 2,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![0.0; 2],
        upper: vec![1.0; 2],
        f: |x: &[f64]| x[0] * x[0] + x[1] * x[1],
        g: |x: &[f64], g: &mut [f64]| g[0] = x[0] + x[1] - 3.0,
        grad: None,
    };
    let r = solve(&p, &[0.5, 0.5], &NlpqlOptions::default()).expect("runs");
    assert_eq!(r.status, NlpqlStatus::Infeasible);
    // It stops where the violation is smallest, the corner (1, 1) with violation 1.
    assert!(
        (r.x[0] - 1.0).abs() < 1e-6 && (r.x[1] - 1.0).abs() < 1e-6,
        "{:?}",
        r.x
    );
    assert!((r.max_violation - 1.0).abs() < 1e-6);
    assert!(r.history.iter().any(|h| h.elastic));
}

// The unit disc and the half-plane x1 + x2 >= 3 do not meet (the disc reaches only sqrt 2).
#[test]
fn disjoint_nonlinear_constraints_are_infeasible() {
    let p = Closure {
        n: 2,
        n_ineq: 2,
        n_eq: 0,
        lower: vec![-5.0; 2],
        upper: vec![5.0; 2],
        f: |x: &[f64]| (x[0] - 2.0).powi(2) + x[1] * x[1],
        g: |x: &[f64], g: &mut [f64]| {
            g[0] = 1.0 - x[0] * x[0] - x[1] * x[1];
            g[1] = x[0] + x[1] - 3.0;
        },
        grad: None,
    };
    let r = solve(&p, &[0.0, 0.0], &NlpqlOptions::default()).expect("runs");
    assert_eq!(r.status, NlpqlStatus::Infeasible, "{r:?}");
    assert!(r.max_violation > 0.5);
    assert!(r.x.iter().all(|v| v.is_finite()) && r.f.is_finite());
}

// x1 + x2 = 1 and x1 + x2 = 2 contradict each other: the first elastic QP already has
// delta = 1 as its only solution.
#[test]
fn contradictory_equalities_are_infeasible() {
    let p = Closure {
        n: 2,
        n_ineq: 0,
        n_eq: 2,
        lower: vec![-INF; 2],
        upper: vec![INF; 2],
        f: |x: &[f64]| x[0] * x[0] + x[1] * x[1],
        g: |x: &[f64], g: &mut [f64]| {
            g[0] = x[0] + x[1] - 1.0;
            g[1] = x[0] + x[1] - 2.0;
        },
        grad: None,
    };
    let r = solve(&p, &[0.0, 0.0], &NlpqlOptions::default()).expect("runs");
    assert_eq!(r.status, NlpqlStatus::Infeasible);
}

// min -x1 - 2 x2 is unbounded below on R^2 but fine in the box [0, 10]^2: the corner (10, 10),
// f = -30.
#[test]
fn linear_objective_in_a_box_reaches_the_corner() {
    let p = Closure {
        n: 2,
        n_ineq: 0,
        n_eq: 0,
        lower: vec![0.0; 2],
        upper: vec![10.0; 2],
        f: |x: &[f64]| -x[0] - 2.0 * x[1],
        g: no_constraints,
        grad: Some(|_, d| {
            d[0] = -1.0;
            d[1] = -2.0;
        }),
    };
    let r = solve(&p, &[1.0, 1.0], &NlpqlOptions::default()).expect("runs");
    assert_eq!(r.status, NlpqlStatus::Converged);
    assert!(
        (r.x[0] - 10.0).abs() < 1e-9 && (r.x[1] - 10.0).abs() < 1e-9,
        "{:?}",
        r.x
    );
    assert!((r.f + 30.0).abs() < 1e-8);
    // Bound multipliers equal minus the gradient at the upper corner.
    assert!((r.upper_bound_multipliers[0] - 1.0).abs() < 1e-7);
    assert!((r.upper_bound_multipliers[1] - 2.0).abs() < 1e-7);
}

// Without bounds the same objective has no minimum: the Unbounded status, finite output.
#[test]
fn unbounded_without_bounds_is_reported() {
    let p = Closure {
        n: 2,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![-INF; 2],
        upper: vec![INF; 2],
        f: |x: &[f64]| -x[0] - 2.0 * x[1],
        g: |x: &[f64], g: &mut [f64]| g[0] = x[0] - x[1],
        grad: None,
    };
    let options = NlpqlOptions {
        f_unbounded: -1e12,
        ..NlpqlOptions::default()
    };
    let r = solve(&p, &[0.0, 0.0], &options).expect("runs");
    assert_eq!(r.status, NlpqlStatus::Unbounded);
    assert!(r.f < -1e12 && r.f.is_finite());
}

#[test]
fn lower_above_upper_is_an_error() {
    let p = Closure {
        n: 2,
        n_ineq: 0,
        n_eq: 0,
        lower: vec![0.0, 2.0],
        upper: vec![1.0, 1.0],
        f: |x: &[f64]| x[0] + x[1],
        g: no_constraints,
        grad: None,
    };
    let e = solve(&p, &[0.5, 1.5], &NlpqlOptions::default()).unwrap_err();
    assert_eq!(
        e,
        OptimError::InvalidVariableBounds {
            index: 1,
            lower: 2.0,
            upper: 1.0
        }
    );
    assert!(matches!(
        solve_multistart(&p, &[vec![0.5, 1.5]], &NlpqlOptions::default()),
        Err(OptimError::InvalidVariableBounds { index: 1, .. })
    ));
}

#[test]
fn bad_inputs_are_typed_errors() {
    let p = Closure {
        n: 2,
        n_ineq: 0,
        n_eq: 0,
        lower: vec![f64::NAN, 0.0],
        upper: vec![1.0, 1.0],
        f: |x: &[f64]| x[0] + x[1],
        g: no_constraints,
        grad: None,
    };
    let o = NlpqlOptions::default();
    assert!(matches!(
        solve(&p, &[0.5, 0.5], &o),
        Err(OptimError::InvalidVariableBounds { index: 0, .. })
    ));
    let p = Closure {
        lower: vec![0.0; 2],
        ..p
    };
    assert_eq!(
        solve(&p, &[0.5], &o).unwrap_err(),
        OptimError::DimensionMismatch {
            what: "start point".into(),
            expected: 2,
            got: 1
        }
    );
    assert!(matches!(
        solve(&p, &[0.5, f64::NAN], &o),
        Err(OptimError::NonFiniteStart { index: 1, .. })
    ));
    assert!(matches!(
        solve(&p, &[f64::INFINITY, 0.0], &o),
        Err(OptimError::NonFiniteStart { index: 0, .. })
    ));
    let bad = NlpqlOptions {
        tol: 0.0,
        ..NlpqlOptions::default()
    };
    assert!(matches!(
        solve(&p, &[0.5, 0.5], &bad),
        Err(OptimError::InvalidOption { name, .. }) if name == "tol"
    ));
    assert_eq!(
        solve_multistart(&p, &[], &o).unwrap_err(),
        OptimError::NoStarts
    );
    let short = Closure {
        upper: vec![1.0],
        ..p
    };
    assert!(matches!(
        solve(&short, &[0.5, 0.5], &o),
        Err(OptimError::DimensionMismatch { what, .. }) if what == "upper bounds"
    ));
}

// An objective that is NaN at the start is an error, not a NaN optimum.
#[test]
fn non_finite_objective_at_start_is_an_error() {
    let p = Closure {
        n: 1,
        n_ineq: 0,
        n_eq: 0,
        lower: vec![-INF],
        upper: vec![INF],
        f: |x: &[f64]| (x[0] - 1.0).sqrt(),
        g: no_constraints,
        grad: None,
    };
    assert_eq!(
        solve(&p, &[0.0], &NlpqlOptions::default()).unwrap_err(),
        OptimError::NonFiniteAtStart { what: "objective" }
    );
}

// f(x) = (x - 3)^2 with a gradient that turns NaN for x > 1: the first step (B = I, d = 6)
// overshoots to f(6) = 9 = f(0), the quadratic interpolation lands on x = 3, f = 0, where the
// gradient is NaN: status NonFiniteValue and the last finite iterate x = 0, f = 9.
#[test]
fn non_finite_gradient_keeps_the_last_finite_iterate() {
    let p = Closure {
        n: 1,
        n_ineq: 0,
        n_eq: 0,
        lower: vec![-INF],
        upper: vec![INF],
        f: |x: &[f64]| (x[0] - 3.0).powi(2),
        g: no_constraints,
        grad: Some(|x, d| {
            d[0] = if x[0] > 1.0 {
                f64::NAN
            } else {
                2.0 * (x[0] - 3.0)
            }
        }),
    };
    let r = solve(&p, &[0.0], &NlpqlOptions::default()).expect("runs");
    assert_eq!(r.status, NlpqlStatus::NonFiniteValue);
    assert_eq!(r.x, vec![0.0]);
    assert_eq!(r.f, 9.0);
}

// An objective that is NaN beyond x = 2 (min -x there): the line search backs off the NaN
// region, and whatever the status, the returned point is finite and not beyond 2.
#[test]
fn nan_region_is_backtracked_out_of() {
    let p = Closure {
        n: 1,
        n_ineq: 0,
        n_eq: 0,
        lower: vec![-INF],
        upper: vec![INF],
        f: |x: &[f64]| if x[0] > 2.0 { f64::NAN } else { -x[0] },
        g: no_constraints,
        grad: Some(|_, d| d[0] = -1.0),
    };
    let r = solve(
        &p,
        &[0.0],
        &NlpqlOptions {
            max_iter: 50,
            ..NlpqlOptions::default()
        },
    )
    .expect("runs");
    assert_ne!(r.status, NlpqlStatus::Converged);
    assert!(
        r.f.is_finite() && r.x[0].is_finite() && r.x[0] <= 2.0,
        "{r:?}"
    );
    assert!(r.history.iter().all(|h| h.f.is_finite()));
}

// A variable with lower == upper is held there: HS035 with x3 fixed at its optimal 4/9 keeps
// the optimum (4/3, 7/9, 4/9), f = 1/9 (Hock & Schittkowski 1981).
#[test]
fn fixed_variable_is_held() {
    let p = Closure {
        n: 3,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![0.0, 0.0, 4.0 / 9.0],
        upper: vec![INF, INF, 4.0 / 9.0],
        f: |x: &[f64]| {
            9.0 - 8.0 * x[0] - 6.0 * x[1] - 4.0 * x[2]
                + 2.0 * x[0] * x[0]
                + 2.0 * x[1] * x[1]
                + x[2] * x[2]
                + 2.0 * x[0] * x[1]
                + 2.0 * x[0] * x[2]
        },
        g: |x: &[f64], g: &mut [f64]| g[0] = 3.0 - x[0] - x[1] - 2.0 * x[2],
        grad: None,
    };
    let r = solve(&p, &[0.5, 0.5, 0.5], &NlpqlOptions::default()).expect("runs");
    assert_eq!(r.status, NlpqlStatus::Converged);
    assert_eq!(r.x[2], 4.0 / 9.0);
    assert!((r.x[0] - 4.0 / 3.0).abs() < 1e-6 && (r.x[1] - 7.0 / 9.0).abs() < 1e-6);
    assert!((r.f - 1.0 / 9.0).abs() < 1e-9);
}

// A two-well f = (x^2 - 1)^2 + 0.3 x on [-2, 2]: local minima near -1.04 (global) and 0.96,
// the stationary points being the roots of f' = 4x (x^2 - 1) + 0.3, found here by bisection.
// A NaN start is an error in its slot and does not spoil the others.
#[test]
fn multistart_picks_the_global_well() {
    let p = Closure {
        n: 1,
        n_ineq: 0,
        n_eq: 0,
        lower: vec![-2.0],
        upper: vec![2.0],
        f: |x: &[f64]| (x[0] * x[0] - 1.0).powi(2) + 0.3 * x[0],
        g: no_constraints,
        grad: Some(|x, d| d[0] = 4.0 * x[0] * (x[0] * x[0] - 1.0) + 0.3),
    };
    let fp = |x: f64| 4.0 * x * (x * x - 1.0) + 0.3;
    let bisect = |mut a: f64, mut b: f64| {
        for _ in 0..200 {
            let c = 0.5 * (a + b);
            if (fp(a) < 0.0) == (fp(c) < 0.0) {
                a = c
            } else {
                b = c
            }
        }
        0.5 * (a + b)
    };
    let left = bisect(-2.0, -0.5);
    let right = bisect(0.5, 2.0);
    let starts = vec![vec![1.5], vec![f64::NAN], vec![-1.5], vec![0.8]];
    let ms = solve_multistart(&p, &starts, &NlpqlOptions::default()).expect("runs");
    assert!(matches!(
        ms.results[1],
        Err(OptimError::NonFiniteStart { .. })
    ));
    let x_of = |i: usize| ms.results[i].as_ref().expect("ok").x[0];
    assert!((x_of(0) - right).abs() < 1e-7, "{} vs {right}", x_of(0));
    assert!((x_of(2) - left).abs() < 1e-7, "{} vs {left}", x_of(2));
    assert_eq!(ms.best, Some(2));
    assert!((ms.best().expect("best").x[0] - left).abs() < 1e-7);
}

// HS071's multipliers against Ipopt's published tutorial output (Ipopt's L = f + lambda^T g,
// ours L = f - u^T g, so u = -lambda): lambda = (-0.5522937, 0.1614686), z_L[0] = 1.087871.
#[test]
fn hs071_multipliers_match_ipopt() {
    let p = Closure {
        n: 4,
        n_ineq: 1,
        n_eq: 1,
        lower: vec![1.0; 4],
        upper: vec![5.0; 4],
        f: |x: &[f64]| x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2],
        g: |x: &[f64], g: &mut [f64]| {
            g[0] = x[0] * x[1] * x[2] * x[3] - 25.0;
            g[1] = x.iter().map(|v| v * v).sum::<f64>() - 40.0;
        },
        grad: None,
    };
    let options = NlpqlOptions {
        fd: ridegym_optim::nlpql::FiniteDiff::Central,
        tol: 1e-8,
        ..NlpqlOptions::default()
    };
    let r = solve(&p, &[1.0, 5.0, 5.0, 1.0], &options).expect("runs");
    assert_eq!(r.status, NlpqlStatus::Converged);
    // 7 printed digits; central differences (gradient error ~1e-10) do not move them.
    assert!(
        (r.multipliers[0] - 0.5522937).abs() < 1e-6,
        "{:?}",
        r.multipliers
    );
    assert!(
        (r.multipliers[1] + 0.1614686).abs() < 1e-6,
        "{:?}",
        r.multipliers
    );
    assert!((r.lower_bound_multipliers[0] - 1.087871).abs() < 1e-5);
    assert_eq!(r.active_inequalities, vec![0]);
}

// HS076's multipliers by hand at x* = (3, 23, 0, 6)/11: grad f = (-5, -10, 14, -5)/11 equals
// u1 grad g1 + lambda_3 e_3 with grad g1 = -(1, 2, 1, 1), so u1 = 5/11, lambda_3 = 19/11, the
// other two constraints being inactive.
#[test]
fn hs076_multipliers_by_hand() {
    let p = Closure {
        n: 4,
        n_ineq: 3,
        n_eq: 0,
        lower: vec![0.0; 4],
        upper: vec![INF; 4],
        f: |x: &[f64]| {
            x[0] * x[0] + 0.5 * x[1] * x[1] + x[2] * x[2] + 0.5 * x[3] * x[3] - x[0] * x[2]
                + x[2] * x[3]
                - x[0]
                - 3.0 * x[1]
                + x[2]
                - x[3]
        },
        g: |x: &[f64], g: &mut [f64]| {
            g[0] = 5.0 - x[0] - 2.0 * x[1] - x[2] - x[3];
            g[1] = 4.0 - 3.0 * x[0] - x[1] - 2.0 * x[2] + x[3];
            g[2] = x[1] + 4.0 * x[2] - 1.5;
        },
        grad: None,
    };
    let r = solve(&p, &[0.5; 4], &NlpqlOptions::default()).expect("runs");
    assert_eq!(r.status, NlpqlStatus::Converged);
    // Forward differences (default) are exact to rounding here up to O(h) curvature terms:
    // 1e-6 covers their sqrt(eps) ~ 1.5e-8 relative error times the Hessian scale.
    assert!(
        (r.multipliers[0] - 5.0 / 11.0).abs() < 1e-6,
        "{:?}",
        r.multipliers
    );
    assert!(r.multipliers[1].abs() < 1e-6 && r.multipliers[2].abs() < 1e-6);
    assert!((r.lower_bound_multipliers[2] - 19.0 / 11.0).abs() < 1e-6);
    assert_eq!(r.active_inequalities, vec![0]);
}

// max_iter = 2 on HS006 (which needs more): MaxIterations, two steps, three records.
#[test]
fn iteration_limit_is_reported() {
    let p = Closure {
        n: 2,
        n_ineq: 0,
        n_eq: 1,
        lower: vec![-INF; 2],
        upper: vec![INF; 2],
        f: |x: &[f64]| (1.0 - x[0]).powi(2),
        g: |x: &[f64], g: &mut [f64]| g[0] = 10.0 * (x[1] - x[0] * x[0]),
        grad: None,
    };
    let r = solve(
        &p,
        &[-1.2, 1.0],
        &NlpqlOptions {
            max_iter: 2,
            ..NlpqlOptions::default()
        },
    )
    .expect("runs");
    assert_eq!(r.status, NlpqlStatus::MaxIterations);
    assert_eq!(r.iterations, 2);
    assert_eq!(r.history.len(), 3);
    assert_eq!(r.history.last().expect("last").x, r.x);
    assert!(r.n_function_evals >= 3);
}
