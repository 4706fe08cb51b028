//! NLPQL on Hock-Schittkowski problems against their published optima and against scipy's
//! SLSQP.
//!
//! Problems typed from W. Hock, K. Schittkowski, "Test Examples for Nonlinear Programming
//! Codes", Lecture Notes in Economics and Mathematical Systems 187, Springer 1981 (problem
//! numbers as there; inequalities g(x) >= 0). The published x* and f* are quoted with each
//! problem. The SLSQP optima come from `tests/data/slsqp_reference.json`, written by
//! `tests/data/slsqp_reference.py` (scipy.optimize SLSQP, see its header for how to rerun it).

use nalgebra::DMatrix;
use ridegym_optim::nlpql::{FiniteDiff, NlpProblem, NlpqlOptions, NlpqlResult, NlpqlStatus, solve};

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

fn all_problems() -> Vec<Hs> {
    vec![
        hs006(),
        hs021(),
        hs023(),
        hs035(),
        hs044(),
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
