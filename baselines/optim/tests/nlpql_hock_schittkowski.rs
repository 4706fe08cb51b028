//! NLPQL on Hock-Schittkowski problems against their published optima and against scipy's
//! SLSQP.
//!
//! Problems typed from W. Hock, K. Schittkowski, "Test Examples for Nonlinear Programming
//! Codes", Lecture Notes in Economics and Mathematical Systems 187, Springer 1981 (problem
//! numbers as there; inequalities g(x) >= 0). The published x* and f* are quoted with each
//! problem. The SLSQP optima come from `tests/data/slsqp_reference.json`, written by
//! `tests/data/slsqp_reference.py` (scipy.optimize SLSQP, see its header for how to rerun it).

use nalgebra::DMatrix;
use ridegym_optim::nlpql::{
    FiniteDiff, NlpProblem, NlpqlOptions, NlpqlResult, NlpqlStatus, STALL_STEPS, solve,
};

type Fun = fn(&[f64]) -> f64;
type VecFun = fn(&[f64], &mut [f64]);
type JacFun = fn(&[f64], &mut DMatrix<f64>);

/// One test problem with analytic derivatives and its published solution.
struct Hs {
    name: &'static str,
    n: usize,
    n_ineq: usize,
    n_eq: usize,
    lower: Vec<f64>,
    upper: Vec<f64>,
    x0: Vec<f64>,
    f: Fun,
    g: VecFun,
    df: VecFun,
    dg: JacFun,
    /// Published optimum (Hock & Schittkowski 1981).
    x_star: Vec<f64>,
    f_star: f64,
}

impl NlpProblem for Hs {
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
        (self.df)(x, out);
        true
    }
    fn constraint_jacobian(&self, x: &[f64], out: &mut DMatrix<f64>) -> bool {
        (self.dg)(x, out);
        true
    }
}

const INF: f64 = f64::INFINITY;

/// Linear inequality rows `c - a^T x >= 0` into g and their Jacobian.
fn linear_rows(rows: &[(f64, &[f64])], x: &[f64], g: &mut [f64], jac: Option<&mut DMatrix<f64>>) {
    for (j, (c, a)) in rows.iter().enumerate() {
        g[j] = c - a.iter().zip(x).map(|(a, x)| a * x).sum::<f64>();
    }
    if let Some(jac) = jac {
        for (j, (_, a)) in rows.iter().enumerate() {
            for (i, ai) in a.iter().enumerate() {
                jac[(j, i)] = -ai;
            }
        }
    }
}

/// HS006: min (1 - x1)^2 s.t. 10 (x2 - x1^2) = 0; x0 = (-1.2, 1); x* = (1, 1), f* = 0.
fn hs006() -> Hs {
    Hs {
        name: "hs006",
        n: 2,
        n_ineq: 0,
        n_eq: 1,
        lower: vec![-INF; 2],
        upper: vec![INF; 2],
        x0: vec![-1.2, 1.0],
        f: |x| (1.0 - x[0]).powi(2),
        g: |x, g| g[0] = 10.0 * (x[1] - x[0] * x[0]),
        df: |x, d| {
            d[0] = -2.0 * (1.0 - x[0]);
            d[1] = 0.0;
        },
        dg: |x, j| {
            j[(0, 0)] = -20.0 * x[0];
            j[(0, 1)] = 10.0;
        },
        x_star: vec![1.0, 1.0],
        f_star: 0.0,
    }
}

/// HS021: min 0.01 x1^2 + x2^2 - 100 s.t. 10 x1 - x2 - 10 >= 0, 2 <= x1 <= 50,
/// -50 <= x2 <= 50; x0 = (-1, -1) (outside the bounds); x* = (2, 0), f* = -99.96.
fn hs021() -> Hs {
    Hs {
        name: "hs021",
        n: 2,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![2.0, -50.0],
        upper: vec![50.0, 50.0],
        x0: vec![-1.0, -1.0],
        f: |x| 0.01 * x[0] * x[0] + x[1] * x[1] - 100.0,
        g: |x, g| g[0] = 10.0 * x[0] - x[1] - 10.0,
        df: |x, d| {
            d[0] = 0.02 * x[0];
            d[1] = 2.0 * x[1];
        },
        dg: |_, j| {
            j[(0, 0)] = 10.0;
            j[(0, 1)] = -1.0;
        },
        x_star: vec![2.0, 0.0],
        f_star: -99.96,
    }
}

/// HS023: min x1^2 + x2^2 s.t. x1 + x2 >= 1, x1^2 + x2^2 >= 1, 9 x1^2 + x2^2 >= 9,
/// x1^2 >= x2, x2^2 >= x1, -50 <= x <= 50; x0 = (3, 1); x* = (1, 1), f* = 2.
fn hs023() -> Hs {
    Hs {
        name: "hs023",
        n: 2,
        n_ineq: 5,
        n_eq: 0,
        lower: vec![-50.0; 2],
        upper: vec![50.0; 2],
        x0: vec![3.0, 1.0],
        f: |x| x[0] * x[0] + x[1] * x[1],
        g: |x, g| {
            g[0] = x[0] + x[1] - 1.0;
            g[1] = x[0] * x[0] + x[1] * x[1] - 1.0;
            g[2] = 9.0 * x[0] * x[0] + x[1] * x[1] - 9.0;
            g[3] = x[0] * x[0] - x[1];
            g[4] = x[1] * x[1] - x[0];
        },
        df: |x, d| {
            d[0] = 2.0 * x[0];
            d[1] = 2.0 * x[1];
        },
        dg: |x, j| {
            let rows = [
                [1.0, 1.0],
                [2.0 * x[0], 2.0 * x[1]],
                [18.0 * x[0], 2.0 * x[1]],
                [2.0 * x[0], -1.0],
                [-1.0, 2.0 * x[1]],
            ];
            for (r, row) in rows.iter().enumerate() {
                j[(r, 0)] = row[0];
                j[(r, 1)] = row[1];
            }
        },
        x_star: vec![1.0, 1.0],
        f_star: 2.0,
    }
}

