//! NLPQL: Schittkowski's sequential quadratic programming method for
//!
//! ```text
//! min f(x)  s.t.  g_j(x) >= 0 (j < n_ineq),  h_k(x) = 0 (k < n_eq),  lower <= x <= upper
//! ```
//!
//! Each iteration solves the QP subproblem
//! `min 1/2 d^T B d + grad f^T d` over the linearised constraints `g + grad g^T d (>=, =) 0` and
//! the bounds `lower - x <= d <= upper - x` with clarabel (an interior-point solver: the
//! multipliers and the active set are read from its duals `z`, not from slack equalities),
//! then searches along `(x, v) + alpha (d, u - v)` on Schittkowski's augmented-Lagrangian merit
//! function with an Armijo rule, and updates `B` (the Hessian of the Lagrangian
//! `L = f - sum u_j g_j`) by Powell's damped BFGS formula.
//!
//! References: K. Schittkowski, "NLPQL: A FORTRAN subroutine solving constrained nonlinear
//! programming problems", Annals of Operations Research 5 (1985/86) 485-500; K. Schittkowski,
//! "On the convergence of a sequential quadratic programming method with an augmented
//! Lagrangian line search function", Math. Operationsforsch. Statist., Ser. Optimization 14
//! (1983) 197-216; M. J. D. Powell, "A fast algorithm for nonlinearly constrained optimization
//! calculations", LNM 630 (1978).
//!
//! Documented variants of this implementation against the Fortran NLPQL:
//! - All constraints enter every QP (no active-set reduction of the QP with old gradients):
//!   the problems here are small, and clarabel's duals then give every multiplier.
//! - The elastic QP (when the linearisation is inconsistent) relaxes the equalities and the
//!   currently violated inequalities only, `(1 - delta) g_j + grad g_j^T d (>=, =) 0`,
//!   `0 <= delta <= 1`, with the penalty `1/2 rho delta^2`; `rho` grows tenfold each time the
//!   elastic QP is needed. Its step is taken as a restoration step: an Armijo search on the
//!   l1 violation (not on the merit function, whose multiplier estimates the elastic QP's
//!   large duals would spoil), keeping `v` and `B`. Where the elastic QP barely relaxes
//!   (`delta > 0.9`) the pure feasibility QP (`min delta`, objective dropped) gives the
//!   direction. If that QP has `delta = 1` (to 1e-6), or the violation cannot be reduced
//!   along its direction, the point is a stationary point of the violation: `Infeasible`.
//! - Penalty parameters follow Schittkowski (1983): `r_j <- max(sigma_j r_j,
//!   2 m (u_j - v_j)^2 / ((1 - delta) d^T B d))`, `sigma_j = min(1, k / sqrt(r_j))`, kept in
//!   [1, 1e12], and raised tenfold (at most 8 times) if rounding still leaves the merit slope
//!   non-negative.
//! - After a failed line search, or when clarabel stalls on the QP, `B` is reset to the
//!   identity once before giving up.
//! - The stopping test is on the KKT conditions with the QP's multipliers at the current
//!   point (see [`NlpqlOptions::tol`]), not on NLPQL's `d^T B d` and multiplier sums.
//! - Start points outside the box are projected onto it, as the Fortran code does.

mod eval;
mod qp;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::OptimError;

use eval::{Counters, Evaluator};
use qp::{QpData, QpFailure, QpSolution, solve_qp};

/// A smooth nonlinear program `min f(x)` s.t. `g_j(x) >= 0`, `h_k(x) = 0`, `lower <= x <= upper`.
///
/// Units are the problem's own; the solver is unit-agnostic but assumes the variables are
/// scaled so that 1 is a meaningful magnitude (finite-difference steps are `rel * max(1, |x_i|)`).
pub trait NlpProblem {
    /// Number of variables n.
    fn dim(&self) -> usize;
    /// Number of inequality constraints `g_j(x) >= 0`.
    fn n_ineq(&self) -> usize;
    /// Number of equality constraints `h_k(x) = 0`.
    fn n_eq(&self) -> usize;
    /// Objective f(x).
    fn objective(&self, x: &[f64]) -> f64;
    /// Constraint values into `g` (length `n_ineq + n_eq`): the inequalities first, then the
    /// equalities.
    fn constraints(&self, x: &[f64], g: &mut [f64]);
    /// Box bounds `(lower, upper)`, each of length n; use `f64::NEG_INFINITY` /
    /// `f64::INFINITY` for an absent bound.
    fn bounds(&self) -> (Vec<f64>, Vec<f64>);
    /// Analytic objective gradient into `out` (length n); return `false` if not provided, and
    /// finite differences are used.
    fn gradient(&self, _x: &[f64], _out: &mut [f64]) -> bool {
        false
    }
    /// Analytic constraint Jacobian into `out` ((n_ineq + n_eq) x n, rows in the order of
    /// [`NlpProblem::constraints`]); return `false` if not provided, and finite differences are
    /// used.
    fn constraint_jacobian(&self, _x: &[f64], _out: &mut DMatrix<f64>) -> bool {
        false
    }
}

