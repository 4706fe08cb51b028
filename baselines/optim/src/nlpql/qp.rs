//! The QP subproblem of one SQP iteration, solved by clarabel.
//!
//! Clarabel solves `min 1/2 y^T P y + q^T y  s.t.  A y + s = b, s in K` with `P` given as its
//! upper triangle in CSC. Every general constraint row is written as `-grad g_j^T d + s = g_j`
//! so that `s = g_j + grad g_j^T d` is the linearised constraint, and the dual `z_j` of that row
//! is directly the Lagrange multiplier `u_j` of `L = f - sum u_j g_j` (clarabel's stationarity
//! reads `P y + q + A^T z = 0`).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::DMatrix;

/// Data of one QP subproblem `min 1/2 d^T B d + grad f^T d` over the linearised constraints.
pub(crate) struct QpData<'a> {
    /// Quasi-Newton Hessian of the Lagrangian (symmetric positive definite), n x n.
    pub hessian: &'a DMatrix<f64>,
    /// Objective gradient at the current point, length n.
    pub grad: &'a [f64],
    /// Constraint values (inequalities then equalities), length m.
    pub g: &'a [f64],
    /// Constraint Jacobian, m x n.
    pub jac: &'a DMatrix<f64>,
    /// Number of inequality constraints (the first rows of `g`).
    pub n_ineq: usize,
    /// Lower bound of the step, `lower - x` (may be -inf).
    pub d_lower: &'a [f64],
    /// Upper bound of the step, `upper - x` (may be +inf).
    pub d_upper: &'a [f64],
    /// Variables with `lower == upper`: their step is fixed at zero by an equality row.
    pub fixed: &'a [bool],
}

/// Solution of a QP subproblem.
#[derive(Debug, Clone)]
pub(crate) struct QpSolution {
    /// The step d, length n.
    pub d: Vec<f64>,
    /// Multipliers of the general constraints (inequalities then equalities), length m.
    pub u: Vec<f64>,
    /// Multipliers of the lower bounds, length n (>= 0).
    pub lam_lower: Vec<f64>,
    /// Multipliers of the upper bounds, length n (>= 0).
    pub lam_upper: Vec<f64>,
    /// Relaxation variable delta of the elastic QP (0 for the plain QP), in [0, 1].
    pub delta: f64,
}

/// Why a QP subproblem gave no usable solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum QpFailure {
    /// Clarabel certified (possibly to reduced accuracy) that the linearisation is inconsistent.
    Infeasible,
    /// Clarabel stopped for another reason (numerical error, iteration limit, ...).
    Solver(SolverStatus),
}

/// One matrix entry in triplet form, before the conversion to CSC.
struct Triplets {
    rows: usize,
    cols: usize,
    entries: Vec<(usize, usize, f64)>,
}

impl Triplets {
    fn new(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            entries: Vec::new(),
        }
    }
    fn push(&mut self, r: usize, c: usize, v: f64) {
        // Exact zeros are structural zeros; dropping them keeps the factorisation small.
        if v != 0.0 {
            self.entries.push((r, c, v));
        }
    }
    fn into_csc(mut self) -> CscMatrix<f64> {
        self.entries
            .sort_by(|a, b| a.1.cmp(&b.1).then(a.0.cmp(&b.0)));
        let mut colptr = vec![0usize; self.cols + 1];
        for &(_, c, _) in &self.entries {
            colptr[c + 1] += 1;
        }
        for c in 0..self.cols {
            colptr[c + 1] += colptr[c];
        }
        let rowval = self.entries.iter().map(|e| e.0).collect();
        let nzval = self.entries.iter().map(|e| e.2).collect();
        CscMatrix::new(self.rows, self.cols, colptr, rowval, nzval)
    }
}

/// Where each bound of the step landed among clarabel's rows.
#[derive(Clone, Copy)]
enum BoundRow {
    None,
    Row(usize),
}

/// Solves the QP subproblem at the tolerance `qp_tol`, and once more at the looser `1e-8`
/// (clarabel's default accuracy) if clarabel stalls at the tight one.
pub(crate) fn solve_qp(
    data: &QpData<'_>,
    elastic: Option<f64>,
    qp_max_iter: u32,
    qp_tol: f64,
) -> Result<QpSolution, QpFailure> {
    match solve_qp_once(data, elastic, qp_max_iter, qp_tol) {
        Err(QpFailure::Solver(_)) if qp_tol < 1e-8 => {
            solve_qp_once(data, elastic, qp_max_iter, 1e-8)
        }
        r => r,
    }
}