/// HS035 (Beale): min 9 - 8x1 - 6x2 - 4x3 + 2x1^2 + 2x2^2 + x3^2 + 2x1x2 + 2x1x3
/// s.t. 3 - x1 - x2 - 2x3 >= 0, x >= 0; x0 = (0.5, 0.5, 0.5); x* = (4/3, 7/9, 4/9), f* = 1/9.
fn hs035() -> Hs {
    Hs {
        name: "hs035",
        n: 3,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![0.0; 3],
        upper: vec![INF; 3],
        x0: vec![0.5; 3],
        f: |x| {
            9.0 - 8.0 * x[0] - 6.0 * x[1] - 4.0 * x[2]
                + 2.0 * x[0] * x[0]
                + 2.0 * x[1] * x[1]
                + x[2] * x[2]
                + 2.0 * x[0] * x[1]
                + 2.0 * x[0] * x[2]
        },
        g: |x, g| linear_rows(&[(3.0, &[1.0, 1.0, 2.0])], x, g, None),
        df: |x, d| {
            d[0] = -8.0 + 4.0 * x[0] + 2.0 * x[1] + 2.0 * x[2];
            d[1] = -6.0 + 4.0 * x[1] + 2.0 * x[0];
            d[2] = -4.0 + 2.0 * x[2] + 2.0 * x[0];
        },
        dg: |x, j| linear_rows(&[(3.0, &[1.0, 1.0, 2.0])], x, &mut [0.0], Some(j)),
        x_star: vec![4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0],
        f_star: 1.0 / 9.0,
    }
}

const HS044_ROWS: [(f64, &[f64]); 6] = [
    (8.0, &[1.0, 2.0, 0.0, 0.0]),
    (12.0, &[4.0, 1.0, 0.0, 0.0]),
    (12.0, &[3.0, 4.0, 0.0, 0.0]),
    (8.0, &[0.0, 0.0, 2.0, 1.0]),
    (8.0, &[0.0, 0.0, 1.0, 2.0]),
    (5.0, &[0.0, 0.0, 1.0, 1.0]),
];

/// HS044: min x1 - x2 - x3 - x1x3 + x1x4 + x2x3 - x2x4 s.t. six linear inequalities, x >= 0;
/// x0 = 0; x* = (0, 3, 0, 4), f* = -15.
fn hs044() -> Hs {
    Hs {
        name: "hs044",
        n: 4,
        n_ineq: 6,
        n_eq: 0,
        lower: vec![0.0; 4],
        upper: vec![INF; 4],
        x0: vec![0.0; 4],
        f: |x| x[0] - x[1] - x[2] - x[0] * x[2] + x[0] * x[3] + x[1] * x[2] - x[1] * x[3],
        g: |x, g| linear_rows(&HS044_ROWS, x, g, None),
        df: |x, d| {
            d[0] = 1.0 - x[2] + x[3];
            d[1] = -1.0 + x[2] - x[3];
            d[2] = -1.0 - x[0] + x[1];
            d[3] = x[0] - x[1];
        },
        dg: |x, j| linear_rows(&HS044_ROWS, x, &mut [0.0; 6], Some(j)),
        x_star: vec![0.0, 3.0, 0.0, 4.0],
        f_star: -15.0,
    }
}

/// HS071: min x1 x4 (x1 + x2 + x3) + x3 s.t. x1x2x3x4 >= 25, sum x_i^2 = 40, 1 <= x <= 5;
/// x0 = (1, 5, 5, 1); x* = (1, 4.7429994, 3.8211503, 1.3794082), f* = 17.0140173.
fn hs071() -> Hs {
    Hs {
        name: "hs071",
        n: 4,
        n_ineq: 1,
        n_eq: 1,
        lower: vec![1.0; 4],
        upper: vec![5.0; 4],
        x0: vec![1.0, 5.0, 5.0, 1.0],
        f: |x| x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2],
        g: |x, g| {
            g[0] = x[0] * x[1] * x[2] * x[3] - 25.0;
            g[1] = x.iter().map(|v| v * v).sum::<f64>() - 40.0;
        },
        df: |x, d| {
            d[0] = x[3] * (2.0 * x[0] + x[1] + x[2]);
            d[1] = x[0] * x[3];
            d[2] = x[0] * x[3] + 1.0;
            d[3] = x[0] * (x[0] + x[1] + x[2]);
        },
        dg: |x, j| {
            j[(0, 0)] = x[1] * x[2] * x[3];
            j[(0, 1)] = x[0] * x[2] * x[3];
            j[(0, 2)] = x[0] * x[1] * x[3];
            j[(0, 3)] = x[0] * x[1] * x[2];
            for i in 0..4 {
                j[(1, i)] = 2.0 * x[i];
            }
        },
        x_star: vec![1.0, 4.7429994, 3.8211503, 1.3794082],
        f_star: 17.0140173,
    }
}

const HS076_ROWS: [(f64, &[f64]); 3] = [
    (5.0, &[1.0, 2.0, 1.0, 1.0]),
    (4.0, &[3.0, 1.0, 2.0, -1.0]),
    (-1.5, &[0.0, -1.0, -4.0, 0.0]),
];