/// Finite-difference formula for derivatives the problem does not provide.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FiniteDiff {
    /// `(f(x + h e_i) - f(x)) / h`, one extra evaluation per variable, error O(h).
    Forward,
    /// `(f(x + h e_i) - f(x - h e_i)) / 2h`, two evaluations per variable, error O(h^2).
    Central,
}

/// Options of [`solve`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NlpqlOptions {
    /// Maximum number of SQP iterations (QP solves with a step).
    pub max_iter: usize,
    /// Optimality tolerance, relative to `max(1, |f|)`: the scaled stationarity
    /// `max_i |dL/dx_i| max(1, |x_i|)` (the change of the Lagrangian under a relative change of
    /// each variable, so that the test does not depend on the variables' units) and the
    /// complementarity `sum |u_j g_j|` (bounds included) must both be below `tol * max(1, |f|)`.
    /// Where finite differences are in use the stationarity tolerance is raised to ten times
    /// their relative error (`10 h` forward, `10 h^2` central), which no iteration can resolve.
    pub tol: f64,
    /// Feasibility tolerance on the largest constraint violation (in the constraints' units).
    pub feas_tol: f64,
    /// Finite-difference formula used when the problem provides no derivative.
    pub fd: FiniteDiff,
    /// Relative finite-difference step; `None` picks `sqrt(eps)` (forward) or `eps^(1/3)`
    /// (central), near-optimal for functions of unit scale.
    pub fd_rel_step: Option<f64>,
    /// Use finite differences even if the problem provides analytic derivatives.
    pub force_finite_differences: bool,
    /// Armijo constant mu of the sufficient-decrease test `phi(a) <= phi(0) + mu a phi'(0)`.
    pub armijo: f64,
    /// Maximum number of merit-function evaluations per line search.
    pub max_line_search: usize,
    /// A multiplier above `active_tol * max(1, max multiplier)` marks its constraint active.
    pub active_tol: f64,
    /// Initial penalty rho of the relaxation variable of the elastic QP.
    pub elastic_penalty: f64,
    /// Iteration limit of each clarabel solve.
    pub qp_max_iter: u32,
    /// Gap and feasibility tolerances of each clarabel solve.
    pub qp_tol: f64,
    /// An objective below this value stops with [`NlpqlStatus::Unbounded`].
    pub f_unbounded: f64,
}

impl Default for NlpqlOptions {
    fn default() -> Self {
        Self {
            max_iter: 200,
            tol: 1e-9,
            feas_tol: 1e-9,
            fd: FiniteDiff::Forward,
            fd_rel_step: None,
            force_finite_differences: false,
            armijo: 1e-4,
            max_line_search: 30,
            active_tol: 1e-7,
            elastic_penalty: 1e4,
            qp_max_iter: 200,
            qp_tol: 1e-11,
            f_unbounded: -1e30,
        }
    }
}

/// How [`solve`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum NlpqlStatus {
    /// The KKT conditions hold to the tolerances of [`NlpqlOptions`].
    Converged,
    /// `max_iter` iterations without convergence.
    MaxIterations,
    /// No sufficient decrease of the merit function, even after resetting B.
    LineSearchFailed,
    /// The linearised constraints cannot be reduced further although violated: a stationary
    /// point of the constraint violation (the problem is locally infeasible).
    Infeasible,
    /// Clarabel failed on the QP subproblem (and on its elastic fallback).
    QpFailed,
    /// A function or derivative value was not finite at an accepted point; the result is the
    /// last iterate with finite values.
    NonFiniteValue,
    /// The objective fell below [`NlpqlOptions::f_unbounded`].
    Unbounded,
}

/// One SQP iteration, at the iterate where its QP was solved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Iteration index (0 = the start point).
    pub iteration: usize,
    /// The iterate x.
    pub x: Vec<f64>,
    /// Objective f(x).
    pub f: f64,
    /// Largest constraint violation at x.
    pub max_violation: f64,
    /// KKT residual at x with the QP multipliers: max of stationarity, complementarity and
    /// violation.
    pub kkt_residual: f64,
    /// Step length alpha taken from x (0 on the last record or after a failed line search).
    pub step_length: f64,
    /// Augmented-Lagrangian merit at (x, v) with the penalties used for the line search.
    pub merit: f64,
    /// Whether the linearisation was inconsistent and the elastic QP was solved.
    pub elastic: bool,
    /// Relaxation variable delta of the elastic QP (0 otherwise).
    pub delta: f64,
}

