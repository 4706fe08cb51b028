//! Response surfaces (the paper's section 3.2): polynomial metamodels on factors scaled to
//! `[-1, 1]`, fitted by least squares through a Householder QR factorisation, with the fit
//! statistics of the paper's eqs. (8)-(13) plus PRESS, and term selection.
//!
//! ## Model
//!
//! Factor `i` with bounds `[l_i, u_i]` is scaled to `z_i = (2 x_i - l_i - u_i) / (u_i - l_i)`,
//! so `z = -1` at the lower and `+1` at the upper bound. A model is a set of [`Term`]s
//! (`1`, `z_i`, `z_i^2`, `z_i z_j`) and their coefficients: the linear surface of eq. (6) has
//! `1 + d` terms, the full quadratic of eq. (7) `1 + 2d + d(d-1)/2`.
//!
//! ## Fit
//!
//! The `n x p` design matrix `A` (`A_it` = term `t` at sample `i`) is factorised `A = Q R`
//! (nalgebra's Householder QR, thin `Q`), never through the normal equations, and
//! `R beta = Q^T y` is solved by back substitution. Column `t` is declared linearly dependent
//! on the earlier ones when `|R_tt| <= 1e-10 ||A_t||` ([`crate::OptimError::RankDeficient`] names it);
//! `|R_tt| / ||A_t||` is the sine of the angle between column `t` and the span of the columns
//! before it. The hat-matrix diagonal is `h_ii = sum_k Q_ik^2`, which gives the leave-one-out
//! residuals `e_i / (1 - h_ii)` and PRESS without refitting.
//!
//! ## Term selection ([`select_terms`])
//!
//! Every method keeps the intercept, scores a term set by a [`SelectionCriterion`] (PRESS by
//! default; a set that cannot be fitted, or whose criterion is undefined, is skipped), and
//! counts a change as better only when it lowers the criterion by more than
//! `relative_tolerance` times the criterion of the intercept-only model, so that among sets
//! that are equally good to that tolerance the smaller one is kept:
//! - forward stepwise: from `{1}`, add the candidate term that lowers the criterion most, while
//!   that is better;
//! - backward elimination: from all candidates, remove the term whose removal gives the lowest
//!   criterion, while that is not worse by more than the tolerance;
//! - two-at-a-time replacement (after Isight's "Two-At-A-Time Replacement", the paper's "two
//!   replacements at a time"): from `{1}`, repeat, taking the first of these that applies:
//!   1. remove the term whose removal gives the lowest criterion, if that is not worse by
//!      more than the tolerance (so a term made redundant by later ones is dropped);
//!   2. among all sets obtained by replacing one term of the current set by one candidate
//!      outside it, or two terms by two candidates, take the best; make that replacement if
//!      it is better;
//!   3. add the best single candidate if that is better;
//!   4. add the best pair of candidates if that is better (one term alone may not help when
//!      two together do);
//!
//!   and stop when none applies. The intercept is never removed or replaced, and a term set
//!   accepted once is never accepted again (which rules out cycles of removals and
//!   additions). This is our reading of Isight's description ("like sequential replacement,
//!   but two terms are replaced at a time"); Isight's own code is not public.

use crate::OptimError;
use crate::doe::{Design, Factor};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// Relative tolerance of the rank test `|R_tt| <= RANK_TOLERANCE * ||A_t||`.
pub const RANK_TOLERANCE: f64 = 1e-10;

/// One polynomial term in the scaled factors `z` (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Term {
    /// The constant 1.
    Intercept,
    /// `z_i`.
    Linear(usize),
    /// `z_i^2`.
    Square(usize),
    /// `z_i z_j`, `i != j`.
    Interaction(usize, usize),
}

impl Term {
    /// Value at scaled point `z` (indices must be within `z`).
    pub fn eval(&self, z: &[f64]) -> f64 {
        match *self {
            Term::Intercept => 1.0,
            Term::Linear(i) => z[i],
            Term::Square(i) => z[i] * z[i],
            Term::Interaction(i, j) => z[i] * z[j],
        }
    }

    /// Label with factor names, e.g. `1`, `k_f`, `k_f^2`, `k_f*c_r` (`x3` when a name is
    /// missing).
    pub fn label(&self, names: &[&str]) -> String {
        let name = |i: usize| {
            names
                .get(i)
                .map(|s| s.to_string())
                .unwrap_or_else(|| format!("x{i}"))
        };
        match *self {
            Term::Intercept => "1".into(),
            Term::Linear(i) => name(i),
            Term::Square(i) => format!("{}^2", name(i)),
            Term::Interaction(i, j) => format!("{}*{}", name(i), name(j)),
        }
    }

    /// The same term with interaction indices in increasing order.
    pub fn canonical(self) -> Self {
        match self {
            Term::Interaction(i, j) if i > j => Term::Interaction(j, i),
            t => t,
        }
    }

    fn check(&self, d: usize) -> Result<(), OptimError> {
        let bad = |reason: String| OptimError::InvalidTerm {
            term: format!("{self:?}"),
            reason,
        };
        match *self {
            Term::Intercept => Ok(()),
            Term::Linear(i) | Term::Square(i) if i >= d => {
                Err(bad(format!("factor index {i} >= {d} factors")))
            }
            Term::Interaction(i, j) if i.max(j) >= d => {
                Err(bad(format!("factor index {} >= {d} factors", i.max(j))))
            }
            Term::Interaction(i, j) if i == j => Err(bad("use Square(i) for z_i^2".into())),
            _ => Ok(()),
        }
    }
}

/// The linear surface of eq. (6): `1, z_0, ..., z_{d-1}`.
pub fn linear_terms(d: usize) -> Vec<Term> {
    std::iter::once(Term::Intercept)
        .chain((0..d).map(Term::Linear))
        .collect()
}

/// The full quadratic of eq. (7): intercept, `d` linear, `d` square and `d(d-1)/2` interaction
/// terms, in that order.
pub fn quadratic_terms(d: usize) -> Vec<Term> {
    let mut t = linear_terms(d);
    t.extend((0..d).map(Term::Square));
    for i in 0..d {
        for j in i + 1..d {
            t.push(Term::Interaction(i, j));
        }
    }
    t
}