/// HS076: min x1^2 + x2^2/2 + x3^2 + x4^2/2 - x1x3 + x3x4 - x1 - 3x2 + x3 - x4 s.t.
/// 5 - x1 - 2x2 - x3 - x4 >= 0, 4 - 3x1 - x2 - 2x3 + x4 >= 0, x2 + 4x3 - 1.5 >= 0, x >= 0;
/// x0 = (0.5, 0.5, 0.5, 0.5); x* = (0.2727273, 2.090909, -0.26e-10, 0.5454545),
/// f* = -4.681818181 (exactly x* = (3, 23, 0, 6)/11, f* = -103/22).
fn hs076() -> Hs {
    Hs {
        name: "hs076",
        n: 4,
        n_ineq: 3,
        n_eq: 0,
        lower: vec![0.0; 4],
        upper: vec![INF; 4],
        x0: vec![0.5; 4],
        f: |x| {
            x[0] * x[0] + 0.5 * x[1] * x[1] + x[2] * x[2] + 0.5 * x[3] * x[3] - x[0] * x[2]
                + x[2] * x[3]
                - x[0]
                - 3.0 * x[1]
                + x[2]
                - x[3]
        },
        g: |x, g| linear_rows(&HS076_ROWS, x, g, None),
        df: |x, d| {
            d[0] = 2.0 * x[0] - x[2] - 1.0;
            d[1] = x[1] - 3.0;
            d[2] = 2.0 * x[2] - x[0] + x[3] + 1.0;
            d[3] = x[3] + x[2] - 1.0;
        },
        dg: |x, j| linear_rows(&HS076_ROWS, x, &mut [0.0; 3], Some(j)),
        x_star: vec![0.2727273, 2.090909, 0.0, 0.5454545],
        f_star: -4.681818181,
    }
}

/// HS118's 29 linear inequalities `a^T x + c >= 0` as (column, coefficient) lists.
fn hs118_rows() -> Vec<(Vec<(usize, f64)>, f64)> {
    let mut rows = Vec::new();
    // 0 <= x_{3j+1+i} - x_{3j-2+i} + 7 <= (13, 14, 13)[i], j = 1..4 (1-based indices).
    for j in 1..=4 {
        for (i, upper) in [13.0, 14.0, 13.0].into_iter().enumerate() {
            let (new, old) = (3 * j + i, 3 * j - 3 + i);
            rows.push((vec![(new, 1.0), (old, -1.0)], 7.0));
            rows.push((vec![(new, -1.0), (old, 1.0)], upper - 7.0));
        }
    }
    for (k, rhs) in [60.0, 50.0, 70.0, 85.0, 100.0].into_iter().enumerate() {
        rows.push((vec![(3 * k, 1.0), (3 * k + 1, 1.0), (3 * k + 2, 1.0)], -rhs));
    }
    rows
}

/// HS118: a separable quadratic in 15 variables with 29 linear inequalities;
/// x0 = (20, 55, 15, then (20, 60, 20) x 4);
/// x* = (8, 49, 3, 1, 56, 0, 1, 63, 6, 3, 70, 12, 5, 77, 18), f* = 664.8204500.
fn hs118() -> Hs {
    let mut lower = vec![8.0, 43.0, 3.0];
    let mut upper = vec![21.0, 57.0, 16.0];
    let mut x0 = vec![20.0, 55.0, 15.0];
    for _ in 0..4 {
        lower.extend([0.0, 0.0, 0.0]);
        upper.extend([90.0, 120.0, 60.0]);
        x0.extend([20.0, 60.0, 20.0]);
    }
    Hs {
        name: "hs118",
        n: 15,
        n_ineq: 29,
        n_eq: 0,
        lower,
        upper,
        x0,
        f: |x| {
            (0..5)
                .map(|k| {
                    let (a, b, c) = (x[3 * k], x[3 * k + 1], x[3 * k + 2]);
                    2.3 * a + 1e-4 * a * a + 1.7 * b + 1e-4 * b * b + 2.2 * c + 1.5e-4 * c * c
                })
                .sum()
        },
        g: |x, g| {
            for (j, (coef, c)) in hs118_rows().iter().enumerate() {
                g[j] = c + coef.iter().map(|&(i, a)| a * x[i]).sum::<f64>();
            }
        },
        df: |x, d| {
            for k in 0..5 {
                d[3 * k] = 2.3 + 2e-4 * x[3 * k];
                d[3 * k + 1] = 1.7 + 2e-4 * x[3 * k + 1];
                d[3 * k + 2] = 2.2 + 3e-4 * x[3 * k + 2];
            }
        },
        dg: |_, jac| {
            jac.fill(0.0);
            for (j, (coef, _)) in hs118_rows().iter().enumerate() {
                for &(i, a) in coef {
                    jac[(j, i)] = a;
                }
            }
        },
        x_star: vec![
            8.0, 49.0, 3.0, 1.0, 56.0, 0.0, 1.0, 63.0, 6.0, 3.0, 70.0, 12.0, 5.0, 77.0, 18.0,
        ],
        f_star: 664.8204500,
    }
}

/// HS010: min x1 - x2 s.t. -3 x1^2 + 2 x1 x2 - x2^2 + 1 >= 0; x0 = (-10, 10); x* = (0, 1),
/// f* = -1.
fn hs010() -> Hs {
    Hs {
        name: "hs010",
        n: 2,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![-INF; 2],
        upper: vec![INF; 2],
        x0: vec![-10.0, 10.0],
        f: |x| x[0] - x[1],
        g: |x, g| g[0] = -3.0 * x[0] * x[0] + 2.0 * x[0] * x[1] - x[1] * x[1] + 1.0,
        df: |_, d| {
            d[0] = 1.0;
            d[1] = -1.0;
        },
        dg: |x, j| {
            j[(0, 0)] = -6.0 * x[0] + 2.0 * x[1];
            j[(0, 1)] = 2.0 * x[0] - 2.0 * x[1];
        },
        x_star: vec![0.0, 1.0],
        f_star: -1.0,
    }
}

/// HS012: min x1^2/2 + x2^2 - x1 x2 - 7 x1 - 7 x2 s.t. 25 - 4 x1^2 - x2^2 >= 0; x0 = (0, 0);
/// x* = (2, 3), f* = -30.
fn hs012() -> Hs {
    Hs {
        name: "hs012",
        n: 2,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![-INF; 2],
        upper: vec![INF; 2],
        x0: vec![0.0, 0.0],
        f: |x| 0.5 * x[0] * x[0] + x[1] * x[1] - x[0] * x[1] - 7.0 * x[0] - 7.0 * x[1],
        g: |x, g| g[0] = 25.0 - 4.0 * x[0] * x[0] - x[1] * x[1],
        df: |x, d| {
            d[0] = x[0] - x[1] - 7.0;
            d[1] = 2.0 * x[1] - x[0] - 7.0;
        },
        dg: |x, j| {
            j[(0, 0)] = -8.0 * x[0];
            j[(0, 1)] = -2.0 * x[1];
        },
        x_star: vec![2.0, 3.0],
        f_star: -30.0,
    }
}

