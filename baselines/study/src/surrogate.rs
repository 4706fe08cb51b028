//! Optimisation of a response-surface surrogate: NLPQL from several starts and a
//! full-factorial grid search, both for `min f(x)` s.t. `z_c(x) <= z_limit` and the factor
//! bounds (Algorithm 1 of the paper, on fitted [`RsmModel`]s).

use nalgebra::DMatrix;
use serde::Serialize;

use super::StudyError;
use ridegym_optim::doe::full_factorial;
use ridegym_optim::nlpql::{NlpProblem, NlpqlOptions, NlpqlStatus, solve_multistart};
use ridegym_optim::rsm::RsmModel;

/// A point of the factor space with the surrogates' predictions there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PredictedPoint {
    /// Factor values (physical units: k_f N m/rad, c_f and c_r N s/m).
    pub x: Vec<f64>,
    /// Predicted objective (mean acceleration peak, m/s^2).
    pub predicted_objective: f64,
    /// Predicted constraint response (mean displacement peak z_c, m).
    pub predicted_constraint: f64,
}

/// One NLPQL run of [`optimize_surrogate`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartRun {
    /// Start point (physical units).
    pub start: Vec<f64>,
    /// How the run ended; `None` when the solver rejected the input (see `error`).
    pub status: Option<NlpqlStatus>,
    /// Final point (physical units), if the run produced one.
    pub x: Option<Vec<f64>>,
    /// Predicted objective there.
    pub objective: Option<f64>,
    /// Whether the final point satisfies the constraint and bounds.
    pub feasible: bool,
    /// SQP iterations.
    pub iterations: usize,
    /// The solver's error message, if it rejected the input.
    pub error: Option<String>,
}

/// Outcome of [`optimize_surrogate`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurrogateOptimum {
    /// The feasible run with the lowest predicted objective; `None` if no run ended
    /// feasible (then `message` says why).
    pub best: Option<PredictedPoint>,
    /// Status of the best run.
    pub best_status: Option<NlpqlStatus>,
    /// Whether the displacement constraint is active at the best point (judged from its
    /// multiplier, or `g` within 1e-6 of 0 relative to the limit).
    pub constraint_active: bool,
    /// Multiplier of the displacement constraint at the best point (objective units per unit
    /// of the scaled constraint `(z_limit - z_c) / z_limit`).
    pub constraint_multiplier: Option<f64>,
    /// The displacement limit used, m.
    pub z_limit_m: f64,
    /// Every run, in the order of the starts.
    pub runs: Vec<StartRun>,
    /// Human-readable summary (e.g. why no optimum was found).
    pub message: String,
}

/// NLPQL's view of the surrogate problem, in the scaled factors `s = (2 x - l - u)/(u - l)`
/// in `[-1, 1]` (NLPQL assumes unit-scale variables), with the constraint scaled to
/// `g(s) = (z_limit - z_c(x)) / z_limit >= 0` (dimensionless).
struct SurrogateProblem<'a> {
    objective: &'a RsmModel,
    constraint: &'a RsmModel,
    z_limit: f64,
    mid: Vec<f64>,
    half: Vec<f64>,
}

impl<'a> SurrogateProblem<'a> {
    fn new(
        objective: &'a RsmModel,
        constraint: &'a RsmModel,
        z_limit: f64,
    ) -> Result<Self, StudyError> {
        let fo = objective.factors();
        let fc = constraint.factors();
        if fo.len() != fc.len()
            || fo
                .iter()
                .zip(fc)
                .any(|(a, b)| a.lower != b.lower || a.upper != b.upper)
        {
            return Err(StudyError::InvalidOption {
                name: "constraint model".into(),
                value: "factors differing from the objective model's".into(),
                allowed: "models fitted on the same factors and bounds".into(),
            });
        }
        if !(z_limit.is_finite() && z_limit > 0.0) {
            return Err(StudyError::InvalidOption {
                name: "z_limit_m".into(),
                value: z_limit.to_string(),
                allowed: "finite, > 0".into(),
            });
        }
        Ok(Self {
            objective,
            constraint,
            z_limit,
            mid: fo.iter().map(|f| 0.5 * (f.lower + f.upper)).collect(),
            half: fo.iter().map(|f| 0.5 * f.range()).collect(),
        })
    }