/// Fit statistics on the training samples (the paper's eqs. (8)-(13), PRESS).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitDiagnostics {
    /// Samples `n`.
    pub samples: usize,
    /// Terms of the model, intercept included.
    pub terms: usize,
    /// `W_T = sum (y_i - mean y)^2`, eq. (8) (response units squared).
    pub total_sum_of_squares: f64,
    /// `W_R = sum (yhat_i - mean y)^2`, eq. (9).
    pub regression_sum_of_squares: f64,
    /// `W_E = sum (y_i - yhat_i)^2`, eq. (10).
    pub residual_sum_of_squares: f64,
    /// `R^2 = 1 - W_E / W_T`, eq. (12); `None` when `W_T = 0` (constant response).
    pub r2: Option<f64>,
    /// `R^2_adj = 1 - (1 - R^2)(n - 1)/(n - p - 1)`, eq. (13), `p` = terms other than the
    /// intercept; `None` when `R^2` is undefined or `n <= p + 1`.
    pub r2_adj: Option<f64>,
    /// `PRESS = sum (e_i / (1 - h_ii))^2`, the sum of squared leave-one-out prediction errors;
    /// `None` when some `h_ii` is 1 (a sample the model interpolates whatever its value, e.g.
    /// `n = p`).
    pub press: Option<f64>,
    /// Predicted `R^2 = 1 - PRESS / W_T`; `None` when either is undefined.
    pub r2_pred: Option<f64>,
    /// Root mean square residual `sqrt(W_E / n)` (response units).
    pub rmse: f64,
    /// Largest absolute residual `max |y_i - yhat_i|` (response units).
    pub max_abs_error: f64,
}

/// A fitted response surface: factors (for the scaling), terms and coefficients.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RsmModel {
    factors: Vec<Factor>,
    terms: Vec<Term>,
    coefficients: Vec<f64>,
    diagnostics: FitDiagnostics,
}

/// Checked inputs and the design matrix of a fit.
struct Prepared {
    /// Scaled samples, `n x d`.
    z: DMatrix<f64>,
    y: DVector<f64>,
}

fn prepare(factors: &[Factor], x: &DMatrix<f64>, y: &[f64]) -> Result<Prepared, OptimError> {
    if factors.is_empty() {
        return Err(OptimError::NoFactors);
    }
    for f in factors {
        f.validate()?;
    }
    let d = factors.len();
    if x.ncols() != d {
        return Err(OptimError::DimensionMismatch {
            what: "sample columns (factors)".into(),
            expected: d,
            got: x.ncols(),
        });
    }
    if y.len() != x.nrows() {
        return Err(OptimError::DimensionMismatch {
            what: "responses".into(),
            expected: x.nrows(),
            got: y.len(),
        });
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(OptimError::NonFinite {
            what: "samples".into(),
        });
    }
    if y.iter().any(|v| !v.is_finite()) {
        return Err(OptimError::NonFinite {
            what: "responses".into(),
        });
    }
    let z = DMatrix::from_fn(x.nrows(), d, |i, j| scale(&factors[j], x[(i, j)]));
    Ok(Prepared {
        z,
        y: DVector::from_column_slice(y),
    })
}

fn scale(f: &Factor, x: f64) -> f64 {
    (2.0 * x - f.lower - f.upper) / f.range()
}

fn check_terms(terms: &[Term], d: usize) -> Result<(), OptimError> {
    if terms.is_empty() {
        return Err(OptimError::NoTerms);
    }
    for (k, t) in terms.iter().enumerate() {
        t.check(d)?;
        if terms[..k].iter().any(|s| s.canonical() == t.canonical()) {
            return Err(OptimError::InvalidTerm {
                term: format!("{t:?}"),
                reason: "listed twice".into(),
            });
        }
    }
    Ok(())
}

/// Design matrix: column `t` holds term `t` at every scaled sample.
fn design_matrix(z: &DMatrix<f64>, terms: &[Term]) -> DMatrix<f64> {
    let d = z.ncols();
    let mut row = vec![0.0; d];
    let mut a = DMatrix::zeros(z.nrows(), terms.len());
    for i in 0..z.nrows() {
        for (k, r) in row.iter_mut().enumerate() {
            *r = z[(i, k)];
        }
        for (t, term) in terms.iter().enumerate() {
            a[(i, t)] = term.eval(&row);
        }
    }
    a
}

/// Least squares by QR on design matrix `a`; `labels` name the columns for the rank error.
fn solve_qr(
    a: &DMatrix<f64>,
    y: &DVector<f64>,
    has_intercept: bool,
    labels: &dyn Fn(usize) -> String,
) -> Result<(Vec<f64>, FitDiagnostics), OptimError> {
    let (n, p) = (a.nrows(), a.ncols());
    if n < p {
        return Err(OptimError::Underdetermined {
            samples: n,
            terms: p,
        });
    }
    let qr = a.clone().qr();
    let r = qr.r();
    for t in 0..p {
        let col_norm = a.column(t).norm();
        let r_tt = r[(t, t)].abs();
        // NaN only from overflow of absurd samples: treat as unusable too.
        if r_tt.is_nan() || r_tt <= RANK_TOLERANCE * col_norm {
            return Err(OptimError::RankDeficient {
                term: labels(t),
                position: t,
            });
        }
    }
    let q = qr.q();
    let qty = q.tr_mul(y);
    let beta = r
        .solve_upper_triangular(&qty)
        .ok_or_else(|| OptimError::RankDeficient {
            term: labels(p - 1),
            position: p - 1,
        })?;
    let fitted = a * &beta;
    let resid = y - &fitted;
    let hat: Vec<f64> = (0..n).map(|i| q.row(i).norm_squared()).collect();

    let nf = n as f64;
    let mean = y.sum() / nf;
    let w_t: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    let w_r: f64 = fitted.iter().map(|v| (v - mean).powi(2)).sum();
    let w_e: f64 = resid.norm_squared();
    let r2 = (w_t > 0.0).then(|| 1.0 - w_e / w_t);
    // p of eq. (13) counts the features, not the intercept.
    let features = p - usize::from(has_intercept);
    let r2_adj = r2.and_then(|r2| {
        (n > features + 1).then(|| 1.0 - (1.0 - r2) * (nf - 1.0) / (nf - features as f64 - 1.0))
    });
    // 1 - h_ii below 1e-10: the sample is interpolated; its leave-one-out error is 0/0.
    let press = hat.iter().all(|h| 1.0 - h > 1e-10).then(|| {
        resid
            .iter()
            .zip(&hat)
            .map(|(e, h)| (e / (1.0 - h)).powi(2))
            .sum::<f64>()
    });
    let r2_pred = match (press, w_t > 0.0) {
        (Some(press), true) => Some(1.0 - press / w_t),
        _ => None,
    };
    let diagnostics = FitDiagnostics {
        samples: n,
        terms: p,
        total_sum_of_squares: w_t,
        regression_sum_of_squares: w_r,
        residual_sum_of_squares: w_e,
        r2,
        r2_adj,
        press,
        r2_pred,
        rmse: (w_e / nf).sqrt(),
        max_abs_error: resid.iter().fold(0.0, |m, e| m.max(e.abs())),
    };
    Ok((beta.iter().copied().collect(), diagnostics))
}