/// Outcome of [`solve`]; `x` and `f` are always finite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NlpqlResult {
    /// How the run ended.
    pub status: NlpqlStatus,
    /// Final iterate (within the bounds).
    pub x: Vec<f64>,
    /// Objective at `x`.
    pub f: f64,
    /// Constraint values at `x` (inequalities then equalities).
    pub constraints: Vec<f64>,
    /// Lagrange multipliers u of the constraints (inequalities >= 0, then equalities), from the
    /// last QP; `L = f - sum u_j g_j`.
    pub multipliers: Vec<f64>,
    /// Multipliers of the lower bounds (>= 0).
    pub lower_bound_multipliers: Vec<f64>,
    /// Multipliers of the upper bounds (>= 0).
    pub upper_bound_multipliers: Vec<f64>,
    /// Indices of the inequality constraints judged active from their multipliers.
    pub active_inequalities: Vec<usize>,
    /// Largest constraint violation at `x`.
    pub max_violation: f64,
    /// `||grad f - J^T u - lambda_lower + lambda_upper||_inf` at `x`.
    pub stationarity: f64,
    /// `sum |u_j g_j|` plus the bounds' `lambda |x - bound|`.
    pub complementarity: f64,
    /// Max of stationarity, complementarity and violation.
    pub kkt_residual: f64,
    /// Number of SQP iterations (steps attempted).
    pub iterations: usize,
    /// Objective evaluations, finite-difference ones included.
    pub n_function_evals: usize,
    /// Constraint-vector evaluations, finite-difference ones included.
    pub n_constraint_evals: usize,
    /// Derivative evaluations (gradient and Jacobian together), analytic or by finite
    /// differences; the finite-difference function calls are counted in the two above.
    pub n_gradient_evals: usize,
    /// One record per iteration.
    pub history: Vec<IterationRecord>,
}

impl NlpqlResult {
    /// Whether the final point satisfies the constraints to `feas_tol`.
    pub fn is_feasible(&self, feas_tol: f64) -> bool {
        self.max_violation <= feas_tol
    }
}

/// Outcome of [`solve_multistart`].
#[derive(Debug, Clone, PartialEq)]
pub struct MultistartResult {
    /// One outcome per start, in the order given.
    pub results: Vec<Result<NlpqlResult, OptimError>>,
    /// Index of the best result: the lowest objective among the feasible ones (violation
    /// within `feas_tol`), `None` if no run ended feasible.
    pub best: Option<usize>,
}

impl MultistartResult {
    /// The best feasible result, if any.
    pub fn best(&self) -> Option<&NlpqlResult> {
        self.best.and_then(|i| self.results[i].as_ref().ok())
    }
}

/// Runs [`solve`] from each start and picks the feasible result with the lowest objective.
pub fn solve_multistart<P: NlpProblem + ?Sized>(
    problem: &P,
    starts: &[Vec<f64>],
    options: &NlpqlOptions,
) -> Result<MultistartResult, OptimError> {
    if starts.is_empty() {
        return Err(OptimError::NoStarts);
    }
    validate_options(options)?;
    check_bounds(problem)?;
    let results: Vec<_> = starts.iter().map(|s| solve(problem, s, options)).collect();
    let mut best: Option<(usize, f64)> = None;
    for (i, r) in results.iter().enumerate() {
        if let Ok(r) = r
            && r.is_feasible(options.feas_tol)
            && r.status != NlpqlStatus::NonFiniteValue
            && best.is_none_or(|(_, f)| r.f < f)
        {
            best = Some((i, r.f));
        }
    }
    Ok(MultistartResult {
        results,
        best: best.map(|b| b.0),
    })
}

fn validate_options(o: &NlpqlOptions) -> Result<(), OptimError> {
    let positive = |name: &'static str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(OptimError::InvalidOption {
                name: name.into(),
                value: v.to_string(),
                allowed: "finite, > 0".into(),
            })
        }
    };
    positive("tol", o.tol)?;
    positive("feas_tol", o.feas_tol)?;
    positive("active_tol", o.active_tol)?;
    positive("elastic_penalty", o.elastic_penalty)?;
    positive("qp_tol", o.qp_tol)?;
    if let Some(h) = o.fd_rel_step {
        positive("fd_rel_step", h)?;
    }
    if !(o.armijo > 0.0 && o.armijo < 0.5) {
        return Err(OptimError::InvalidOption {
            name: "armijo".into(),
            value: o.armijo.to_string(),
            allowed: "(0, 0.5)".into(),
        });
    }
    if o.max_line_search == 0 {
        return Err(OptimError::InvalidOption {
            name: "max_line_search".into(),
            value: 0.0.to_string(),
            allowed: ">= 1".into(),
        });
    }
    if o.qp_max_iter == 0 {
        return Err(OptimError::InvalidOption {
            name: "qp_max_iter".into(),
            value: 0.0.to_string(),
            allowed: ">= 1".into(),
        });
    }
    if o.f_unbounded.is_nan() {
        return Err(OptimError::InvalidOption {
            name: "f_unbounded".into(),
            value: o.f_unbounded.to_string(),
            allowed: "not NaN".into(),
        });
    }
    Ok(())
}

fn check_bounds<P: NlpProblem + ?Sized>(problem: &P) -> Result<(Vec<f64>, Vec<f64>), OptimError> {
    let n = problem.dim();
    if n == 0 {
        return Err(OptimError::NoVariables);
    }
    let (lower, upper) = problem.bounds();
    if lower.len() != n {
        return Err(OptimError::DimensionMismatch {
            what: "lower bounds".into(),
            expected: n,
            got: lower.len(),
        });
    }
    if upper.len() != n {
        return Err(OptimError::DimensionMismatch {
            what: "upper bounds".into(),
            expected: n,
            got: upper.len(),
        });
    }
    for i in 0..n {
        let (l, u) = (lower[i], upper[i]);
        // Equal infinite bounds leave no finite point either.
        if l.is_nan() || u.is_nan() || l > u || l == f64::INFINITY || u == f64::NEG_INFINITY {
            return Err(OptimError::InvalidVariableBounds {
                index: i,
                lower: l,
                upper: u,
            });
        }
    }
    Ok((lower, upper))
}