/// HS014: min (x1 - 2)^2 + (x2 - 1)^2 s.t. 1 - x1^2/4 - x2^2 >= 0, x1 - 2 x2 + 1 = 0;
/// x0 = (2, 2); x* = ((sqrt 7 - 1)/2, (sqrt 7 + 1)/4), f* = 9 - 23 sqrt 7 / 8.
fn hs014() -> Hs {
    let s7 = 7f64.sqrt();
    Hs {
        name: "hs014",
        n: 2,
        n_ineq: 1,
        n_eq: 1,
        lower: vec![-INF; 2],
        upper: vec![INF; 2],
        x0: vec![2.0, 2.0],
        f: |x| (x[0] - 2.0).powi(2) + (x[1] - 1.0).powi(2),
        g: |x, g| {
            g[0] = 1.0 - 0.25 * x[0] * x[0] - x[1] * x[1];
            g[1] = x[0] - 2.0 * x[1] + 1.0;
        },
        df: |x, d| {
            d[0] = 2.0 * (x[0] - 2.0);
            d[1] = 2.0 * (x[1] - 1.0);
        },
        dg: |x, j| {
            j[(0, 0)] = -0.5 * x[0];
            j[(0, 1)] = -2.0 * x[1];
            j[(1, 0)] = 1.0;
            j[(1, 1)] = -2.0;
        },
        x_star: vec![0.5 * (s7 - 1.0), 0.25 * (s7 + 1.0)],
        f_star: 9.0 - 23.0 * s7 / 8.0,
    }
}

/// HS018: min x1^2/100 + x2^2 s.t. x1 x2 - 25 >= 0, x1^2 + x2^2 - 25 >= 0, 2 <= x1 <= 50,
/// 0 <= x2 <= 50; x0 = (2, 2); x* = (sqrt 250, sqrt 2.5), f* = 5.
fn hs018() -> Hs {
    Hs {
        name: "hs018",
        n: 2,
        n_ineq: 2,
        n_eq: 0,
        lower: vec![2.0, 0.0],
        upper: vec![50.0, 50.0],
        x0: vec![2.0, 2.0],
        f: |x| 0.01 * x[0] * x[0] + x[1] * x[1],
        g: |x, g| {
            g[0] = x[0] * x[1] - 25.0;
            g[1] = x[0] * x[0] + x[1] * x[1] - 25.0;
        },
        df: |x, d| {
            d[0] = 0.02 * x[0];
            d[1] = 2.0 * x[1];
        },
        dg: |x, j| {
            j[(0, 0)] = x[1];
            j[(0, 1)] = x[0];
            j[(1, 0)] = 2.0 * x[0];
            j[(1, 1)] = 2.0 * x[1];
        },
        x_star: vec![250f64.sqrt(), 2.5f64.sqrt()],
        f_star: 5.0,
    }
}

/// HS022: min (x1 - 2)^2 + (x2 - 1)^2 s.t. 2 - x1 - x2 >= 0, x2 - x1^2 >= 0; x0 = (2, 2);
/// x* = (1, 1), f* = 1.
fn hs022() -> Hs {
    Hs {
        name: "hs022",
        n: 2,
        n_ineq: 2,
        n_eq: 0,
        lower: vec![-INF; 2],
        upper: vec![INF; 2],
        x0: vec![2.0, 2.0],
        f: |x| (x[0] - 2.0).powi(2) + (x[1] - 1.0).powi(2),
        g: |x, g| {
            g[0] = 2.0 - x[0] - x[1];
            g[1] = x[1] - x[0] * x[0];
        },
        df: |x, d| {
            d[0] = 2.0 * (x[0] - 2.0);
            d[1] = 2.0 * (x[1] - 1.0);
        },
        dg: |x, j| {
            j[(0, 0)] = -1.0;
            j[(0, 1)] = -1.0;
            j[(1, 0)] = -2.0 * x[0];
            j[(1, 1)] = 1.0;
        },
        x_star: vec![1.0, 1.0],
        f_star: 1.0,
    }
}

/// HS029: min -x1 x2 x3 s.t. 48 - x1^2 - 2 x2^2 - 4 x3^2 >= 0; x0 = (1, 1, 1);
/// x* = (4, 2 sqrt 2, 2) (one of four by symmetry), f* = -16 sqrt 2.
fn hs029() -> Hs {
    Hs {
        name: "hs029",
        n: 3,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![-INF; 3],
        upper: vec![INF; 3],
        x0: vec![1.0; 3],
        f: |x| -x[0] * x[1] * x[2],
        g: |x, g| g[0] = 48.0 - x[0] * x[0] - 2.0 * x[1] * x[1] - 4.0 * x[2] * x[2],
        df: |x, d| {
            d[0] = -x[1] * x[2];
            d[1] = -x[0] * x[2];
            d[2] = -x[0] * x[1];
        },
        dg: |x, j| {
            j[(0, 0)] = -2.0 * x[0];
            j[(0, 1)] = -4.0 * x[1];
            j[(0, 2)] = -8.0 * x[2];
        },
        x_star: vec![4.0, 2.0 * 2f64.sqrt(), 2.0],
        f_star: -16.0 * 2f64.sqrt(),
    }
}