/// One clarabel solve of the QP subproblem; `elastic = Some(rho)` adds NLPQL's relaxation variable delta in
/// [0, 1] with the penalty `1/2 rho delta^2`, which relaxes the equalities and the violated
/// inequalities to `(1 - delta) g_j + grad g_j^T d (>=, =) 0` and so is always feasible
/// (d = 0, delta = 1).
fn solve_qp_once(
    data: &QpData<'_>,
    elastic: Option<f64>,
    qp_max_iter: u32,
    qp_tol: f64,
) -> Result<QpSolution, QpFailure> {
    let n = data.grad.len();
    let m = data.g.len();
    let n_ineq = data.n_ineq;
    let nv = if elastic.is_some() { n + 1 } else { n };

    // Objective: P upper triangle, q.
    let mut p = Triplets::new(nv, nv);
    for c in 0..n {
        for r in 0..=c {
            // Symmetrise explicitly: the BFGS update keeps B symmetric only to rounding.
            let v = 0.5 * (data.hessian[(r, c)] + data.hessian[(c, r)]);
            p.push(r, c, v);
        }
    }
    let mut q: Vec<f64> = data.grad.to_vec();
    if let Some(rho) = elastic {
        p.push(n, n, rho);
        q.push(0.0);
    }

    // Constraint rows: zero cone first (equalities, fixed variables), then the nonnegative cone.
    let mut a = Triplets::new(0, nv);
    let mut b: Vec<f64> = Vec::new();
    let mut con_row = vec![0usize; m];
    let mut row = 0usize;
    let relax_col = |gj: f64, violated_or_eq: bool| -> Option<f64> {
        if elastic.is_some() && violated_or_eq && gj != 0.0 {
            Some(gj)
        } else {
            None
        }
    };
    for k in n_ineq..m {
        for c in 0..n {
            a.push(row, c, -data.jac[(k, c)]);
        }
        if let Some(gj) = relax_col(data.g[k], true) {
            a.push(row, n, gj);
        }
        b.push(data.g[k]);
        con_row[k] = row;
        row += 1;
    }
    let mut fixed_row = vec![BoundRow::None; n];
    for i in 0..n {
        if data.fixed[i] {
            a.push(row, i, 1.0);
            b.push(0.0);
            fixed_row[i] = BoundRow::Row(row);
            row += 1;
        }
    }
    let n_zero = row;
    for j in 0..n_ineq {
        for c in 0..n {
            a.push(row, c, -data.jac[(j, c)]);
        }
        if let Some(gj) = relax_col(data.g[j], data.g[j] < 0.0) {
            a.push(row, n, gj);
        }
        b.push(data.g[j]);
        con_row[j] = row;
        row += 1;
    }
    let mut lower_row = vec![BoundRow::None; n];
    let mut upper_row = vec![BoundRow::None; n];
    for i in 0..n {
        if data.fixed[i] {
            continue;
        }
        if data.d_lower[i].is_finite() {
            a.push(row, i, -1.0);
            b.push(-data.d_lower[i]);
            lower_row[i] = BoundRow::Row(row);
            row += 1;
        }
        if data.d_upper[i].is_finite() {
            a.push(row, i, 1.0);
            b.push(data.d_upper[i]);
            upper_row[i] = BoundRow::Row(row);
            row += 1;
        }
    }
    if elastic.is_some() {
        a.push(row, n, -1.0);
        b.push(0.0);
        row += 1;
        a.push(row, n, 1.0);
        b.push(1.0);
        row += 1;
    }
    a.rows = row;
    let n_nonneg = row - n_zero;

    let mut cones = Vec::new();
    if n_zero > 0 {
        cones.push(SupportedConeT::ZeroConeT(n_zero));
    }
    if n_nonneg > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_nonneg));
    }

    let settings = DefaultSettings::<f64> {
        verbose: false,
        max_iter: qp_max_iter,
        tol_gap_abs: qp_tol,
        tol_gap_rel: qp_tol,
        tol_feas: qp_tol,
        tol_ktratio: 1e-8,
        // Every row is finite by construction, so presolve would remove nothing; off keeps
        // the dual vector aligned with our row bookkeeping.
        presolve_enable: false,
        ..DefaultSettings::default()
    };
    let p = p.into_csc();
    let a = a.into_csc();
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|_| QpFailure::Solver(SolverStatus::NumericalError))?;
    solver.solve();
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            return Err(QpFailure::Infeasible);
        }
        s => return Err(QpFailure::Solver(s)),
    }
    if sol.x.iter().chain(sol.z.iter()).any(|v| !v.is_finite()) {
        return Err(QpFailure::Solver(SolverStatus::NumericalError));
    }

    let d = sol.x[..n].to_vec();
    let delta = if elastic.is_some() {
        sol.x[n].clamp(0.0, 1.0)
    } else {
        0.0
    };
    let u: Vec<f64> = con_row.iter().map(|&r| sol.z[r]).collect();
    let mut lam_lower = vec![0.0; n];
    let mut lam_upper = vec![0.0; n];
    for i in 0..n {
        if let BoundRow::Row(r) = lower_row[i] {
            lam_lower[i] = sol.z[r].max(0.0);
        }
        if let BoundRow::Row(r) = upper_row[i] {
            lam_upper[i] = sol.z[r].max(0.0);
        }
        if let BoundRow::Row(r) = fixed_row[i] {
            // Row +d_i = 0 contributes +z e_i to the stationarity, as an upper bound would.
            let z = sol.z[r];
            if z >= 0.0 {
                lam_upper[i] = z;
            } else {
                lam_lower[i] = -z;
            }
        }
    }
    Ok(QpSolution {
        d,
        u,
        lam_lower,
        lam_upper,
        delta,
    })
}