/// The stationarity tolerance: `tol`, but not below ten times the relative error of the
/// finite-difference derivatives where they are in use (`h` forward, `h^2` central), which no
/// iteration could resolve.
fn stationarity_tol<P: NlpProblem + ?Sized>(ev: &Evaluator<'_, P>, options: &NlpqlOptions) -> f64 {
    if !ev.used_fd {
        return options.tol;
    }
    let h = ev.fd_rel_step;
    let fd_error = match ev.fd {
        FiniteDiff::Forward => h,
        FiniteDiff::Central => h * h,
    };
    options.tol.max(10.0 * fd_error)
}

/// KKT measures at a point with the multipliers of a QP solution.
struct Kkt {
    stationarity: f64,
    scaled_stationarity: f64,
    complementarity: f64,
    violation: f64,
}

impl Kkt {
    fn residual(&self) -> f64 {
        self.stationarity
            .max(self.complementarity)
            .max(self.violation)
    }
}

fn max_violation(g: &[f64], n_ineq: usize) -> f64 {
    g.iter()
        .enumerate()
        .map(|(j, &v)| if j < n_ineq { (-v).max(0.0) } else { v.abs() })
        .fold(0.0, f64::max)
}

/// The l1 constraint violation `sum max(0, -g_j) + sum |h_k|`.
fn l1_violation(g: &[f64], n_ineq: usize) -> f64 {
    g.iter()
        .enumerate()
        .map(|(j, &v)| if j < n_ineq { (-v).max(0.0) } else { v.abs() })
        .sum()
}

/// The l1 violation of the linearised constraints `g + J d`.
fn linearised_l1_violation(g: &[f64], jac: &DMatrix<f64>, d: &[f64], n_ineq: usize) -> f64 {
    let lin: Vec<f64> = (0..g.len())
        .map(|j| g[j] + (0..d.len()).map(|i| jac[(j, i)] * d[i]).sum::<f64>())
        .collect();
    l1_violation(&lin, n_ineq)
}

#[allow(clippy::too_many_arguments)]
fn kkt_measures(
    x: &[f64],
    grad: &[f64],
    g: &[f64],
    jac: &DMatrix<f64>,
    lower: &[f64],
    upper: &[f64],
    sol: &QpSolution,
    n_ineq: usize,
) -> Kkt {
    let n = x.len();
    let u = DVector::from_column_slice(&sol.u);
    let jtu = jac.tr_mul(&u);
    let mut stationarity = 0.0f64;
    let mut scaled_stationarity = 0.0f64;
    let mut complementarity = 0.0;
    for i in 0..n {
        let r = grad[i] - jtu[i] - sol.lam_lower[i] + sol.lam_upper[i];
        stationarity = stationarity.max(r.abs());
        scaled_stationarity = scaled_stationarity.max(r.abs() * x[i].abs().max(1.0));
        if lower[i].is_finite() {
            complementarity += sol.lam_lower[i] * (x[i] - lower[i]).abs();
        }
        if upper[i].is_finite() {
            complementarity += sol.lam_upper[i] * (upper[i] - x[i]).abs();
        }
    }
    for j in 0..n_ineq {
        complementarity += (sol.u[j] * g[j]).abs();
    }
    Kkt {
        stationarity,
        scaled_stationarity,
        complementarity,
        violation: max_violation(g, n_ineq),
    }
}

/// Schittkowski's augmented Lagrangian
/// `phi(x, v) = f - sum_{j in J} (v_j g_j - r_j g_j^2 / 2) - sum_{j in K} v_j^2 / (2 r_j)`,
/// `J` = equalities and the inequalities with `g_j <= v_j / r_j`, `K` the rest.
fn merit(f: f64, g: &[f64], v: &[f64], r: &[f64], n_ineq: usize) -> f64 {
    let mut phi = f;
    for j in 0..g.len() {
        if j >= n_ineq || g[j] <= v[j] / r[j] {
            phi -= v[j] * g[j] - 0.5 * r[j] * g[j] * g[j];
        } else {
            phi -= 0.5 * v[j] * v[j] / r[j];
        }
    }
    phi
}

/// Directional derivative of [`merit`] along `(d, u - v)`.
#[allow(clippy::too_many_arguments)]
fn merit_slope(
    grad: &[f64],
    g: &[f64],
    jac: &DMatrix<f64>,
    v: &[f64],
    r: &[f64],
    d: &[f64],
    u: &[f64],
    n_ineq: usize,
) -> f64 {
    let mut slope: f64 = grad.iter().zip(d).map(|(a, b)| a * b).sum();
    for j in 0..g.len() {
        let dv = u[j] - v[j];
        if j >= n_ineq || g[j] <= v[j] / r[j] {
            let gd: f64 = (0..d.len()).map(|i| jac[(j, i)] * d[i]).sum();
            slope -= (v[j] - r[j] * g[j]) * gd + g[j] * dv;
        } else {
            slope -= v[j] / r[j] * dv;
        }
    }
    slope
}