    fn to_x(&self, s: &[f64]) -> Vec<f64> {
        s.iter()
            .zip(self.mid.iter().zip(&self.half))
            .map(|(s, (m, h))| m + s * h)
            .collect()
    }

    /// `to_x` of a solver result: onto the box, and within 1e-9 (of the half range) of a
    /// bound exactly on it, so that an optimum at a bound prints as the bound.
    fn to_x_snapped(&self, s: &[f64]) -> Vec<f64> {
        let s: Vec<f64> = s
            .iter()
            .map(|&v| {
                let v = v.clamp(-1.0, 1.0);
                if (1.0 - v.abs()) < 1e-9 {
                    v.signum()
                } else {
                    v
                }
            })
            .collect();
        self.to_x(&s)
    }

    fn to_s(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(self.mid.iter().zip(&self.half))
            .map(|(x, (m, h))| (x - m) / h)
            .collect()
    }
}

impl NlpProblem for SurrogateProblem<'_> {
    fn dim(&self) -> usize {
        self.mid.len()
    }
    fn n_ineq(&self) -> usize {
        1
    }
    fn n_eq(&self) -> usize {
        0
    }
    fn objective(&self, s: &[f64]) -> f64 {
        // A failed prediction (wrong length or non-finite point) becomes NaN, which NLPQL
        // reports as NonFiniteValue rather than using it.
        self.objective.predict(&self.to_x(s)).unwrap_or(f64::NAN)
    }
    fn constraints(&self, s: &[f64], g: &mut [f64]) {
        let zc = self.constraint.predict(&self.to_x(s)).unwrap_or(f64::NAN);
        g[0] = (self.z_limit - zc) / self.z_limit;
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-1.0; self.dim()], vec![1.0; self.dim()])
    }
    fn gradient(&self, s: &[f64], out: &mut [f64]) -> bool {
        if self.objective.gradient(&self.to_x(s), out).is_err() {
            return false;
        }
        for (g, h) in out.iter_mut().zip(&self.half) {
            *g *= h;
        }
        true
    }
    fn constraint_jacobian(&self, s: &[f64], out: &mut DMatrix<f64>) -> bool {
        let mut g = vec![0.0; self.dim()];
        if self.constraint.gradient(&self.to_x(s), &mut g).is_err() {
            return false;
        }
        for (i, (gi, h)) in g.iter().zip(&self.half).enumerate() {
            out[(0, i)] = -gi * h / self.z_limit;
        }
        true
    }
}

fn predicted(
    objective: &RsmModel,
    constraint: &RsmModel,
    x: Vec<f64>,
) -> Result<PredictedPoint, StudyError> {
    let f = objective
        .predict(&x)
        .map_err(|e| StudyError::fit("objective", "predict", e))?;
    let z = constraint
        .predict(&x)
        .map_err(|e| StudyError::fit("constraint", "predict", e))?;
    Ok(PredictedPoint {
        x,
        predicted_objective: f,
        predicted_constraint: z,
    })
}