impl RsmModel {
    /// Least-squares fit of `terms` to responses `y` at samples `x` (`n x d`, physical units,
    /// row = sample), the factors giving the scaling to `[-1, 1]`.
    pub fn fit(
        factors: &[Factor],
        x: &DMatrix<f64>,
        y: &[f64],
        terms: &[Term],
    ) -> Result<Self, OptimError> {
        let prep = prepare(factors, x, y)?;
        check_terms(terms, factors.len())?;
        let a = design_matrix(&prep.z, terms);
        let names: Vec<&str> = factors.iter().map(|f| f.name.as_str()).collect();
        let (coefficients, diagnostics) =
            solve_qr(&a, &prep.y, terms.contains(&Term::Intercept), &|t| {
                terms[t].label(&names)
            })?;
        Ok(Self {
            factors: factors.to_vec(),
            terms: terms.to_vec(),
            coefficients,
            diagnostics,
        })
    }

    /// [`RsmModel::fit`] on the samples of a design.
    pub fn fit_design(design: &Design, y: &[f64], terms: &[Term]) -> Result<Self, OptimError> {
        Self::fit(design.factors(), design.points(), y, terms)
    }

    /// The factors (their bounds define the scaling).
    pub fn factors(&self) -> &[Factor] {
        &self.factors
    }

    /// The terms, in the order of [`RsmModel::coefficients`].
    pub fn terms(&self) -> &[Term] {
        &self.terms
    }

    /// Coefficients of the terms in the scaled factors `z` (response units).
    pub fn coefficients(&self) -> &[f64] {
        &self.coefficients
    }

    /// Coefficient of `term` (interaction order ignored); `None` if not in the model.
    pub fn coefficient(&self, term: Term) -> Option<f64> {
        self.terms
            .iter()
            .position(|t| t.canonical() == term.canonical())
            .map(|k| self.coefficients[k])
    }

    /// Fit statistics on the training samples.
    pub fn diagnostics(&self) -> &FitDiagnostics {
        &self.diagnostics
    }

    /// The model as text, e.g. `20.9 + 0.12*k_f - 0.03*k_f^2` (in scaled factors).
    pub fn equation(&self) -> String {
        let names: Vec<&str> = self.factors.iter().map(|f| f.name.as_str()).collect();
        let mut s = String::new();
        for (k, (t, c)) in self.terms.iter().zip(&self.coefficients).enumerate() {
            let sign = if *c < 0.0 { "-" } else { "+" };
            let body = match t {
                Term::Intercept => format!("{}", c.abs()),
                _ => format!("{}*{}", c.abs(), t.label(&names)),
            };
            if k == 0 {
                s = if *c < 0.0 { format!("-{body}") } else { body };
            } else {
                s.push_str(&format!(" {sign} {body}"));
            }
        }
        s
    }

    /// The scaled coordinates `z` of a physical point.
    pub fn scaled(&self, x: &[f64]) -> Result<Vec<f64>, OptimError> {
        if x.len() != self.factors.len() {
            return Err(OptimError::DimensionMismatch {
                what: "point".into(),
                expected: self.factors.len(),
                got: x.len(),
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(OptimError::NonFinite {
                what: "point".into(),
            });
        }
        Ok(x.iter()
            .zip(&self.factors)
            .map(|(&v, f)| scale(f, v))
            .collect())
    }

    /// `dz_i / dx_i = 2 / (u_i - l_i)` (1 / factor units).
    fn dz_dx(&self) -> impl Iterator<Item = f64> + '_ {
        self.factors.iter().map(|f| 2.0 / f.range())
    }

    /// Predicted response at physical point `x` (response units). Points outside the factor
    /// bounds are extrapolated.
    pub fn predict(&self, x: &[f64]) -> Result<f64, OptimError> {
        let z = self.scaled(x)?;
        Ok(self
            .terms
            .iter()
            .zip(&self.coefficients)
            .map(|(t, c)| c * t.eval(&z))
            .sum())
    }

    /// Gradient with respect to the physical factors at `x`, written to `out` (response units
    /// per factor unit), by the chain rule through the scaling.
    pub fn gradient(&self, x: &[f64], out: &mut [f64]) -> Result<(), OptimError> {
        let z = self.scaled(x)?;
        if out.len() != z.len() {
            return Err(OptimError::DimensionMismatch {
                what: "gradient output".into(),
                expected: z.len(),
                got: out.len(),
            });
        }
        out.fill(0.0);
        for (t, &c) in self.terms.iter().zip(&self.coefficients) {
            match *t {
                Term::Intercept => {}
                Term::Linear(i) => out[i] += c,
                Term::Square(i) => out[i] += 2.0 * c * z[i],
                Term::Interaction(i, j) => {
                    out[i] += c * z[j];
                    out[j] += c * z[i];
                }
            }
        }
        for (g, s) in out.iter_mut().zip(self.dz_dx()) {
            *g *= s;
        }
        Ok(())
    }

    /// Hessian with respect to the physical factors (`d x d`, response units per factor unit
    /// squared); constant for a quadratic model, `x` is still checked.
    pub fn hessian(&self, x: &[f64]) -> Result<DMatrix<f64>, OptimError> {
        self.scaled(x)?;
        let d = self.factors.len();
        let mut h = DMatrix::zeros(d, d);
        for (t, &c) in self.terms.iter().zip(&self.coefficients) {
            match *t {
                Term::Square(i) => h[(i, i)] += 2.0 * c,
                Term::Interaction(i, j) => {
                    h[(i, j)] += c;
                    h[(j, i)] += c;
                }
                _ => {}
            }
        }
        let s: Vec<f64> = self.dz_dx().collect();
        for i in 0..d {
            for j in 0..d {
                h[(i, j)] *= s[i] * s[j];
            }
        }
        Ok(h)
    }
}

/// What term selection minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum SelectionCriterion {
    /// Sum of squared leave-one-out prediction errors.
    #[default]
    Press,
    /// Residual mean square `W_E / (n - p_total)` (minimising it maximises `R^2_adj`).
    ResidualMeanSquare,
}