/// Powell's damped BFGS update of `b` with the step `s` and the Lagrangian-gradient change
/// `y`; returns false if the update was skipped (degenerate step).
fn damped_bfgs(b: &mut DMatrix<f64>, s: &DVector<f64>, y: &DVector<f64>, first: bool) -> bool {
    let ss = s.dot(s);
    if ss <= f64::MIN_POSITIVE {
        return false;
    }
    let sy = s.dot(y);
    if first && sy > 0.0 {
        // Shanno-Phua scaling of the initial identity to the curvature seen along s.
        let gamma = y.dot(y) / sy;
        if gamma.is_finite() && gamma > 0.0 {
            *b = DMatrix::identity(b.nrows(), b.ncols()) * gamma;
        }
    }
    let bs = &*b * s;
    let sbs = s.dot(&bs);
    if sbs <= f64::MIN_POSITIVE * 1e10 {
        return false;
    }
    // Powell's damping keeps s^T eta >= 0.2 s^T B s, so B stays positive definite.
    let theta = if sy >= 0.2 * sbs {
        1.0
    } else {
        0.8 * sbs / (sbs - sy)
    };
    let eta = y * theta + &bs * (1.0 - theta);
    let seta = s.dot(&eta);
    if seta.is_nan() || seta <= 0.0 || !seta.is_finite() {
        return false;
    }
    let upd = &*b - &bs * bs.transpose() / sbs + &eta * eta.transpose() / seta;
    if upd.iter().any(|v| !v.is_finite()) {
        return false;
    }
    *b = (&upd + upd.transpose()) * 0.5;
    true
}

/// Above this relaxation the restoration step follows the pure feasibility QP.
const RESTORATION_DELTA: f64 = 0.9;
/// A relaxation variable this close to 1 means the linearisation admits no reduction of the
/// violation at all.
const INFEASIBLE_DELTA: f64 = 1.0 - 1e-6;
/// Range of the merit function's penalty parameters.
const R_MIN: f64 = 1.0;
const R_MAX: f64 = 1e12;
/// Upper limit of the elastic QP's penalty.
const RHO_MAX: f64 = 1e12;