/// HS043 (Rosen-Suzuki): min x1^2 + x2^2 + 2 x3^2 + x4^2 - 5 x1 - 5 x2 - 21 x3 + 7 x4 s.t.
/// three convex quadratic inequalities; x0 = 0; x* = (0, 1, 2, -1), f* = -44.
fn hs043() -> Hs {
    Hs {
        name: "hs043",
        n: 4,
        n_ineq: 3,
        n_eq: 0,
        lower: vec![-INF; 4],
        upper: vec![INF; 4],
        x0: vec![0.0; 4],
        f: |x| {
            x[0] * x[0] + x[1] * x[1] + 2.0 * x[2] * x[2] + x[3] * x[3]
                - 5.0 * x[0]
                - 5.0 * x[1]
                - 21.0 * x[2]
                + 7.0 * x[3]
        },
        g: |x, g| {
            let sq = |i: usize| x[i] * x[i];
            g[0] = 8.0 - sq(0) - sq(1) - sq(2) - sq(3) - x[0] + x[1] - x[2] + x[3];
            g[1] = 10.0 - sq(0) - 2.0 * sq(1) - sq(2) - 2.0 * sq(3) + x[0] + x[3];
            g[2] = 5.0 - 2.0 * sq(0) - sq(1) - sq(2) - 2.0 * x[0] + x[1] + x[3];
        },
        df: |x, d| {
            d[0] = 2.0 * x[0] - 5.0;
            d[1] = 2.0 * x[1] - 5.0;
            d[2] = 4.0 * x[2] - 21.0;
            d[3] = 2.0 * x[3] + 7.0;
        },
        dg: |x, j| {
            let rows = [
                [
                    -2.0 * x[0] - 1.0,
                    -2.0 * x[1] + 1.0,
                    -2.0 * x[2] - 1.0,
                    -2.0 * x[3] + 1.0,
                ],
                [
                    -2.0 * x[0] + 1.0,
                    -4.0 * x[1],
                    -2.0 * x[2],
                    -4.0 * x[3] + 1.0,
                ],
                [-4.0 * x[0] - 2.0, -2.0 * x[1] + 1.0, -2.0 * x[2], 1.0],
            ];
            for (r, row) in rows.iter().enumerate() {
                for (c, v) in row.iter().enumerate() {
                    j[(r, c)] = *v;
                }
            }
        },
        x_star: vec![0.0, 1.0, 2.0, -1.0],
        f_star: -44.0,
    }
}

/// HS065: min (x1 - x2)^2 + (x1 + x2 - 10)^2 / 9 + (x3 - 5)^2 s.t. 48 - |x|^2 >= 0,
/// -4.5 <= x1, x2 <= 4.5, -5 <= x3 <= 5; x0 = (-5, 5, 0) (outside the bounds);
/// published x* = (3.650461821, 3.65046168, 4.6204170507), f* = 0.9535288567; the x* used
/// here, (3.6504617229, 3.6504617229, 4.6204175589), is the optimum of the symmetric reduction
/// x1 = x2 = a, x3 = sqrt(48 - 2 a^2) to 1e-10 (the published x3 is good to 5e-7 only).
fn hs065() -> Hs {
    Hs {
        name: "hs065",
        n: 3,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![-4.5, -4.5, -5.0],
        upper: vec![4.5, 4.5, 5.0],
        x0: vec![-5.0, 5.0, 0.0],
        f: |x| (x[0] - x[1]).powi(2) + (x[0] + x[1] - 10.0).powi(2) / 9.0 + (x[2] - 5.0).powi(2),
        g: |x, g| g[0] = 48.0 - x.iter().map(|v| v * v).sum::<f64>(),
        df: |x, d| {
            let s = 2.0 * (x[0] + x[1] - 10.0) / 9.0;
            d[0] = 2.0 * (x[0] - x[1]) + s;
            d[1] = -2.0 * (x[0] - x[1]) + s;
            d[2] = 2.0 * (x[2] - 5.0);
        },
        dg: |x, j| {
            for i in 0..3 {
                j[(0, i)] = -2.0 * x[i];
            }
        },
        x_star: vec![3.6504617229, 3.6504617229, 4.6204175589],
        f_star: 0.9535288568,
    }
}

/// HS013: min (x1 - 2)^2 + x2^2 s.t. (1 - x1)^3 - x2 >= 0, x >= 0; x0 = (-2, -2) (outside the
/// bounds); x* = (1, 0), f* = 1. Degenerate: at x* the constraint's gradient (0, -1) and the
/// bound x2 >= 0's (0, 1) are parallel, no constraint qualification holds and x* is not a KKT
/// point (grad f = (-2, 0) is no combination of them), so the QP multipliers grow without
/// bound as the iterates approach x*.
fn hs013() -> Hs {
    Hs {
        name: "hs013",
        n: 2,
        n_ineq: 1,
        n_eq: 0,
        lower: vec![0.0; 2],
        upper: vec![INF; 2],
        x0: vec![-2.0, -2.0],
        f: |x| (x[0] - 2.0).powi(2) + x[1] * x[1],
        g: |x, g| g[0] = (1.0 - x[0]).powi(3) - x[1],
        df: |x, d| {
            d[0] = 2.0 * (x[0] - 2.0);
            d[1] = 2.0 * x[1];
        },
        dg: |x, j| {
            j[(0, 0)] = -3.0 * (1.0 - x[0]).powi(2);
            j[(0, 1)] = -1.0;
        },
        x_star: vec![1.0, 0.0],
        f_star: 1.0,
    }
}

