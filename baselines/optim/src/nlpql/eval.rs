//! Counted evaluation of the problem functions and their derivatives, with finite-difference
//! fallbacks when the problem provides no analytic derivative.

use nalgebra::DMatrix;

use super::{FiniteDiff, NlpProblem};

/// Evaluation counters, reported in [`super::NlpqlResult`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Counters {
    pub objective: usize,
    pub constraints: usize,
    pub gradient: usize,
    pub jacobian: usize,
    /// Calls of [`Evaluator::derivatives`].
    pub sweeps: usize,
}

/// Wraps a problem with counters and the finite-difference settings.
pub(crate) struct Evaluator<'a, P: NlpProblem + ?Sized> {
    pub problem: &'a P,
    pub lower: &'a [f64],
    pub upper: &'a [f64],
    pub fd: FiniteDiff,
    pub fd_rel_step: f64,
    pub force_fd: bool,
    /// Whether finite differences have been used for any derivative.
    pub used_fd: bool,
    pub counters: Counters,
}

impl<P: NlpProblem + ?Sized> Evaluator<'_, P> {
    /// Objective value, counted.
    pub fn objective(&mut self, x: &[f64]) -> f64 {
        self.counters.objective += 1;
        self.problem.objective(x)
    }

    /// Constraint values (inequalities then equalities), counted.
    pub fn constraints(&mut self, x: &[f64], g: &mut [f64]) {
        g.iter_mut().for_each(|v| *v = 0.0);
        if !g.is_empty() {
            self.counters.constraints += 1;
            self.problem.constraints(x, g);
        }
    }

    /// Objective gradient and constraint Jacobian at `x`, where `f0` and `g0` are the values
    /// at `x` (reused by forward differences). Analytic derivatives are taken when the
    /// problem provides them (and `force_fd` is off), finite differences otherwise.
    pub fn derivatives(
        &mut self,
        x: &[f64],
        f0: f64,
        g0: &[f64],
        grad: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        self.counters.sweeps += 1;
        let m = g0.len();
        let mut need_grad = true;
        let mut need_jac = m > 0;
        if !self.force_fd {
            self.counters.gradient += 1;
            need_grad = !self.problem.gradient(x, grad);
            if need_jac {
                self.counters.jacobian += 1;
                need_jac = !self.problem.constraint_jacobian(x, jac);
            }
        }
        if m == 0 {
            jac.fill(0.0);
        }
        if need_grad || need_jac {
            self.used_fd = true;
            self.finite_differences(x, f0, g0, need_grad, need_jac, grad, jac);
        }
    }

    /// Finite differences along each coordinate, the step `h_i = rel * max(1, |x_i|)` (so it
    /// scales with |x|), one-sided near a bound so that no point outside the box is evaluated.
    #[allow(clippy::too_many_arguments)]
    fn finite_differences(
        &mut self,
        x: &[f64],
        f0: f64,
        g0: &[f64],
        need_grad: bool,
        need_jac: bool,
        grad: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        let n = x.len();
        let m = g0.len();
        let mut xp = x.to_vec();
        let mut gp = vec![0.0; m];
        let mut gm = vec![0.0; m];
        for i in 0..n {
            let h_nom = self.fd_rel_step * x[i].abs().max(1.0);
            let fits_up = x[i] + h_nom <= self.upper[i];
            let fits_down = x[i] - h_nom >= self.lower[i];
            let central = self.fd == FiniteDiff::Central && fits_up && fits_down;
            if central {
                xp[i] = x[i] + h_nom;
                let hp = xp[i] - x[i];
                let fp = if need_grad { self.objective(&xp) } else { 0.0 };
                if need_jac {
                    self.constraints(&xp, &mut gp);
                }
                xp[i] = x[i] - h_nom;
                let hm = x[i] - xp[i];
                let fm = if need_grad { self.objective(&xp) } else { 0.0 };
                if need_jac {
                    self.constraints(&xp, &mut gm);
                }
                let h = hp + hm;
                if need_grad {
                    grad[i] = (fp - fm) / h;
                }
                if need_jac {
                    for j in 0..m {
                        jac[(j, i)] = (gp[j] - gm[j]) / h;
                    }
                }
            } else {
                // Forward difference, or backward where the forward point leaves the box; in
                // a box narrower than the step, the side with more room, shortened to fit.
                let room_up = self.upper[i] - x[i];
                let room_down = x[i] - self.lower[i];
                let step = if fits_up {
                    h_nom
                } else if fits_down {
                    -h_nom
                } else if room_up >= room_down && room_up > 0.0 {
                    room_up
                } else if room_down > 0.0 {
                    -room_down
                } else {
                    h_nom
                };
                xp[i] = x[i] + step;
                // The step actually taken, exactly representable (x + h) - x.
                let h = xp[i] - x[i];
                if need_grad {
                    let fp = self.objective(&xp);
                    grad[i] = (fp - f0) / h;
                }
                if need_jac {
                    self.constraints(&xp, &mut gp);
                    for j in 0..m {
                        jac[(j, i)] = (gp[j] - g0[j]) / h;
                    }
                }
            }
            xp[i] = x[i];
        }
    }
}