/// Term-selection strategy (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum SelectionMethod {
    /// Add the best term while that is better.
    ForwardStepwise,
    /// Remove the least useful term while that is not worse.
    BackwardElimination,
    /// Replace one or two terms at a time, growing the set when adding is better.
    #[default]
    TwoAtATimeReplacement,
}

/// Options of [`select_terms`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionOptions {
    /// Strategy.
    pub method: SelectionMethod,
    /// What is minimised.
    pub criterion: SelectionCriterion,
    /// A change is better when it lowers the criterion by more than this times the
    /// criterion of the intercept-only model (>= 0).
    pub relative_tolerance: f64,
    /// Largest number of terms, intercept included (`None`: no limit but the samples).
    pub max_terms: Option<usize>,
}

impl Default for SelectionOptions {
    fn default() -> Self {
        Self {
            method: SelectionMethod::default(),
            criterion: SelectionCriterion::default(),
            relative_tolerance: 1e-8,
            max_terms: None,
        }
    }
}

/// One accepted step of a term selection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelectionStep {
    /// What was done, e.g. `start`, `add k_f`, `replace c_f by k_f*c_r`, `remove c_r^2`.
    pub action: String,
    /// The term set after the step.
    pub terms: Vec<Term>,
    /// Its criterion value (response units squared, or per degree of freedom).
    pub criterion: f64,
}

/// The selected model and the path to it.
#[derive(Debug, Clone, PartialEq)]
pub struct SelectionResult {
    /// The model fitted on the selected terms (terms in candidate order).
    pub model: RsmModel,
    /// Accepted steps, the first being the starting set.
    pub history: Vec<SelectionStep>,
    /// Term sets fitted during the search.
    pub fits: usize,
}

/// Scores candidate subsets by their column indices into the full candidate matrix.
struct Scorer<'a> {
    a_full: DMatrix<f64>,
    y: &'a DVector<f64>,
    criterion: SelectionCriterion,
    max_terms: usize,
    fits: usize,
}

impl Scorer<'_> {
    fn score(&mut self, cols: &[usize]) -> Option<f64> {
        if cols.len() > self.max_terms {
            return None;
        }
        self.fits += 1;
        let a = self.a_full.select_columns(cols);
        let (_, diag) = solve_qr(&a, self.y, true, &|_| String::new()).ok()?;
        match self.criterion {
            SelectionCriterion::Press => diag.press,
            SelectionCriterion::ResidualMeanSquare => (diag.samples > diag.terms)
                .then(|| diag.residual_sum_of_squares / (diag.samples - diag.terms) as f64),
        }
    }
}

