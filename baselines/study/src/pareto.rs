//! The accel-versus-displacement Pareto front by the epsilon-constraint method: NLPQL on the
//! surrogates for `min peak(x)` s.t. `z_c(x) <= epsilon` over a sweep of `epsilon`.
//!
//! The sweep runs from the smallest z_c the constraint surrogate reaches in the box to the z_c
//! of the unconstrained minimum of the objective; beyond the latter the constraint no longer
//! binds and the front ends. Each limit starts NLPQL from the given starts and from the
//! previous limit's optimum (feasible for the larger limit), so the front's predicted objective
//! cannot rise as the limit grows unless NLPQL fails to improve on a feasible start.

use serde::Serialize;

use ridegym_optim::rsm::RsmModel;

use super::StudyError;
use super::robust::ScenarioStats;
use super::surrogate::optimize_surrogate;

/// A displacement limit far above any z_c (m): the constraint never binds.
const UNBOUNDED_Z_M: f64 = 1.0e3;

/// One point of the front.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParetoPoint {
    /// The limit epsilon on the (statistic of the) displacement, m.
    pub z_limit_m: f64,
    /// The optimum (k_f N m/rad, c_f N s/m, c_r N s/m); `None` if NLPQL found no feasible one.
    pub x: Option<Vec<f64>>,
    /// The surrogate's objective there, m/s^2.
    pub predicted_mean_peak: f64,
    /// The surrogate's displacement there, m.
    pub predicted_z_c: f64,
    /// Whether the displacement constraint is active.
    pub constraint_active: bool,
    /// The point simulated on the training scenarios (filled in by the robust study).
    pub simulated: Option<ScenarioStats>,
}

/// The front at `points` limits `z_lo + (z_hi - z_lo) k / points`, `k = 1..=points` (the last
/// is the unconstrained optimum), with `z_lo` the least predicted z_c in the box and `z_hi`
/// the predicted z_c at the unconstrained optimum. Increasing limit.
pub fn epsilon_sweep(
    objective: &RsmModel,
    constraint: &RsmModel,
    points: usize,
    starts: &[Vec<f64>],
) -> Result<Vec<ParetoPoint>, StudyError> {
    if points < 2 {
        return Err(StudyError::invalid("pareto.points", points, ">= 2"));
    }
    let least_z = optimize_surrogate(constraint, constraint, UNBOUNDED_Z_M, starts)?;
    let free = optimize_surrogate(objective, constraint, UNBOUNDED_Z_M, starts)?;
    let (Some(lo), Some(hi)) = (least_z.best, free.best) else {
        return Err(StudyError::invalid(
            "pareto",
            "no unconstrained optimum",
            "surrogates NLPQL can minimise over the box",
        ));
    };
    let (z_lo, z_hi) = (lo.predicted_objective, hi.predicted_constraint);
    let mut front = Vec::with_capacity(points);
    let mut previous: Option<Vec<f64>> = Some(lo.x);
    for k in 1..points {
        let eps = z_lo + (z_hi - z_lo).max(0.0) * k as f64 / points as f64;
        let mut s = starts.to_vec();
        if let Some(p) = previous.take() {
            s.push(p);
        }
        let opt = optimize_surrogate(objective, constraint, eps, &s)?;
        let point = match &opt.best {
            Some(b) => {
                previous = Some(b.x.clone());
                ParetoPoint {
                    z_limit_m: eps,
                    x: Some(b.x.clone()),
                    predicted_mean_peak: b.predicted_objective,
                    predicted_z_c: b.predicted_constraint,
                    constraint_active: opt.constraint_active,
                    simulated: None,
                }
            }
            None => ParetoPoint {
                z_limit_m: eps,
                x: None,
                predicted_mean_peak: f64::NAN,
                predicted_z_c: f64::NAN,
                constraint_active: false,
                simulated: None,
            },
        };
        front.push(point);
    }
    // The last point: the unconstrained optimum itself, at the limit of its own z_c.
    front.push(ParetoPoint {
        z_limit_m: z_hi.max(z_lo),
        x: Some(hi.x),
        predicted_mean_peak: hi.predicted_objective,
        predicted_z_c: z_hi,
        constraint_active: false,
        simulated: None,
    });
    Ok(front)
}

/// Whether the front's predicted objective never rises as the limit grows (allowing `tol`
/// relative to the objective's size for NLPQL's own tolerance), over the points found.
pub fn is_monotone(front: &[ParetoPoint], tol: f64) -> bool {
    let found: Vec<&ParetoPoint> = front.iter().filter(|p| p.x.is_some()).collect();
    found.windows(2).all(|w| {
        w[0].z_limit_m <= w[1].z_limit_m
            && w[1].predicted_mean_peak
                <= w[0].predicted_mean_peak + tol * w[0].predicted_mean_peak.abs()
    })
}