/// HS106 (heat exchanger design): min x1 + x2 + x3 s.t. three linear and three bilinear
/// inequalities, 100 <= x1 <= 10000, 1000 <= x2, x3 <= 10000, 10 <= x4..x8 <= 1000;
/// x0 = (5000, 5000, 5000, 200, 350, 150, 225, 425). Badly scaled: the variables span 10 to
/// 10^4, the bilinear constraints are of size 10^6 while the linear ones are of size 1.
/// f* = 7049.24802052867 (Schittkowski's 306 test problems, 2009, with the constants below;
/// the 1981 book's 7049.330923 came from rounded constants); x* to the accuracy of that table
/// (579.3066844, 1359.970668, 5109.970668, 182.0176996, 295.6011733, 217.9823004,
/// 286.4165263, 395.6011733).
fn hs106() -> Hs {
    Hs {
        name: "hs106",
        n: 8,
        n_ineq: 6,
        n_eq: 0,
        lower: vec![100.0, 1000.0, 1000.0, 10.0, 10.0, 10.0, 10.0, 10.0],
        upper: vec![
            10000.0, 10000.0, 10000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0,
        ],
        x0: vec![5000.0, 5000.0, 5000.0, 200.0, 350.0, 150.0, 225.0, 425.0],
        f: |x| x[0] + x[1] + x[2],
        g: |x, g| {
            g[0] = 1.0 - 0.0025 * (x[3] + x[5]);
            g[1] = 1.0 - 0.0025 * (x[4] + x[6] - x[3]);
            g[2] = 1.0 - 0.01 * (x[7] - x[4]);
            g[3] = x[0] * x[5] - 833.33252 * x[3] - 100.0 * x[0] + 83333.333;
            g[4] = x[1] * x[6] - 1250.0 * x[4] - x[1] * x[3] + 1250.0 * x[3];
            g[5] = x[2] * x[7] - 1250000.0 - x[2] * x[4] + 2500.0 * x[4];
        },
        df: |_, d| {
            d.fill(0.0);
            d[0] = 1.0;
            d[1] = 1.0;
            d[2] = 1.0;
        },
        dg: |x, j| {
            j.fill(0.0);
            j[(0, 3)] = -0.0025;
            j[(0, 5)] = -0.0025;
            j[(1, 3)] = 0.0025;
            j[(1, 4)] = -0.0025;
            j[(1, 6)] = -0.0025;
            j[(2, 4)] = 0.01;
            j[(2, 7)] = -0.01;
            j[(3, 0)] = x[5] - 100.0;
            j[(3, 3)] = -833.33252;
            j[(3, 5)] = x[0];
            j[(4, 1)] = x[6] - x[3];
            j[(4, 3)] = 1250.0 - x[1];
            j[(4, 4)] = -1250.0;
            j[(4, 6)] = x[1];
            j[(5, 2)] = x[7] - x[4];
            j[(5, 4)] = 2500.0 - x[2];
            j[(5, 7)] = x[2];
        },
        x_star: vec![
            579.3066844,
            1359.970668,
            5109.970668,
            182.0176996,
            295.6011733,
            217.9823004,
            286.4165263,
            395.6011733,
        ],
        f_star: 7049.24802052867,
    }
}