/// Chooses a subset of `candidates` (the intercept is always kept, and added if missing) by
/// `options.method` and fits it. See the module documentation for the exact rules.
pub fn select_terms(
    factors: &[Factor],
    x: &DMatrix<f64>,
    y: &[f64],
    candidates: &[Term],
    options: &SelectionOptions,
) -> Result<SelectionResult, OptimError> {
    let prep = prepare(factors, x, y)?;
    let d = factors.len();
    check_terms(candidates, d)?;
    if !(options.relative_tolerance.is_finite() && options.relative_tolerance >= 0.0) {
        return Err(OptimError::InvalidOption {
            name: "relative_tolerance".into(),
            value: options.relative_tolerance.to_string(),
            allowed: "finite, >= 0".into(),
        });
    }
    if options.max_terms == Some(0) {
        return Err(OptimError::InvalidOption {
            name: "max_terms".into(),
            value: "0".into(),
            allowed: ">= 1 or None".into(),
        });
    }
    // Intercept first, then the others in candidate order.
    let mut cand: Vec<Term> = vec![Term::Intercept];
    cand.extend(candidates.iter().filter(|t| **t != Term::Intercept));
    let names: Vec<&str> = factors.iter().map(|f| f.name.as_str()).collect();
    let label = |k: usize| cand[k].label(&names);
    let mut scorer = Scorer {
        a_full: design_matrix(&prep.z, &cand),
        y: &prep.y,
        criterion: options.criterion,
        max_terms: options.max_terms.unwrap_or(usize::MAX),
        fits: 0,
    };
    let m = cand.len();
    let base = scorer.score(&[0]).ok_or(OptimError::NoFeasibleModel {
        criterion: options.criterion,
    })?;
    let tol = options.relative_tolerance * base;
    let mut history = Vec::new();
    let terms_of = |set: &[usize]| set.iter().map(|&k| cand[k]).collect::<Vec<_>>();
    // Sets are kept sorted so that the intercept stays first and candidates keep their order.
    let with = |set: &[usize], add: &[usize], drop: &[usize]| {
        let mut s: Vec<usize> = set
            .iter()
            .copied()
            .filter(|k| !drop.contains(k))
            .chain(add.iter().copied())
            .collect();
        s.sort_unstable();
        s
    };

    let (mut set, mut current) = match options.method {
        SelectionMethod::BackwardElimination => {
            let all: Vec<usize> = (0..m).collect();
            match scorer.score(&all) {
                Some(c) => (all, c),
                None => {
                    // Report why the full set cannot be used (rank, samples, or PRESS).
                    RsmModel::fit(factors, x, y, &cand)?;
                    return Err(OptimError::NoFeasibleModel {
                        criterion: options.criterion,
                    });
                }
            }
        }
        _ => (vec![0], base),
    };
    history.push(SelectionStep {
        action: "start".into(),
        terms: terms_of(&set),
        criterion: current,
    });

    // Best (criterion, new set, action) over a list of moves.
    type Best = Option<(f64, Vec<usize>, String)>;
    // Sets already accepted are never revisited (see the loop-end argument below).
    let mut visited: HashSet<Vec<usize>> = HashSet::new();
    visited.insert(set.clone());
    let consider = |best: &mut Best,
                    visited: &HashSet<Vec<usize>>,
                    c: Option<f64>,
                    s: Vec<usize>,
                    action: String| {
        if let Some(c) = c
            && best.as_ref().is_none_or(|b| c < b.0)
            && !visited.contains(&s)
        {
            *best = Some((c, s, action));
        }
    };

    // Every accepted step moves to a set never accepted before, and there are finitely many
    // sets, so the loop ends; the cap bounds the work on large candidate lists.
    for _ in 0..10_000 {
        let outside: Vec<usize> = (1..m).filter(|k| !set.contains(k)).collect();
        let inside: Vec<usize> = set.iter().copied().filter(|&k| k != 0).collect();
        let mut best: Best = None;
        match options.method {
            SelectionMethod::ForwardStepwise => {
                for &t in &outside {
                    let s = with(&set, &[t], &[]);
                    let c = scorer.score(&s);
                    consider(&mut best, &visited, c, s, format!("add {}", label(t)));
                }
                match best {
                    Some((c, s, a)) if c < current - tol => {
                        (current, set) = commit(&mut history, &mut visited, c, s, a, &terms_of)
                    }
                    _ => break,
                }
            }
            SelectionMethod::BackwardElimination => {
                for &t in &inside {
                    let s = with(&set, &[], &[t]);
                    let c = scorer.score(&s);
                    consider(&mut best, &visited, c, s, format!("remove {}", label(t)));
                }
                match best {
                    Some((c, s, a)) if c <= current + tol => {
                        (current, set) = commit(&mut history, &mut visited, c, s, a, &terms_of)
                    }
                    _ => break,
                }
            }
            SelectionMethod::TwoAtATimeReplacement => {
                // Prune first: a term whose removal costs no more than the tolerance is
                // dropped (an addition of two terms can make an earlier one redundant).
                for &t in &inside {
                    let s = with(&set, &[], &[t]);
                    let c = scorer.score(&s);
                    consider(&mut best, &visited, c, s, format!("remove {}", label(t)));
                }
                if let Some((c, s, a)) = best.take()
                    && c <= current + tol
                {
                    (current, set) = commit(&mut history, &mut visited, c, s, a, &terms_of);
                    continue;
                }
                for &a in &inside {
                    for &t in &outside {
                        let s = with(&set, &[t], &[a]);
                        let c = scorer.score(&s);
                        consider(
                            &mut best,
                            &visited,
                            c,
                            s,
                            format!("replace {} by {}", label(a), label(t)),
                        );
                    }
                }
                for (ia, &a) in inside.iter().enumerate() {
                    for &b in &inside[ia + 1..] {
                        for (it, &t) in outside.iter().enumerate() {
                            for &u in &outside[it + 1..] {
                                let s = with(&set, &[t, u], &[a, b]);
                                let c = scorer.score(&s);
                                consider(
                                    &mut best,
                                    &visited,
                                    c,
                                    s,
                                    format!(
                                        "replace {}, {} by {}, {}",
                                        label(a),
                                        label(b),
                                        label(t),
                                        label(u)
                                    ),
                                );
                            }
                        }
                    }
                }
                if let Some((c, s, a)) = best.take()
                    && c < current - tol
                {
                    (current, set) = commit(&mut history, &mut visited, c, s, a, &terms_of);
                    continue;
                }
                for &t in &outside {
                    let s = with(&set, &[t], &[]);
                    let c = scorer.score(&s);
                    consider(&mut best, &visited, c, s, format!("add {}", label(t)));
                }
                if let Some((c, s, a)) = best.take()
                    && c < current - tol
                {
                    (current, set) = commit(&mut history, &mut visited, c, s, a, &terms_of);
                    continue;
                }
                for (it, &t) in outside.iter().enumerate() {
                    for &u in &outside[it + 1..] {
                        let s = with(&set, &[t, u], &[]);
                        let c = scorer.score(&s);
                        consider(
                            &mut best,
                            &visited,
                            c,
                            s,
                            format!("add {}, {}", label(t), label(u)),
                        );
                    }
                }
                match best {
                    Some((c, s, a)) if c < current - tol => {
                        (current, set) = commit(&mut history, &mut visited, c, s, a, &terms_of)
                    }
                    _ => break,
                }
            }
        }
    }
    let fits = scorer.fits;
    let model = RsmModel::fit(factors, x, y, &terms_of(&set))?;
    Ok(SelectionResult {
        model,
        history,
        fits,
    })
}