/// Minimises the `objective` surrogate subject to `constraint(x) <= z_limit_m` and the
/// factor bounds by NLPQL with the surrogates' analytic gradients, from each of `starts`
/// (physical units; projected onto the box). Returns the best feasible run; an infeasible
/// problem gives `best = None` and a message, never a NaN optimum.
pub fn optimize_surrogate(
    objective: &RsmModel,
    constraint: &RsmModel,
    z_limit_m: f64,
    starts: &[Vec<f64>],
) -> Result<SurrogateOptimum, StudyError> {
    let problem = SurrogateProblem::new(objective, constraint, z_limit_m)?;
    if starts.is_empty() {
        return Err(StudyError::InvalidOption {
            name: "starts".into(),
            value: "none".into(),
            allowed: "at least one start point".into(),
        });
    }
    let d = problem.dim();
    if let Some(bad) = starts.iter().find(|s| s.len() != d) {
        return Err(StudyError::InvalidOption {
            name: "start point".into(),
            value: format!("{} components", bad.len()),
            allowed: format!("{d} components"),
        });
    }
    let s_starts: Vec<Vec<f64>> = starts.iter().map(|x| problem.to_s(x)).collect();
    let options = NlpqlOptions {
        // The scaled constraint is O(0.1..1); 1e-9 is far below the surrogate's own error.
        feas_tol: 1e-9,
        ..NlpqlOptions::default()
    };
    let multi = solve_multistart(&problem, &s_starts, &options).map_err(StudyError::Nlpql)?;
    let mut runs = Vec::with_capacity(starts.len());
    for (start, r) in starts.iter().zip(&multi.results) {
        runs.push(match r {
            Ok(r) => StartRun {
                start: start.clone(),
                status: Some(r.status),
                x: Some(problem.to_x_snapped(&r.x)),
                objective: Some(r.f),
                feasible: r.is_feasible(options.feas_tol),
                iterations: r.iterations,
                error: None,
            },
            Err(e) => StartRun {
                start: start.clone(),
                status: None,
                x: None,
                objective: None,
                feasible: false,
                iterations: 0,
                error: Some(e.to_string()),
            },
        });
    }
    let Some(best) = multi.best() else {
        let statuses: Vec<String> = runs
            .iter()
            .map(|r| match (&r.status, &r.error) {
                (Some(s), _) => format!("{s:?}"),
                (None, Some(e)) => e.clone(),
                (None, None) => "no result".into(),
            })
            .collect();
        return Ok(SurrogateOptimum {
            best: None,
            best_status: None,
            constraint_active: false,
            constraint_multiplier: None,
            z_limit_m,
            runs,
            message: format!(
                "no NLPQL run ended feasible for z_c <= {z_limit_m:.4} m (statuses: {}); the \
                 predicted z_c may exceed the limit everywhere in the box",
                statuses.join(", ")
            ),
        });
    };
    let x = problem.to_x_snapped(&best.x);
    let point = predicted(objective, constraint, x)?;
    let multiplier = best.multipliers.first().copied();
    let active = !best.active_inequalities.is_empty()
        || best.constraints.first().is_some_and(|g| g.abs() < 1e-6);
    let message = format!(
        "{:?} after {} iterations; constraint z_c <= {:.4} m {}",
        best.status,
        best.iterations,
        z_limit_m,
        if active { "active" } else { "inactive" }
    );
    Ok(SurrogateOptimum {
        best: Some(point),
        best_status: Some(best.status),
        constraint_active: active,
        constraint_multiplier: multiplier,
        z_limit_m,
        runs,
        message,
    })
}

/// Evaluates the surrogates on the `levels^d` full factorial over the factor bounds (bounds
/// included) and returns the grid point with the lowest predicted objective among those with
/// `constraint <= z_limit_m`; `None` if no grid point is feasible. Ties go to the first point
/// in the factorial's lexicographic order.
pub fn grid_search_surrogate(
    objective: &RsmModel,
    constraint: &RsmModel,
    z_limit_m: f64,
    levels: usize,
) -> Result<Option<PredictedPoint>, StudyError> {
    SurrogateProblem::new(objective, constraint, z_limit_m)?;
    let factors = objective.factors();
    let grid = full_factorial(factors, &vec![levels; factors.len()]).map_err(StudyError::Design)?;
    let mut best: Option<PredictedPoint> = None;
    for x in grid.rows() {
        let p = predicted(objective, constraint, x)?;
        if !(p.predicted_objective.is_finite() && p.predicted_constraint.is_finite()) {
            continue;
        }
        if p.predicted_constraint <= z_limit_m
            && best
                .as_ref()
                .is_none_or(|b| p.predicted_objective < b.predicted_objective)
        {
            best = Some(p);
        }
    }
    Ok(best)
}