fn all_problems() -> Vec<Hs> {
    vec![
        hs006(),
        hs010(),
        hs012(),
        hs014(),
        hs018(),
        hs021(),
        hs022(),
        hs023(),
        hs029(),
        hs035(),
        hs043(),
        hs044(),
        hs065(),
        hs071(),
        hs076(),
        hs118(),
    ]
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

fn run(p: &Hs, options: &NlpqlOptions) -> NlpqlResult {
    let r = solve(p, &p.x0, options).unwrap_or_else(|e| panic!("{}: {e}", p.name));
    eprintln!(
        "{}: {:?} after {} iterations, {} f-evals, {} derivative evals; f = {:.12}, x = {:?}, \
         violation {:.1e}, kkt {:.1e}",
        p.name,
        r.status,
        r.iterations,
        r.n_function_evals,
        r.n_gradient_evals,
        r.f,
        r.x,
        r.max_violation,
        r.kkt_residual
    );
    r
}

/// Checks a result against the published optimum.
fn check_published(p: &Hs, r: &NlpqlResult, tol_x: f64, tol_f: f64) {
    assert_eq!(r.status, NlpqlStatus::Converged, "{}", p.name);
    let dx = max_abs_diff(&r.x, &p.x_star);
    let df = (r.f - p.f_star).abs();
    assert!(dx <= tol_x, "{}: |x - x*| = {dx:e} > {tol_x:e}", p.name);
    assert!(df <= tol_f, "{}: |f - f*| = {df:e} > {tol_f:e}", p.name);
    assert!(
        r.max_violation <= 1e-8,
        "{}: violation {:e}",
        p.name,
        r.max_violation
    );
    // The history ends at the returned point and has one record per iteration.
    let last = r.history.last().expect("history");
    assert_eq!(last.x, r.x);
    assert_eq!(r.history.len(), r.iterations + 1);
    assert!(
        r.history
            .iter()
            .all(|h| h.f.is_finite() && h.merit.is_finite())
    );
}

// Tolerance 1e-6 in x and f for analytic derivatives: the brief's target, and about the
// precision of the published optima (7-8 significant digits, e.g. HS071's 3.8211503 against
// the converged 3.82114998, 3.2e-7 apart).
#[test]
fn published_optima_with_analytic_gradients() {
    let options = NlpqlOptions::default();
    for p in all_problems() {
        let r = run(&p, &options);
        check_published(&p, &r, 1e-6, 1e-6);
    }
}

// Central differences with h = eps^(1/3) max(1, |x|) have truncation error h^2 |f'''| / 6 and
// rounding error eps |f| / h, both about 1e-10 relative here; the optimum then moves by about
// that error over the curvature, far below 1e-6. The looser 1e-5 in x and f allows for the
// stopping test being reached with gradient errors at the size of the tolerance itself (the KKT
// tolerance is relaxed to 1e-7 since stationarity cannot be resolved below the gradient error).
#[test]
fn published_optima_with_central_differences() {
    let options = NlpqlOptions {
        fd: FiniteDiff::Central,
        force_finite_differences: true,
        tol: 1e-7,
        ..NlpqlOptions::default()
    };
    for p in all_problems() {
        let r = run(&p, &options);
        check_published(&p, &r, 1e-5, 1e-5);
    }
}

// Forward differences (error O(sqrt(eps)) ~ 1e-8 relative in the gradient) still converge, to a
// looser 1e-4: the stationarity they certify is only good to ~1e-7 times the curvature scale.
#[test]
fn published_optima_with_forward_differences() {
    let options = NlpqlOptions {
        fd: FiniteDiff::Forward,
        force_finite_differences: true,
        tol: 1e-6,
        ..NlpqlOptions::default()
    };
    for p in all_problems() {
        let r = run(&p, &options);
        check_published(&p, &r, 1e-4, 1e-4);
    }
}

/// Reads `"key": number` after position `from` in the reference JSON (the file's layout is
/// fixed by slsqp_reference.py; a tiny reader avoids a JSON dependency in this crate).
fn number_after(text: &str, from: usize, key: &str) -> f64 {
    let pat = format!("\"{key}\":");
    let at = from
        + text[from..]
            .find(&pat)
            .unwrap_or_else(|| panic!("no {key}"));
    let rest = text[at + pat.len()..].trim_start();
    let end = rest.find([',', '\n', '}']).expect("number end");
    rest[..end].trim().parse().expect("number")
}

fn array_after(text: &str, from: usize, key: &str) -> Vec<f64> {
    let pat = format!("\"{key}\":");
    let at = from
        + text[from..]
            .find(&pat)
            .unwrap_or_else(|| panic!("no {key}"));
    let rest = &text[at + pat.len()..];
    let open = rest.find('[').expect("[");
    let close = rest.find(']').expect("]");
    rest[open + 1..close]
        .split(',')
        .map(|s| s.trim().parse().expect("number"))
        .collect()
}

// scipy's SLSQP (Kraft's least-squares SQP, ftol 1e-12) is an independent SQP code: both
// must find the same KKT point to 1e-6 in x and f (SLSQP's own accuracy at ftol 1e-12 is
// ~1e-7 in x on HS076, the worst case in the reference file).
#[test]
fn agrees_with_scipy_slsqp() {
    let text = include_str!("data/slsqp_reference.json");
    let options = NlpqlOptions::default();
    for p in all_problems() {
        let at = text
            .find(&format!("\"{}\":", p.name))
            .unwrap_or_else(|| panic!("{}", p.name));
        let x_ref = array_after(text, at, "x");
        let f_ref = number_after(text, at, "f");
        let r = run(&p, &options);
        assert_eq!(r.status, NlpqlStatus::Converged, "{}", p.name);
        let dx = max_abs_diff(&r.x, &x_ref);
        let df = (r.f - f_ref).abs();
        assert!(dx <= 1e-6, "{}: |x - x_slsqp| = {dx:e}", p.name);
        assert!(df <= 1e-6, "{}: |f - f_slsqp| = {df:e}", p.name);
    }
}

// Powell's damped BFGS (1978): with `theta = 1` if `s^T y >= 0.2 s^T B s`, else
// `theta = 0.8 s^T B s / (s^T B s - s^T y)`, and `eta = theta y + (1 - theta) B s`, the update
// satisfies the damped secant condition `B+ s = eta` exactly, so `s^T B+ s >= 0.2 s^T B s`.
// Checked at every update of every run, from the recorded s, y and B s; the steps must include
// both damped ones (`s^T y < 0.2 s^T B s`) and ones with `0.2 <= s^T y / s^T B s < 0.8`, where a
// threshold of 0.8 would damp and break `B+ s = y`, so that the test can tell the two apart.
// Tolerance: `B+ s` is formed by a rank-two update and symmetrised, rounding of a few ulps of
// the largest term, 1e-9 relative.
#[test]
fn damped_bfgs_satisfies_the_damped_secant_condition_at_every_update() {
    let (mut damped, mut undamped_below_08, mut updates) = (0, 0, 0);
    for p in all_problems() {
        let r = solve(&p, &p.x0, &NlpqlOptions::default()).unwrap();
        for u in r.history.iter().filter_map(|h| h.bfgs.as_ref()) {
            updates += 1;
            let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).sum::<f64>();
            let sbs = dot(&u.s, &u.bs_before);
            let sy = dot(&u.s, &u.y);
            let theta = if sy >= 0.2 * sbs {
                if sy < 0.8 * sbs {
                    undamped_below_08 += 1;
                }
                1.0
            } else {
                damped += 1;
                0.8 * sbs / (sbs - sy)
            };
            let eta: Vec<f64> = (0..u.s.len())
                .map(|i| theta * u.y[i] + (1.0 - theta) * u.bs_before[i])
                .collect();
            let scale = eta
                .iter()
                .chain(&u.bs_before)
                .fold(f64::MIN_POSITIVE, |a, b| a.max(b.abs()));
            let err = max_abs_diff(&u.bs_after, &eta);
            assert!(
                err <= 1e-9 * scale,
                "{}: |B+ s - eta| = {err:e} (scale {scale:e}, theta {theta})",
                p.name
            );
        }
    }
    eprintln!("{updates} updates, {damped} damped, {undamped_below_08} with 0.2 <= sy/sBs < 0.8");
    assert!(damped > 0 && undamped_below_08 > 0);
}

// The Armijo rule `phi(alpha) <= phi(0) + mu alpha phi'(0)` (plus the rounding allowance
// `8 eps (1 + |phi(0)|)`) at every step the merit line search accepted, with a descent
// direction `phi'(0) < 0`. mu = 0.4 (the largest allowed is 0.5) makes the rule bind, so that
// a flipped sign, which would accept steps that decrease phi by less than `mu alpha |phi'(0)|`
// or increase it, is seen: some full steps of these runs must have been refused.
#[test]
fn armijo_inequality_holds_at_every_accepted_step() {
    let mu = 0.4;
    let options = NlpqlOptions {
        armijo: mu,
        ..NlpqlOptions::default()
    };
    let (mut accepted, mut backtracked) = (0, 0);
    for p in all_problems() {
        let r = solve(&p, &p.x0, &options).unwrap();
        for h in &r.history {
            let (Some(slope), Some(phi)) = (h.merit_slope, h.merit_accepted) else {
                continue;
            };
            accepted += 1;
            if h.step_length < 1.0 {
                backtracked += 1;
            }
            assert!(
                slope < 0.0,
                "{} iteration {}: slope {slope}",
                p.name,
                h.iteration
            );
            let bound =
                h.merit + mu * h.step_length * slope + 8.0 * f64::EPSILON * (1.0 + h.merit.abs());
            assert!(
                phi <= bound,
                "{} iteration {}: phi(alpha) = {phi} > {bound} (phi(0) = {}, alpha {}, slope {slope})",
                p.name,
                h.iteration,
                h.merit,
                h.step_length
            );
        }
    }
    eprintln!("{accepted} accepted steps, {backtracked} after backtracking");
    assert!(backtracked > 0);
}