/// Solves the problem from `x0` (projected onto the bounds) by NLPQL.
///
/// Errors on bad input only; every run that starts returns a result whose `status` tells how
/// it ended and whose `x`, `f` are finite.
pub fn solve<P: NlpProblem + ?Sized>(
    problem: &P,
    x0: &[f64],
    options: &NlpqlOptions,
) -> Result<NlpqlResult, OptimError> {
    validate_options(options)?;
    let (lower, upper) = check_bounds(problem)?;
    let n = problem.dim();
    let n_ineq = problem.n_ineq();
    let m = n_ineq + problem.n_eq();
    if x0.len() != n {
        return Err(OptimError::DimensionMismatch {
            what: "start point".into(),
            expected: n,
            got: x0.len(),
        });
    }
    if let Some((index, &value)) = x0.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(OptimError::NonFiniteStart { index, value });
    }
    let fixed: Vec<bool> = (0..n).map(|i| lower[i] == upper[i]).collect();
    let project = |x: &mut [f64]| {
        for i in 0..n {
            x[i] = x[i].clamp(lower[i], upper[i]);
        }
    };
    let default_step = match options.fd {
        FiniteDiff::Forward => f64::EPSILON.sqrt(),
        FiniteDiff::Central => f64::EPSILON.cbrt(),
    };
    let mut ev = Evaluator {
        problem,
        lower: &lower,
        upper: &upper,
        fd: options.fd,
        fd_rel_step: options.fd_rel_step.unwrap_or(default_step),
        force_fd: options.force_finite_differences,
        used_fd: false,
        counters: Counters::default(),
    };

    let mut x = x0.to_vec();
    project(&mut x);
    let mut f = ev.objective(&x);
    let mut g = vec![0.0; m];
    ev.constraints(&x, &mut g);
    if !f.is_finite() {
        return Err(OptimError::NonFiniteAtStart { what: "objective" });
    }
    if g.iter().any(|v| !v.is_finite()) {
        return Err(OptimError::NonFiniteAtStart {
            what: "constraints",
        });
    }
    let mut grad = vec![0.0; n];
    let mut jac = DMatrix::zeros(m, n);
    ev.derivatives(&x, f, &g, &mut grad, &mut jac);
    if grad.iter().any(|v| !v.is_finite()) {
        return Err(OptimError::NonFiniteAtStart {
            what: "objective gradient",
        });
    }
    if jac.iter().any(|v| !v.is_finite()) {
        return Err(OptimError::NonFiniteAtStart {
            what: "constraint Jacobian",
        });
    }

    let mut hess = DMatrix::<f64>::identity(n, n);
    let mut fresh_hessian = true;
    let mut v = vec![0.0; m];
    let mut r = vec![R_MIN; m];
    let mut rho = options.elastic_penalty;
    let mut history = Vec::new();
    let mut last_sol: Option<QpSolution> = None;
    let mut last_kkt = Kkt {
        stationarity: f64::INFINITY,
        scaled_stationarity: f64::INFINITY,
        complementarity: 0.0,
        violation: max_violation(&g, n_ineq),
    };
    let mut status = NlpqlStatus::MaxIterations;
    let mut iterations = 0;

    for k in 0..=options.max_iter {
        let d_lower: Vec<f64> = (0..n).map(|i| lower[i] - x[i]).collect();
        let d_upper: Vec<f64> = (0..n).map(|i| upper[i] - x[i]).collect();
        let data = QpData {
            hessian: &hess,
            grad: &grad,
            g: &g,
            jac: &jac,
            n_ineq,
            d_lower: &d_lower,
            d_upper: &d_upper,
            fixed: &fixed,
        };
        let mut elastic = false;
        let sol = match solve_qp(&data, None, options.qp_max_iter, options.qp_tol) {
            Ok(s) => s,
            Err(QpFailure::Solver(_)) if !fresh_hessian => {
                // Clarabel stalled, typically on an ill-conditioned quasi-Newton matrix:
                // restart this iteration from the identity.
                hess = DMatrix::identity(n, n);
                fresh_hessian = true;
                continue;
            }
            Err(_) if m > 0 => {
                // Inconsistent linearisation (or a clarabel failure on it): NLPQL's relaxed QP.
                elastic = true;
                match solve_qp(&data, Some(rho), options.qp_max_iter, options.qp_tol) {
                    Ok(s) => {
                        rho = (rho * 10.0).min(RHO_MAX);
                        s
                    }
                    Err(_) => {
                        status = NlpqlStatus::QpFailed;
                        break;
                    }
                }
            }
            Err(_) => {
                status = NlpqlStatus::QpFailed;
                break;
            }
        };
        let kkt = kkt_measures(&x, &grad, &g, &jac, &lower, &upper, &sol, n_ineq);
        let converged = !elastic
            && kkt.scaled_stationarity <= stationarity_tol(&ev, options) * f.abs().max(1.0)
            && kkt.complementarity <= options.tol * f.abs().max(1.0)
            && kkt.violation <= options.feas_tol;
        let mut record = IterationRecord {
            iteration: k,
            x: x.clone(),
            f,
            max_violation: kkt.violation,
            kkt_residual: kkt.residual(),
            step_length: 0.0,
            merit: merit(f, &g, &v, &r, n_ineq),
            elastic,
            delta: sol.delta,
        };
        last_kkt = kkt;
        if converged {
            last_sol = Some(sol);
            history.push(record);
            status = NlpqlStatus::Converged;
            break;
        }
        if k == options.max_iter {
            last_sol = Some(sol);
            history.push(record);
            break;
        }
        iterations += 1;

        if elastic {
            // Inconsistent linearisation: a restoration step that reduces the l1 violation
            // theta, along the elastic QP's step or, where that barely relaxes (delta near 1),
            // along the pure feasibility QP's (min delta, objective and curvature dropped), so
            // that a long step the elastic QP merely found too costly is still taken. The
            // huge elastic multipliers are kept out of v and of B.
            let mut dir = sol.d.clone();
            if sol.delta >= RESTORATION_DELTA {
                let eye = DMatrix::<f64>::identity(n, n) * 1e-10;
                let zero = vec![0.0; n];
                let feas = QpData {
                    hessian: &eye,
                    grad: &zero,
                    ..data
                };
                match solve_qp(&feas, Some(1.0), options.qp_max_iter, options.qp_tol) {
                    Ok(fs) if fs.delta >= INFEASIBLE_DELTA => {
                        last_sol = Some(sol);
                        history.push(record);
                        status = NlpqlStatus::Infeasible;
                        break;
                    }
                    Ok(fs) => dir = fs.d,
                    Err(_) => {}
                }
            }
            let theta0 = l1_violation(&g, n_ineq);
            let pred = theta0 - linearised_l1_violation(&g, &jac, &dir, n_ineq);
            let mut alpha = 1.0;
            let mut accepted = None;
            let mut xt = vec![0.0; n];
            let mut gt = vec![0.0; m];
            if pred > 1e-12 * theta0.max(1.0) {
                for _ in 0..options.max_line_search {
                    for i in 0..n {
                        xt[i] = x[i] + alpha * dir[i];
                    }
                    project(&mut xt);
                    let ft = ev.objective(&xt);
                    ev.constraints(&xt, &mut gt);
                    if ft.is_finite()
                        && gt.iter().all(|v| v.is_finite())
                        && l1_violation(&gt, n_ineq) <= theta0 - options.armijo * alpha * pred
                    {
                        accepted = Some(ft);
                        break;
                    }
                    alpha *= 0.5;
                }
            }
            let Some(ft) = accepted else {
                // Not even the violation can be reduced along the linearisation's best
                // direction: a stationary point of the violation, to the accuracy reached.
                last_sol = Some(sol);
                history.push(record);
                status = NlpqlStatus::Infeasible;
                break;
            };
            record.step_length = alpha;
            history.push(record);
            let mut grad_t = vec![0.0; n];
            let mut jac_t = DMatrix::zeros(m, n);
            ev.derivatives(&xt, ft, &gt, &mut grad_t, &mut jac_t);
            if grad_t.iter().chain(jac_t.iter()).any(|v| !v.is_finite()) {
                last_sol = Some(sol);
                status = NlpqlStatus::NonFiniteValue;
                break;
            }
            x.copy_from_slice(&xt);
            f = ft;
            g.copy_from_slice(&gt);
            grad = grad_t;
            jac = jac_t;
            last_sol = Some(sol);
            continue;
        }

        // Penalty update (Schittkowski 1983), then make sure (d, u - v) descends.
        let d = DVector::from_column_slice(&sol.d);
        let dbd = d.dot(&(&hess * &d)).max(f64::MIN_POSITIVE);
        let one_minus_delta = (1.0 - sol.delta).max(1e-8);
        for j in 0..m {
            let sigma = (((k + 1) as f64) / r[j].sqrt()).min(1.0);
            let need = 2.0 * m as f64 * (sol.u[j] - v[j]).powi(2) / (one_minus_delta * dbd);
            r[j] = (sigma * r[j]).max(need).clamp(R_MIN, R_MAX);
        }
        let mut phi0 = merit(f, &g, &v, &r, n_ineq);
        let mut slope = merit_slope(&grad, &g, &jac, &v, &r, &sol.d, &sol.u, n_ineq);
        let mut raises = 0;
        while slope >= 0.0 && raises < 8 && m > 0 {
            r.iter_mut().for_each(|rj| *rj = (*rj * 10.0).min(R_MAX));
            phi0 = merit(f, &g, &v, &r, n_ineq);
            slope = merit_slope(&grad, &g, &jac, &v, &r, &sol.d, &sol.u, n_ineq);
            raises += 1;
        }
        record.merit = phi0;

        // Armijo backtracking with safeguarded quadratic interpolation.
        // Rounding of the merit itself, so that a step at the accuracy floor is not refused.
        let roundoff = 8.0 * f64::EPSILON * (1.0 + phi0.abs());
        let mut alpha = 1.0;
        let mut accepted = None;
        let mut xt = vec![0.0; n];
        let mut gt = vec![0.0; m];
        let mut vt = vec![0.0; m];
        for _ in 0..options.max_line_search {
            for i in 0..n {
                xt[i] = x[i] + alpha * sol.d[i];
            }
            project(&mut xt);
            for j in 0..m {
                vt[j] = v[j] + alpha * (sol.u[j] - v[j]);
            }
            let ft = ev.objective(&xt);
            ev.constraints(&xt, &mut gt);
            if !ft.is_finite() || gt.iter().any(|v| !v.is_finite()) {
                alpha *= 0.1;
                continue;
            }
            let phit = merit(ft, &gt, &vt, &r, n_ineq);
            if phit <= phi0 + options.armijo * alpha * slope.min(0.0) + roundoff {
                accepted = Some((ft, phit));
                break;
            }
            let denom = 2.0 * (phit - phi0 - slope * alpha);
            let alpha_q = if slope < 0.0 && denom > 0.0 {
                -slope * alpha * alpha / denom
            } else {
                0.1 * alpha
            };
            alpha = alpha_q.clamp(0.1 * alpha, 0.5 * alpha);
        }
        let Some((ft, _)) = accepted else {
            history.push(record);
            if fresh_hessian {
                last_sol = Some(sol);
                status = NlpqlStatus::LineSearchFailed;
                break;
            }
            // Retry from the same point with the identity, as NLPQL does.
            hess = DMatrix::identity(n, n);
            fresh_hessian = true;
            r.iter_mut().for_each(|rj| *rj = R_MIN);
            last_sol = Some(sol);
            continue;
        };
        record.step_length = alpha;
        history.push(record);

        // New point: derivatives, then the BFGS update with the new multipliers.
        let mut grad_t = vec![0.0; n];
        let mut jac_t = DMatrix::zeros(m, n);
        ev.derivatives(&xt, ft, &gt, &mut grad_t, &mut jac_t);
        if grad_t.iter().chain(jac_t.iter()).any(|v| !v.is_finite()) {
            last_sol = Some(sol);
            status = NlpqlStatus::NonFiniteValue;
            break;
        }
        let u = DVector::from_column_slice(&sol.u);
        let lag_grad_new = DVector::from_column_slice(&grad_t) - jac_t.tr_mul(&u);
        let lag_grad_old = DVector::from_column_slice(&grad) - jac.tr_mul(&u);
        let s = DVector::from_iterator(n, (0..n).map(|i| xt[i] - x[i]));
        let y = lag_grad_new - lag_grad_old;
        // A step at the rounding level of x carries no curvature information, only noise.
        let negligible = s.amax() <= 1e-13 * x.iter().fold(1.0f64, |a, b| a.max(b.abs()));
        if !negligible && damped_bfgs(&mut hess, &s, &y, fresh_hessian) {
            fresh_hessian = false;
        }
        x.copy_from_slice(&xt);
        f = ft;
        g.copy_from_slice(&gt);
        v.copy_from_slice(&vt);
        grad = grad_t;
        jac = jac_t;
        last_sol = Some(sol);
        if f < options.f_unbounded {
            status = NlpqlStatus::Unbounded;
            last_kkt.violation = max_violation(&g, n_ineq);
            break;
        }
    }

    let sol = last_sol.unwrap_or_else(|| QpSolution {
        d: vec![0.0; n],
        u: vec![0.0; m],
        lam_lower: vec![0.0; n],
        lam_upper: vec![0.0; n],
        delta: 0.0,
    });
    let u_scale = sol.u[..n_ineq].iter().fold(1.0f64, |a, b| a.max(b.abs()));
    let active_inequalities = (0..n_ineq)
        .filter(|&j| sol.u[j] > options.active_tol * u_scale)
        .collect();
    let c = ev.counters;
    Ok(NlpqlResult {
        status,
        x,
        f,
        constraints: g,
        multipliers: sol.u,
        lower_bound_multipliers: sol.lam_lower,
        upper_bound_multipliers: sol.lam_upper,
        active_inequalities,
        max_violation: last_kkt.violation,
        stationarity: last_kkt.stationarity,
        complementarity: last_kkt.complementarity,
        kkt_residual: last_kkt.residual(),
        iterations,
        n_function_evals: c.objective,
        n_constraint_evals: c.constraints,
        n_gradient_evals: c.sweeps,
        history,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // With sufficient curvature (theta = 1) the damped update is plain BFGS and satisfies the
    // secant condition B+ s = y exactly (to rounding); with negative curvature the damping
    // keeps B+ positive definite (Powell 1978).
    #[test]
    fn damped_bfgs_secant_and_positive_definite() {
        let mut b = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let s = DVector::from_column_slice(&[0.3, -0.2]);
        let y = DVector::from_column_slice(&[0.9, -0.1]);
        assert!(s.dot(&y) >= 0.2 * s.dot(&(&b * &s)));
        assert!(damped_bfgs(&mut b, &s, &y, false));
        assert!((&b * &s - &y).amax() < 1e-14);
        let y_neg = DVector::from_column_slice(&[-0.5, 0.4]);
        assert!(damped_bfgs(&mut b, &s, &y_neg, false));
        let eig = b.clone().symmetric_eigen().eigenvalues;
        assert!(eig.iter().all(|&l| l > 0.0), "{eig:?}");
    }

    // The analytic directional derivative of the merit function along (d, u - v) against a
    // central difference of phi(x + t d, v + t (u - v)) for a quadratic f and constraints;
    // both the J branch (g_j <= v_j / r_j) and the K branch occur. Tolerance: the central
    // difference's O(t^2) error with t = 1e-6 on a function of unit size, ~1e-9.
    #[test]
    fn merit_slope_matches_finite_difference() {
        let f = |x: &[f64]| x[0] * x[0] + 2.0 * x[1] * x[1] - x[0] * x[1];
        let gfun = |x: &[f64]| {
            vec![
                x[0] + x[1] - 0.5,
                3.0 - x[0] * x[0] - x[1] * x[1],
                x[0] - x[1] * x[1],
            ]
        };
        let x = [0.4, 0.7];
        let grad = [2.0 * x[0] - x[1], 4.0 * x[1] - x[0]];
        let jac = DMatrix::from_row_slice(
            3,
            2,
            &[1.0, 1.0, -2.0 * x[0], -2.0 * x[1], 1.0, -2.0 * x[1]],
        );
        let g = gfun(&x);
        let v = [0.3, 0.1, 0.0];
        let u = [0.8, 0.0, 0.5];
        let r = [2.0, 1.5, 4.0];
        let d = [0.2, -0.1];
        let n_ineq = 2; // the third constraint is an equality
        // g_0 = 0.6 > v_0/r_0 = 0.15: K branch; g_1 = 2.35 > 0.067: K; equality: J.
        let phi = |t: f64| {
            let xt = [x[0] + t * d[0], x[1] + t * d[1]];
            let vt: Vec<f64> = (0..3).map(|j| v[j] + t * (u[j] - v[j])).collect();
            merit(f(&xt), &gfun(&xt), &vt, &r, n_ineq)
        };
        let t = 1e-6;
        let fd = (phi(t) - phi(-t)) / (2.0 * t);
        let slope = merit_slope(&grad, &g, &jac, &v, &r, &d, &u, n_ineq);
        assert!((fd - slope).abs() < 1e-8, "fd {fd} vs analytic {slope}");
        // Same with multipliers large enough to put the inequalities in the J branch.
        let v2 = [2.0, 5.0, 0.0];
        let phi2 = |t: f64| {
            let xt = [x[0] + t * d[0], x[1] + t * d[1]];
            let vt: Vec<f64> = (0..3).map(|j| v2[j] + t * (u[j] - v2[j])).collect();
            merit(f(&xt), &gfun(&xt), &vt, &r, n_ineq)
        };
        let fd2 = (phi2(t) - phi2(-t)) / (2.0 * t);
        let slope2 = merit_slope(&grad, &g, &jac, &v2, &r, &d, &u, n_ineq);
        assert!((fd2 - slope2).abs() < 1e-8, "fd {fd2} vs analytic {slope2}");
    }
}