/// Records an accepted step and returns the new (criterion, set).
fn commit(
    history: &mut Vec<SelectionStep>,
    visited: &mut HashSet<Vec<usize>>,
    criterion: f64,
    set: Vec<usize>,
    action: String,
    terms_of: &dyn Fn(&[usize]) -> Vec<Term>,
) -> (f64, Vec<usize>) {
    visited.insert(set.clone());
    history.push(SelectionStep {
        action,
        terms: terms_of(&set),
        criterion,
    });
    (criterion, set)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::doe::{EseOptions, optimal_lhs, paper_factors};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn paper_lhs() -> Design {
        let opts = EseOptions {
            outer_iterations: 20,
            ..EseOptions::default()
        };
        optimal_lhs(&paper_factors(), 40, &opts, 7).unwrap().design
    }

    /// Scaled coordinates computed independently of the module: midpoint and half-range.
    fn z_of(f: &[Factor], x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(f)
            .map(|(v, f)| (v - 0.5 * (f.lower + f.upper)) / (0.5 * (f.upper - f.lower)))
            .collect()
    }

    /// A known full quadratic in z with all ten coefficients non-zero.
    const TRUE_QUAD: [f64; 10] = [20.9, 0.4, -0.25, 0.7, -0.3, 0.15, 0.5, 0.2, -0.6, 0.35];

    fn true_quad(z: &[f64]) -> f64 {
        quadratic_terms(3)
            .iter()
            .zip(TRUE_QUAD)
            .map(|(t, c)| c * t.eval(z))
            .sum()
    }

    fn responses(design: &Design, f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
        design
            .rows()
            .iter()
            .map(|x| f(&z_of(design.factors(), x)))
            .collect()
    }

    #[test]
    fn exact_recovery_of_a_known_quadratic_from_an_lhs() {
        let design = paper_lhs();
        let y = responses(&design, true_quad);
        let model = RsmModel::fit_design(&design, &y, &quadratic_terms(3)).unwrap();
        // Well-conditioned 40 x 10 problem, coefficients O(1): QR recovers them to ~1e-14.
        for (c, t) in model.coefficients().iter().zip(TRUE_QUAD) {
            assert!((c - t).abs() < 1e-9, "{c} vs {t}");
        }
        let diag = model.diagnostics();
        assert!((diag.r2.unwrap() - 1.0).abs() < 1e-12);
        assert!(diag.max_abs_error < 1e-10);
        // Prediction at new physical points.
        let f = paper_factors();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20 {
            let x: Vec<f64> = f.iter().map(|f| f.from_unit(rng.random::<f64>())).collect();
            let want = true_quad(&z_of(&f, &x));
            assert!((model.predict(&x).unwrap() - want).abs() < 1e-9);
        }
    }

    /// Straight line through (0, 1), (1, 3), (2, 2), (3, 5), by hand: slope 5.5/5 = 1.1,
    /// intercept 2.75 - 1.65 = 1.1; residuals (-0.1, 0.8, -1.3, 0.6), W_E = 2.7, W_T = 8.75;
    /// leverages 1/4 + (x - 1.5)^2 / 5 = (0.7, 0.3, 0.3, 0.7), so
    /// PRESS = (0.1/0.3)^2 + (0.8/0.7)^2 + (1.3/0.7)^2 + (0.6/0.3)^2 = 3910/441.
    #[test]
    fn fit_statistics_match_a_hand_computed_line() {
        let f = vec![Factor::continuous("x", 0.0, 3.0).unwrap()];
        let x = DMatrix::from_column_slice(4, 1, &[0.0, 1.0, 2.0, 3.0]);
        let y = [1.0, 3.0, 2.0, 5.0];
        let m = RsmModel::fit(&f, &x, &y, &linear_terms(1)).unwrap();
        let d = m.diagnostics();
        // Exact rational answers; 1e-12 allows for the QR's rounding.
        let tol = 1e-12;
        // In z = (2x - 3)/3: y = 1.1 + 1.1 x = 2.75 + 1.65 z.
        assert!((m.coefficients()[0] - 2.75).abs() < tol);
        assert!((m.coefficients()[1] - 1.65).abs() < tol);
        assert!((d.residual_sum_of_squares - 2.7).abs() < tol);
        assert!((d.total_sum_of_squares - 8.75).abs() < tol);
        assert!((d.regression_sum_of_squares - (8.75 - 2.7)).abs() < tol);
        assert!((d.r2.unwrap() - (1.0 - 2.7 / 8.75)).abs() < tol);
        // eq. (13) with n = 4, p = 1.
        assert!((d.r2_adj.unwrap() - (1.0 - (2.7 / 8.75) * 3.0 / 2.0)).abs() < tol);
        assert!((d.press.unwrap() - 3910.0 / 441.0).abs() < tol);
        assert!((d.r2_pred.unwrap() - (1.0 - 3910.0 / 441.0 / 8.75)).abs() < tol);
        assert!((d.rmse - (2.7f64 / 4.0).sqrt()).abs() < tol);
        assert!((d.max_abs_error - 1.3).abs() < tol);
        let mut g = [0.0];
        m.gradient(&[1.7], &mut g).unwrap();
        assert!((g[0] - 1.1).abs() < tol);
    }

    fn noisy_quadratic(design: &Design, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        responses(design, true_quad)
            .into_iter()
            .map(|v| v + 0.05 * (rng.random::<f64>() - 0.5))
            .collect()
    }

    #[test]
    fn press_equals_explicit_leave_one_out_refits() {
        let design = paper_lhs();
        let y = noisy_quadratic(&design, 1);
        let terms = quadratic_terms(3);
        let model = RsmModel::fit_design(&design, &y, &terms).unwrap();
        let x = design.points();
        let n = x.nrows();
        let mut press = 0.0;
        for i in 0..n {
            let keep: Vec<usize> = (0..n).filter(|&k| k != i).collect();
            let xi = x.select_rows(&keep);
            let yi: Vec<f64> = keep.iter().map(|&k| y[k]).collect();
            let mi = RsmModel::fit(design.factors(), &xi, &yi, &terms).unwrap();
            let pred = mi.predict(&design.point(i).unwrap()).unwrap();
            press += (y[i] - pred).powi(2);
        }
        let got = model.diagnostics().press.unwrap();
        // Independent of the hat-matrix shortcut; both well conditioned: 1e-9 relative.
        assert!((got - press).abs() <= 1e-9 * press, "{got} vs {press}");
        let w_t = model.diagnostics().total_sum_of_squares;
        assert!((model.diagnostics().r2_pred.unwrap() - (1.0 - press / w_t)).abs() < 1e-9);
    }

    #[test]
    fn gradient_and_hessian_match_central_differences() {
        let design = paper_lhs();
        let y = noisy_quadratic(&design, 2);
        let model = RsmModel::fit_design(&design, &y, &quadratic_terms(3)).unwrap();
        let f = paper_factors();
        let x0 = [4700.0, 4100.0, 8000.0];
        let mut g = [0.0; 3];
        model.gradient(&x0, &mut g).unwrap();
        let h = model.hessian(&x0).unwrap();
        for i in 0..3 {
            // A quadratic has zero third derivative, so central differences are exact but for
            // rounding: ~eps |y| / step = 2e-16 * 21 / 1 ~ 5e-15 per unit, far below 1e-8.
            let step = 1e-3 * f[i].range();
            let (mut xp, mut xm) = (x0, x0);
            xp[i] += step;
            xm[i] -= step;
            let fd = (model.predict(&xp).unwrap() - model.predict(&xm).unwrap()) / (2.0 * step);
            assert!(
                (g[i] - fd).abs() <= 1e-8 * g[i].abs().max(1e-6),
                "{} vs {fd}",
                g[i]
            );
            let (mut gp, mut gm) = ([0.0; 3], [0.0; 3]);
            model.gradient(&xp, &mut gp).unwrap();
            model.gradient(&xm, &mut gm).unwrap();
            for j in 0..3 {
                let fd = (gp[j] - gm[j]) / (2.0 * step);
                assert!((h[(j, i)] - fd).abs() <= 1e-8 * h[(j, i)].abs().max(1e-9));
            }
        }
        // Symmetric.
        assert_eq!(h, h.transpose());
    }

    /// y = 3 + 2 z0 - 1.5 z2^2 + 0.8 z0 z1, noise free, candidates: the full quadratic.
    #[test]
    fn every_selection_method_recovers_a_sparse_term_set() {
        let design = paper_lhs();
        let y = responses(&design, |z| {
            3.0 + 2.0 * z[0] - 1.5 * z[2] * z[2] + 0.8 * z[0] * z[1]
        });
        let truth = vec![
            Term::Intercept,
            Term::Linear(0),
            Term::Square(2),
            Term::Interaction(0, 1),
        ];
        for method in [
            SelectionMethod::ForwardStepwise,
            SelectionMethod::BackwardElimination,
            SelectionMethod::TwoAtATimeReplacement,
        ] {
            for criterion in [
                SelectionCriterion::Press,
                SelectionCriterion::ResidualMeanSquare,
            ] {
                let opts = SelectionOptions {
                    method,
                    criterion,
                    ..SelectionOptions::default()
                };
                let sel = select_terms(
                    design.factors(),
                    design.points(),
                    &y,
                    &quadratic_terms(3),
                    &opts,
                )
                .unwrap();
                let mut got = sel.model.terms().to_vec();
                got.sort();
                assert_eq!(got, truth, "{method:?} {criterion:?}: {:?}", sel.history);
                assert!((sel.model.coefficient(Term::Square(2)).unwrap() + 1.5).abs() < 1e-9);
            }
        }
    }

    /// Samples of four factors with a = 0.8 t + 0.1 s, b = 0.8 t - 0.1 s (nearly equal),
    /// c = 0.8 s + 0.2 r, and w = w_of(r, q), from uniform t, s, r, q on [-1, 1].
    fn trap_samples(w_of: impl Fn(f64, f64) -> f64) -> (Vec<Factor>, DMatrix<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let n = 30;
        let mut u = || 2.0 * rng.random::<f64>() - 1.0;
        let mut rows = Vec::new();
        for _ in 0..n {
            let (t, s, r, q) = (u(), u(), u(), u());
            rows.extend([
                0.8 * t + 0.1 * s,
                0.8 * t - 0.1 * s,
                0.8 * s + 0.2 * r,
                w_of(r, q),
            ]);
        }
        let f = ["a", "b", "c", "w"]
            .iter()
            .map(|n| Factor::continuous(*n, -1.0, 1.0).unwrap())
            .collect();
        (f, DMatrix::from_row_slice(n, 4, &rows))
    }

    fn run_selection(
        f: &[Factor],
        x: &DMatrix<f64>,
        y: &[f64],
        method: SelectionMethod,
    ) -> SelectionResult {
        let opts = SelectionOptions {
            method,
            ..SelectionOptions::default()
        };
        select_terms(f, x, y, &linear_terms(4), &opts).unwrap()
    }

    fn sorted_terms(sel: &SelectionResult) -> Vec<Term> {
        let mut t = sel.model.terms().to_vec();
        t.sort();
        t
    }

    /// y = a - b = 0.2 s. c is the single term most correlated with y, and w (= 0.7 r +
    /// 0.3 q) then explains most of what c leaves (the r part), so greedy selection builds
    /// {1, c, w}; the exact model {1, a, b} differs from it in both terms, which only a
    /// two-term replacement reaches in one step. Forward selection keeps c for good.
    #[test]
    fn two_at_a_time_replacement_swaps_two_terms_out_of_a_greedy_trap() {
        let (f, x) = trap_samples(|r, q| 0.7 * r + 0.3 * q);
        let y: Vec<f64> = (0..x.nrows()).map(|i| x[(i, 0)] - x[(i, 1)]).collect();
        let two = run_selection(&f, &x, &y, SelectionMethod::TwoAtATimeReplacement);
        let actions: Vec<&str> = two.history.iter().map(|s| s.action.as_str()).collect();
        assert_eq!(
            actions,
            ["start", "add c", "add w", "replace c, w by a, b"],
            "{:?}",
            two.history
        );
        assert_eq!(
            sorted_terms(&two),
            [Term::Intercept, Term::Linear(0), Term::Linear(1)]
        );
        let fwd = run_selection(&f, &x, &y, SelectionMethod::ForwardStepwise);
        assert!(
            fwd.model.terms().contains(&Term::Linear(2)),
            "{:?}",
            fwd.history
        );
        // The criterion decreases at every accepted step and ends at the model's PRESS.
        assert!(
            two.history
                .windows(2)
                .all(|w| w[1].criterion < w[0].criterion)
        );
        let last = two.history.last().unwrap();
        assert_eq!(last.terms, two.model.terms());
        assert!((last.criterion - two.model.diagnostics().press.unwrap()).abs() < 1e-12);
    }

    /// Same trap with an unrelated w: nothing helps after c alone, only the pair {a, b}
    /// does, and c, now redundant, is pruned.
    #[test]
    fn two_at_a_time_adds_a_pair_and_prunes_the_redundant_term() {
        let (f, x) = trap_samples(|_, q| q);
        let y: Vec<f64> = (0..x.nrows()).map(|i| x[(i, 0)] - x[(i, 1)]).collect();
        let two = run_selection(&f, &x, &y, SelectionMethod::TwoAtATimeReplacement);
        let actions: Vec<&str> = two.history.iter().map(|s| s.action.as_str()).collect();
        assert_eq!(
            actions,
            ["start", "add c", "add a, b", "remove c"],
            "{:?}",
            two.history
        );
        assert_eq!(
            sorted_terms(&two),
            [Term::Intercept, Term::Linear(0), Term::Linear(1)]
        );
        // A removal may cost up to the tolerance; here both criteria are rounding-level.
        let tol = SelectionOptions::default().relative_tolerance * two.history[0].criterion;
        assert!(two.history[3].criterion <= two.history[2].criterion + tol);
    }

    #[test]
    fn duplicated_points_are_rank_deficient_and_few_samples_are_rejected() {
        let design = paper_lhs();
        // 6 distinct points, each twice: 12 samples but rank <= 6 < 10 terms.
        let rows: Vec<usize> = (0..12).map(|i| i % 6).collect();
        let x = design.points().select_rows(&rows);
        let y: Vec<f64> = (0..12).map(|i| i as f64).collect();
        let err = RsmModel::fit(design.factors(), &x, &y, &quadratic_terms(3)).unwrap_err();
        // Columns 0..5 (1, z0..z2, z0^2, z1^2) are independent on 6 points in general
        // position; column 6 (c_r^2) is the first that cannot be.
        assert_eq!(
            err,
            OptimError::RankDeficient {
                term: "c_r^2".into(),
                position: 6
            }
        );
        let x8 = design.points().rows(0, 8).into_owned();
        assert_eq!(
            RsmModel::fit(design.factors(), &x8, &y[..8], &quadratic_terms(3)),
            Err(OptimError::Underdetermined {
                samples: 8,
                terms: 10
            })
        );
        // Other typed errors.
        let f = design.factors();
        let xs = design.points();
        let y40 = vec![1.0; 40];
        assert!(matches!(
            RsmModel::fit(f, xs, &y40[..39], &linear_terms(3)),
            Err(OptimError::DimensionMismatch { .. })
        ));
        let mut ynan = y40.clone();
        ynan[3] = f64::NAN;
        assert!(matches!(
            RsmModel::fit(f, xs, &ynan, &linear_terms(3)),
            Err(OptimError::NonFinite { .. })
        ));
        for bad in [
            vec![Term::Intercept, Term::Linear(3)],
            vec![Term::Interaction(1, 1)],
            vec![Term::Interaction(0, 1), Term::Interaction(1, 0)],
        ] {
            assert!(matches!(
                RsmModel::fit(f, xs, &y40, &bad),
                Err(OptimError::InvalidTerm { .. })
            ));
        }
        assert_eq!(RsmModel::fit(f, xs, &y40, &[]), Err(OptimError::NoTerms));
        // A constant response: R2 undefined, not NaN.
        let m = RsmModel::fit(f, xs, &y40, &linear_terms(3)).unwrap();
        assert_eq!(m.diagnostics().r2, None);
        assert_eq!(m.diagnostics().r2_pred, None);
        assert!(matches!(
            m.predict(&[1.0, 2.0]),
            Err(OptimError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            m.predict(&[f64::INFINITY, 2.0, 3.0]),
            Err(OptimError::NonFinite { .. })
        ));
        // A saturated fit (n = p): PRESS undefined.
        let x10 = design.points().rows(0, 10).into_owned();
        let y10: Vec<f64> = (0..10).map(|i| (i * i) as f64).collect();
        let sat = RsmModel::fit(f, &x10, &y10, &quadratic_terms(3)).unwrap();
        assert_eq!(sat.diagnostics().press, None);
        assert_eq!(sat.diagnostics().r2_adj, None);
    }

    #[test]
    fn qr_equals_normal_equations_on_a_well_conditioned_problem() {
        let design = paper_lhs();
        let y = noisy_quadratic(&design, 3);
        let terms = quadratic_terms(3);
        let model = RsmModel::fit_design(&design, &y, &terms).unwrap();
        let z = DMatrix::from_fn(40, 3, |i, j| {
            z_of(design.factors(), &design.point(i).unwrap())[j]
        });
        let a = DMatrix::from_fn(40, 10, |i, t| {
            let row: Vec<f64> = z.row(i).iter().copied().collect();
            terms[t].eval(&row)
        });
        let ata = a.tr_mul(&a);
        let aty = a.tr_mul(&DVector::from_column_slice(&y));
        let beta = ata.cholesky().unwrap().solve(&aty);
        // cond(A^T A) is O(10-100) on an optimal LHS, so the normal equations lose only
        // ~1e-14; 1e-8 is the brief's bound.
        for (c, b) in model.coefficients().iter().zip(beta.iter()) {
            assert!((c - b).abs() < 1e-8, "{c} vs {b}");
        }
    }

    #[test]
    fn paper_quadratic_term_counts_and_equation() {
        assert_eq!(linear_terms(3).len(), 4);
        assert_eq!(quadratic_terms(3).len(), 10);
        assert_eq!(quadratic_terms(5).len(), 1 + 5 + 5 + 10);
        let names = ["k_f", "c_f", "c_r"];
        assert_eq!(Term::Interaction(0, 2).label(&names), "k_f*c_r");
        let design = paper_lhs();
        let y = responses(&design, |z| 2.0 - 0.5 * z[0]);
        let m = RsmModel::fit_design(&design, &y, &linear_terms(3)).unwrap();
        // "c0 - c1*k_f + c2*c_f + c3*c_r" with c0 = 2, c1 = 0.5 to rounding.
        let eq = m.equation();
        let tokens: Vec<&str> = eq.split_whitespace().collect();
        assert_eq!(tokens.len(), 7, "{eq}");
        assert!((tokens[0].parse::<f64>().unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(tokens[1], "-");
        let (c1, name) = tokens[2].split_once('*').unwrap();
        assert_eq!(name, "k_f");
        assert!((c1.parse::<f64>().unwrap() - 0.5).abs() < 1e-12);
    }
}