/// The SLSQP reference of one problem: x, f and its iteration count.
fn slsqp_reference(name: &str) -> (Vec<f64>, f64, usize) {
    let text = include_str!("data/slsqp_reference.json");
    let at = text
        .find(&format!("\"{name}\":"))
        .unwrap_or_else(|| panic!("{name}"));
    (
        array_after(text, at, "x"),
        number_after(text, at, "f"),
        number_after(text, at, "nit") as usize,
    )
}

fn derivative_modes() -> [NlpqlOptions; 3] {
    let fd = |fd| NlpqlOptions {
        fd,
        force_finite_differences: true,
        ..NlpqlOptions::default()
    };
    [
        NlpqlOptions::default(),
        fd(FiniteDiff::Forward),
        fd(FiniteDiff::Central),
    ]
}

// HS106 without scaling crawled: about 2,000 iterations (MaxIterations at the default 200),
// against SLSQP's 58. With the automatic scaling it converges, with analytic gradients and with
// either finite difference, in no more iterations than SLSQP, to f* of Schittkowski's table
// (1e-9 relative: the table's 12 digits, and f is a sum of the variables, so no cancellation)
// and to SLSQP's x (1e-6 relative: SLSQP stops at ftol 1e-12 on a problem whose variables are
// of size 10^3, its x is good to about 1e-7 relative).
#[test]
fn badly_scaled_hs106_converges_with_automatic_scaling() {
    let p = hs106();
    let (x_slsqp, _, nit_slsqp) = slsqp_reference("hs106");
    for options in derivative_modes() {
        let r = run(&p, &options);
        assert_eq!(r.status, NlpqlStatus::Converged, "{:?}", options.fd);
        assert!(r.iterations <= nit_slsqp, "{} > {nit_slsqp}", r.iterations);
        assert!((r.f - p.f_star).abs() <= 1e-9 * p.f_star, "f = {}", r.f);
        for i in 0..p.n {
            let rel = (r.x[i] - x_slsqp[i]).abs() / x_slsqp[i];
            assert!(rel <= 1e-6, "x[{i}] = {} vs SLSQP {}", r.x[i], x_slsqp[i]);
            let rel = (r.x[i] - p.x_star[i]).abs() / p.x_star[i];
            assert!(rel <= 1e-6, "x[{i}] = {} vs table {}", r.x[i], p.x_star[i]);
        }
        assert!(r.max_violation <= options.feas_tol, "{}", r.max_violation);
    }
    let unscaled = NlpqlOptions {
        scaling: false,
        ..NlpqlOptions::default()
    };
    assert_eq!(run(&p, &unscaled).status, NlpqlStatus::MaxIterations);
}

// HS013 is degenerate (see hs013): the KKT test can never pass. Before, NLPQL ran to the
// iteration limit, with finite differences accepting steps of 1e-15 for 170 iterations
// without a word. Now every derivative mode stops early with a status that says why (the
// stalled line search, or the primal test at unbounded multipliers), having taken at most
// STALL_STEPS negligible steps, near x*. Tolerance: at the cusp the constraint (1 - x1)^3 falls
// below the rounding of the function values (~1e-16) for |1 - x1| < 5e-6, so x1 cannot be
// resolved better than about eps^(1/3); 1e-5 in x and 2e-5 in f (f' = -2 at x*).
#[test]
fn degenerate_hs013_stops_near_the_optimum_with_a_status() {
    let p = hs013();
    for options in derivative_modes() {
        let r = run(&p, &options);
        assert!(
            matches!(
                r.status,
                NlpqlStatus::LineSearchStalled | NlpqlStatus::PrimalStationary
            ),
            "{:?}: {:?}",
            options.fd,
            r.status
        );
        assert!(max_abs_diff(&r.x, &p.x_star) <= 1e-5, "{:?}", r.x);
        assert!((r.f - p.f_star).abs() <= 2e-5, "{}", r.f);
        let negligible = r
            .history
            .windows(2)
            .filter(|w| max_abs_diff(&w[1].x, &w[0].x) <= 1e-13 * 2.0)
            .count();
        assert!(negligible <= STALL_STEPS, "{negligible} negligible steps");
    }
}

// The multipliers come back in the problem's own units: on HS106, which the solver scales
// (variables by up to 4096, constraints by up to 1/8192), the returned u and bound
// multipliers satisfy the KKT stationarity grad f - J^T u - lambda_lower + lambda_upper = 0
// of the unscaled problem, evaluated here by the test from the problem's own derivatives.
// Tolerance: the run stops at the scaled stationarity tol 1e-9 max(1, |f_scaled|), and
// unscaling multiplies a component by at most 1/(obj var) = 64, so 1e-6 relative to the
// size of the terms (|grad f| = 1, |J^T u| up to ~1e1) is ample and still far below a
// multiplier off by a scaling factor of 2 or more.
#[test]
fn hs106_multipliers_are_in_the_problems_units() {
    let p = hs106();
    let r = run(&p, &NlpqlOptions::default());
    assert_eq!(r.status, NlpqlStatus::Converged);
    let mut grad = vec![0.0; p.n];
    (p.df)(&r.x, &mut grad);
    let mut jac = DMatrix::zeros(p.n_ineq, p.n);
    (p.dg)(&r.x, &mut jac);
    let mut worst = 0.0f64;
    let mut size = 1.0f64;
    for i in 0..p.n {
        let jtu: f64 = (0..p.n_ineq).map(|j| jac[(j, i)] * r.multipliers[j]).sum();
        let res = grad[i] - jtu - r.lower_bound_multipliers[i] + r.upper_bound_multipliers[i];
        worst = worst.max(res.abs());
        size = size.max(jtu.abs());
    }
    assert!(
        worst <= 1e-6 * size,
        "stationarity residual {worst:e} (size {size:e})"
    );
}
