//! The continuous algebraic Riccati equation (CARE) and the LQR gain.
//!
//! Solves `A^T P + P A - P B R^-1 B^T P + Q = 0` for the stabilising solution `P` (the one that
//! makes `A - B K`, `K = R^-1 B^T P`, Hurwitz), as needed by the infinite-horizon LQR
//! `J = 1/2 integral (x^T Q x + u^T R u) dt` of the paper's equation (5).
//!
//! # Method
//!
//! 1. **Input checks**: dimensions, finiteness, `R` symmetric positive definite (Cholesky),
//!    `Q` symmetric positive semidefinite (symmetric eigenvalues).
//! 2. **Existence checks**: a stabilising solution exists iff `(A, B)` is stabilisable and the
//!    Hamiltonian `H = [A, -G; -Q, -A^T]`, `G = B R^-1 B^T`, has no eigenvalue on the imaginary
//!    axis (with `Q >= 0` this is the condition that `(Q, A)` has no unobservable mode on the
//!    imaginary axis). Stabilisability is tested by the PBH rank test `rank [A - lambda I, B]
//!    = n` at every eigenvalue of `A` with `Re lambda >= 0`; the imaginary-axis test uses the
//!    eigenvalues of `H` (from nalgebra's real Schur form).
//! 3. **Matrix sign function** of `H` by the Newton iteration with determinant scaling (Byers
//!    1987; Gardiner and Laub 1986): `Z <- (mu Z + (mu Z)^-1) / 2`, `mu = |det Z|^(-1/2n)`.
//!    It needs only LU inverses, converges quadratically and is well suited to the small
//!    systems here. `W = sign(H)` is `-I` on the stable invariant subspace `range [I; P]`, so
//!    `(W + I) [I; P] = 0`, i.e. the overdetermined but consistent system
//!    `[W12; W22 + I] P = -[W11 + I; W21]` (Roberts 1971), solved by SVD least squares.
//! 4. **Newton-Kleinman refinement** (Kleinman 1968), in correction form: with
//!    `A_c = A - G P` Hurwitz, solve the Lyapunov equation `A_c^T D + D A_c = -Res(P)` and set
//!    `P <- P + D` (the new residual is `-D G D`, quadratic in the error). The Lyapunov
//!    equation is solved by vectorisation, `(I (x) A_c^T + A_c^T (x) I) vec D = -vec Res`, an
//!    `n^2 x n^2` LU solve, cheap for the `n <= 10` systems of this crate (cost `O(n^6)`). A
//!    step is kept only if it lowers the residual.
//! 5. `P` is symmetrised and the closed loop `A - B K` checked to be Hurwitz.
//!
//! Units: whatever the model's; `K` has units of input per state.

use nalgebra::{Complex, DMatrix, SVD, Schur};
use thiserror::Error;

/// Why the CARE could not be solved.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RiccatiError {
    /// The matrices do not have compatible shapes (`A` n x n, `B` n x m, `Q` n x n, `R` m x m,
    /// n, m >= 1).
    #[error("dimension mismatch: {0}")]
    DimensionMismatch(String),
    /// A matrix holds a NaN or an infinity.
    #[error("matrix `{0}` has a non-finite entry")]
    NonFinite(&'static str),
    /// `R` is not symmetric positive definite.
    #[error("R is not symmetric positive definite: {0}")]
    RNotPositiveDefinite(String),
    /// `Q` is not symmetric positive semidefinite.
    #[error("Q is not symmetric positive semidefinite: {0}")]
    QNotSymmetricPsd(String),
    /// `(A, B)` is not stabilisable: an eigenvalue of `A` in the closed right half-plane is
    /// not controllable (PBH test).
    #[error("(A, B) is not stabilisable: uncontrollable eigenvalue {re} + {im}i")]
    NotStabilisable {
        /// Real part of the uncontrollable eigenvalue (1/s).
        re: f64,
        /// Imaginary part (rad/s).
        im: f64,
    },
    /// The Hamiltonian has an eigenvalue on the imaginary axis: `(Q, A)` has an unobservable
    /// mode on the imaginary axis, so no stabilising solution exists.
    #[error("Hamiltonian eigenvalue {re} + {im}i on the imaginary axis: (Q, A) not detectable")]
    ImaginaryAxisEigenvalue {
        /// Real part of the Hamiltonian eigenvalue (1/s).
        re: f64,
        /// Imaginary part (rad/s).
        im: f64,
    },
    /// The numerical method did not deliver a stabilising solution (ill-conditioned problem).
    #[error("no stabilising solution found: {0}")]
    NoStabilisingSolution(String),
}

/// An LQR design: the gain, the Riccati solution and the closed-loop poles.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    /// State-feedback gain `K = R^-1 B^T P` (m x n), for the control law `u = -K x`.
    pub k: DMatrix<f64>,
    /// Stabilising, symmetric positive semidefinite solution `P` of the CARE (n x n).
    pub p: DMatrix<f64>,
    /// Eigenvalues of `A - B K` (1/s), all with negative real part.
    pub closed_loop_eigenvalues: Vec<Complex<f64>>,
}

/// Relative tolerance of the symmetry and definiteness checks of `Q` and `R`.
const SYMMETRY_TOL: f64 = 1e-10;
/// Relative tolerance of the rank (PBH) and imaginary-axis tests. Eigenvalues of a Hamiltonian
/// at a double imaginary-axis pair are perturbed by O(sqrt(eps)) ~ 1e-8, hence not smaller.
const AXIS_TOL: f64 = 1e-7;
/// Iteration limit of the sign function; with determinant scaling ~10 iterations are typical.
const SIGN_MAX_ITER: usize = 100;

/// Solves the CARE `A^T P + P A - P B R^-1 B^T P + Q = 0` for its stabilising solution.
///
/// Shapes: `a` n x n, `b` n x m, `q` n x n symmetric PSD, `r` m x m symmetric PD. See the module
/// docs for the method. Returns the symmetric `P`.
pub fn solve_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, RiccatiError> {
    let n = check_inputs(a, b, q, r)?;
    let r_sym = symmetrise(r);
    let r_chol = r_sym.clone().cholesky().ok_or_else(|| {
        RiccatiError::RNotPositiveDefinite("Cholesky factorisation failed".into())
    })?;
    // G = B R^-1 B^T, symmetric PSD.
    let g = symmetrise(&(b * r_chol.solve(&b.transpose())));
    let q_sym = symmetrise(q);

    check_stabilisable(a, b)?;
    let h = hamiltonian(a, &g, &q_sym);
    check_imaginary_axis(&h)?;

    let w = matrix_sign(&h)?;
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    let eye = DMatrix::<f64>::identity(n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&w.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(w.view((n, n), (n, n)) + &eye));
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(w.view((0, 0), (n, n)) + &eye)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-w.view((n, 0), (n, n))));
    let svd = SVD::try_new(lhs, true, true, f64::EPSILON, 10_000).ok_or_else(|| {
        RiccatiError::NoStabilisingSolution("SVD of the stable subspace did not converge".into())
    })?;
    let sv = &svd.singular_values;
    let s_max = sv.max();
    let s_min = sv.min();
    if s_min.is_nan() || s_min <= 1e-12 * s_max {
        return Err(RiccatiError::NoStabilisingSolution(format!(
            "stable invariant subspace is not a graph [I; P] (condition {:e})",
            s_max / s_min
        )));
    }
    let mut p = svd
        .solve(&rhs, 0.0)
        .map_err(|e| RiccatiError::NoStabilisingSolution(e.to_string()))?;
    p = symmetrise(&p);

    // Newton-Kleinman refinement: two steps at most, each kept only if it helps.
    let mut res_norm = care_residual_g(a, &g, &q_sym, &p).norm();
    for _ in 0..2 {
        if res_norm == 0.0 {
            break;
        }
        let Some(step) = newton_kleinman_step(a, &g, &q_sym, &p) else {
            break;
        };
        let new_norm = care_residual_g(a, &g, &q_sym, &step).norm();
        if new_norm < res_norm {
            p = step;
            res_norm = new_norm;
        } else {
            break;
        }
    }

    if !p.iter().all(|v| v.is_finite()) {
        return Err(RiccatiError::NoStabilisingSolution(
            "non-finite solution".into(),
        ));
    }
    let closed = a - &g * &p;
    let eigs = eigenvalues(&closed).ok_or_else(|| {
        RiccatiError::NoStabilisingSolution("closed-loop eigenvalues did not converge".into())
    })?;
    if let Some(bad) = eigs.iter().find(|z| z.re.is_nan() || z.re >= 0.0) {
        return Err(RiccatiError::NoStabilisingSolution(format!(
            "closed-loop eigenvalue {} + {}i not in the open left half-plane",
            bad.re, bad.im
        )));
    }
    Ok(p)
}

/// Designs the LQR for `x' = A x + B u` and the cost `integral (x^T Q x + u^T R u) dt`:
/// `K = R^-1 B^T P` with `P` from [`solve_care`], and the closed-loop eigenvalues of `A - B K`.
pub fn lqr_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr, RiccatiError> {
    let p = solve_care(a, b, q, r)?;
    let r_chol = symmetrise(r).cholesky().ok_or_else(|| {
        RiccatiError::RNotPositiveDefinite("Cholesky factorisation failed".into())
    })?;
    let k = r_chol.solve(&(b.transpose() * &p));
    let closed = a - b * &k;
    let closed_loop_eigenvalues = eigenvalues(&closed)
        .ok_or_else(|| {
            RiccatiError::NoStabilisingSolution("closed-loop eigenvalues did not converge".into())
        })?
        .to_vec();
    Ok(Lqr {
        k,
        p,
        closed_loop_eigenvalues,
    })
}

/// The CARE residual `A^T P + P A - P B R^-1 B^T P + Q` (for checks and tests).
///
/// Returns `None` if `R` is not positive definite; shapes are not checked beyond what the
/// matrix products require (they panic on mismatch, so call it on validated inputs).
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let r_chol = symmetrise(r).cholesky()?;
    let g = b * r_chol.solve(&b.transpose());
    Some(care_residual_g(a, &g, q, p))
}

fn care_residual_g(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> DMatrix<f64> {
    a.transpose() * p + p * a - p * g * p + q
}

fn symmetrise(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

fn check_inputs(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<usize, RiccatiError> {
    let n = a.nrows();
    let m = b.ncols();
    let dims = |what: &str| {
        Err(RiccatiError::DimensionMismatch(format!(
            "{what} (A {}x{}, B {}x{}, Q {}x{}, R {}x{})",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols(),
            q.nrows(),
            q.ncols(),
            r.nrows(),
            r.ncols()
        )))
    };
    if n == 0 || m == 0 {
        return dims("empty system");
    }
    if a.ncols() != n {
        return dims("A must be square");
    }
    if b.nrows() != n {
        return dims("B must have as many rows as A");
    }
    if q.shape() != (n, n) {
        return dims("Q must be n x n");
    }
    if r.shape() != (m, m) {
        return dims("R must be m x m");
    }
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if !mat.iter().all(|v| v.is_finite()) {
            return Err(RiccatiError::NonFinite(name));
        }
    }
    let r_norm = r.norm();
    let r_asym = (r - r.transpose()).norm();
    if r_asym > SYMMETRY_TOL * r_norm {
        return Err(RiccatiError::RNotPositiveDefinite(format!(
            "not symmetric (||R - R^T|| = {r_asym:e})"
        )));
    }
    let r_min = symmetrise(r).symmetric_eigenvalues().min();
    if r_min.is_nan() || r_min <= 1e3 * f64::EPSILON * r_norm {
        return Err(RiccatiError::RNotPositiveDefinite(format!(
            "smallest eigenvalue {r_min:e}"
        )));
    }
    let q_norm = q.norm();
    let q_asym = (q - q.transpose()).norm();
    if q_asym > SYMMETRY_TOL * q_norm {
        return Err(RiccatiError::QNotSymmetricPsd(format!(
            "not symmetric (||Q - Q^T|| = {q_asym:e})"
        )));
    }
    let q_min = symmetrise(q).symmetric_eigenvalues().min();
    if q_min < -SYMMETRY_TOL * q_norm {
        return Err(RiccatiError::QNotSymmetricPsd(format!(
            "smallest eigenvalue {q_min:e}"
        )));
    }
    Ok(n)
}

fn eigenvalues(m: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    // At a tolerance of one ulp the QR iteration can stall on badly scaled matrices (the
    // linearised vehicle: tyre rates of 2e6 beside body terms of order one), and whether it
    // converges then depends on round-off (regression: the tuned semi-active LQR failed to
    // design after a round-off change in the mass matrix). 16 ulps relative is far below
    // what the stability and PBH tests resolve (AXIS_TOL).
    let n = m.nrows().max(1);
    Schur::try_new(m.clone(), f64::EPSILON, 1000 * n)
        .or_else(|| Schur::try_new(m.clone(), 16.0 * f64::EPSILON, 100_000 * n))
        .map(|schur| schur.complex_eigenvalues().iter().copied().collect())
}

/// PBH test: every eigenvalue of `A` with `Re >= -tol` must be controllable.
fn check_stabilisable(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<(), RiccatiError> {
    let n = a.nrows();
    let m = b.ncols();
    let scale = a.norm().max(b.norm()).max(f64::MIN_POSITIVE);
    let eigs = eigenvalues(a).ok_or_else(|| {
        RiccatiError::NoStabilisingSolution("eigenvalues of A did not converge".into())
    })?;
    for lambda in eigs {
        if lambda.re < -AXIS_TOL * scale {
            continue;
        }
        let mut pbh = DMatrix::<Complex<f64>>::zeros(n, n + m);
        for i in 0..n {
            for j in 0..n {
                pbh[(i, j)] = Complex::new(a[(i, j)], 0.0);
            }
            pbh[(i, i)] -= lambda;
            for j in 0..m {
                pbh[(i, n + j)] = Complex::new(b[(i, j)], 0.0);
            }
        }
        let svd = SVD::try_new(pbh, false, false, f64::EPSILON, 10_000).ok_or_else(|| {
            RiccatiError::NoStabilisingSolution("SVD of the PBH matrix did not converge".into())
        })?;
        if svd.singular_values.min() <= AXIS_TOL * scale {
            return Err(RiccatiError::NotStabilisable {
                re: lambda.re,
                im: lambda.im,
            });
        }
    }
    Ok(())
}

fn hamiltonian(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    h
}

fn check_imaginary_axis(h: &DMatrix<f64>) -> Result<(), RiccatiError> {
    let scale = h.norm().max(f64::MIN_POSITIVE);
    let eigs = eigenvalues(h).ok_or_else(|| {
        RiccatiError::NoStabilisingSolution(
            "eigenvalues of the Hamiltonian did not converge".into(),
        )
    })?;
    match eigs.iter().find(|z| z.re.abs() <= AXIS_TOL * scale) {
        Some(z) => Err(RiccatiError::ImaginaryAxisEigenvalue { re: z.re, im: z.im }),
        None => Ok(()),
    }
}

/// Matrix sign function by the determinant-scaled Newton iteration.
fn matrix_sign(h: &DMatrix<f64>) -> Result<DMatrix<f64>, RiccatiError> {
    let dim = h.nrows() as f64;
    let mut z = h.clone();
    for _ in 0..SIGN_MAX_ITER {
        let lu = z.clone().lu();
        let ln_det: f64 = lu.u().diagonal().iter().map(|d| d.abs().ln()).sum();
        let z_inv = lu.try_inverse().ok_or_else(|| {
            RiccatiError::NoStabilisingSolution("singular iterate in the sign function".into())
        })?;
        // mu = |det Z|^(-1/N), computed in logs so that it cannot overflow.
        let mu = (-ln_det / dim).exp();
        let mu = if mu.is_finite() && mu > 0.0 { mu } else { 1.0 };
        let next = (&z * mu + z_inv / mu) * 0.5;
        if !next.iter().all(|v| v.is_finite()) {
            return Err(RiccatiError::NoStabilisingSolution(
                "sign iteration diverged".into(),
            ));
        }
        let change = (&next - &z).norm();
        let size = next.norm();
        z = next;
        // Quadratic convergence: once the change is at the round-off level, one more step
        // would not help; the Newton-Kleinman refinement polishes what is left.
        if change <= 1e-13 * size * dim {
            return Ok(z);
        }
    }
    Err(RiccatiError::NoStabilisingSolution(format!(
        "sign iteration did not converge in {SIGN_MAX_ITER} iterations"
    )))
}

/// One Newton-Kleinman step in correction form; `None` if the Lyapunov system is singular.
fn newton_kleinman_step(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let res = care_residual_g(a, g, q, p);
    let ac_t = (a - g * p).transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    let op = eye.kronecker(&ac_t) + ac_t.kronecker(&eye);
    let rhs = DMatrix::from_column_slice(n * n, 1, (-res).as_slice());
    let sol = op.lu().solve(&rhs)?;
    let d = DMatrix::from_column_slice(n, n, sol.as_slice());
    let next = symmetrise(&(p + d));
    next.iter().all(|v| v.is_finite()).then_some(next)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn scalar(v: f64) -> DMatrix<f64> {
        DMatrix::from_element(1, 1, v)
    }

    fn relative_residual(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        p: &DMatrix<f64>,
    ) -> f64 {
        care_residual(a, b, q, r, p).unwrap().norm() / p.norm().max(1e-300)
    }

    /// Scalar CARE 2 a p - b^2 p^2 / r + q = 0: stabilising root
    /// p = (a r + sqrt(a^2 r^2 + b^2 q r)) / b^2, for an unstable and a stable plant.
    #[test]
    fn scalar_care_matches_closed_form() {
        for &(a, b, q, r) in &[
            (1.5, 2.0, 3.0, 0.7),
            (-2.0, 0.5, 4.0, 1.3),
            (0.0, 1.0, 1.0, 1.0),
            (10.0, 1e-2, 1e2, 1e-1),
        ] {
            let p = solve_care(&scalar(a), &scalar(b), &scalar(q), &scalar(r)).unwrap()[(0, 0)];
            let expected = (a * r + (a * a * r * r + b * b * q * r).sqrt()) / (b * b);
            // The closed form is exact; 1e-10 relative allows round-off in the iteration.
            assert!(
                ((p - expected) / expected).abs() < 1e-10,
                "a={a}: {p} vs {expected}"
            );
        }
    }

    /// Double integrator x'' = u with Q = I, R = 1: P = [[sqrt3, 1], [1, sqrt3]],
    /// K = [1, sqrt3] (closed form from the three scalar equations of the CARE).
    #[test]
    fn double_integrator_matches_closed_form() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = scalar(1.0);
        let lqr = lqr_gain(&a, &b, &q, &r).unwrap();
        let s3 = 3f64.sqrt();
        let expected = DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]);
        assert!((&lqr.p - expected).norm() < 1e-12, "{}", lqr.p);
        assert!((lqr.k[(0, 0)] - 1.0).abs() < 1e-12);
        assert!((lqr.k[(0, 1)] - s3).abs() < 1e-12);
        // Closed loop s^2 + sqrt3 s + 1: poles -sqrt3/2 +- i/2.
        for z in &lqr.closed_loop_eigenvalues {
            assert!((z.re + s3 / 2.0).abs() < 1e-12 && (z.im.abs() - 0.5).abs() < 1e-12);
        }
    }

    /// Random dense (hence controllable with probability one) systems, some open-loop unstable:
    /// residual, symmetry, definiteness and closed-loop stability of the solution.
    #[test]
    fn random_systems_satisfy_care() {
        let mut rng = ChaCha8Rng::seed_from_u64(20230417);
        let mut count = 0;
        let mut ill_conditioned = 0;
        for n in 1..=6 {
            for m in 1..=3usize.min(n) {
                for _ in 0..8 {
                    let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-2.0..2.0));
                    let b = DMatrix::from_fn(n, m, |_, _| rng.random_range(-1.0..1.0));
                    let cq = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
                    let q = cq.transpose() * &cq;
                    let cr = DMatrix::from_fn(m, m, |_, _| rng.random_range(-1.0..1.0));
                    let r = cr.transpose() * &cr + DMatrix::identity(m, m) * 0.1;
                    let lqr = lqr_gain(&a, &b, &q, &r).unwrap();
                    let p = &lqr.p;
                    let res = care_residual(&a, &b, &q, &r, p).unwrap().norm();
                    // Round-off floor of the residual: each of its four terms is computed
                    // with relative error ~eps, so |Res| cannot be expected below
                    // eps (|Q| + 2 |A| |P| + |G| |P|^2). Backward-stable solver: within
                    // 100x of that floor for every draw.
                    let g = &b * r.clone().try_inverse().unwrap() * b.transpose();
                    let floor = f64::EPSILON
                        * (q.norm() + 2.0 * a.norm() * p.norm() + g.norm() * p.norm().powi(2));
                    assert!(
                        res < 100.0 * floor,
                        "n={n} m={m}: {res:e} vs floor {floor:e}"
                    );
                    // The brief's target |Res| / |P| < 1e-10, wherever the floor allows it
                    // with a 10x margin (not for nearly uncontrollable draws with huge P,
                    // where |G| |P| eps alone exceeds 1e-11).
                    if floor / p.norm() < 1e-11 {
                        let rel = relative_residual(&a, &b, &q, &r, p);
                        assert!(rel < 1e-10, "n={n} m={m}: residual {rel:e}");
                    } else {
                        ill_conditioned += 1;
                    }
                    assert_eq!(p, &p.transpose());
                    let min_eig = p.symmetric_eigenvalues().min();
                    assert!(min_eig > -1e-10 * p.norm(), "P not PSD: {min_eig}");
                    assert!(lqr.closed_loop_eigenvalues.iter().all(|z| z.re < 0.0));
                    count += 1;
                }
            }
        }
        assert_eq!(count, 8 * (1 + 2 + 3 + 3 + 3 + 3));
        // Guard against the exemption swallowing the test: few draws are that ill-conditioned.
        assert!(
            ill_conditioned <= count / 20,
            "{ill_conditioned} of {count} exempted"
        );
    }

    /// An unstable mode that B cannot reach: x1' = x1 (no input), x2' = u.
    #[test]
    fn unstabilisable_system_is_rejected() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let err = solve_care(&a, &b, &DMatrix::identity(2, 2), &scalar(1.0)).unwrap_err();
        assert_eq!(err, RiccatiError::NotStabilisable { re: 1.0, im: 0.0 });
    }

    /// An uncontrollable integrator is on the imaginary axis: not stabilisable either.
    #[test]
    fn uncontrollable_integrator_is_rejected() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, -1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let err = solve_care(&a, &b, &DMatrix::identity(2, 2), &scalar(1.0)).unwrap_err();
        assert!(matches!(err, RiccatiError::NotStabilisable { .. }), "{err}");
    }

    /// An integrator with zero state weight is undetectable: the Hamiltonian has 0 as a double
    /// eigenvalue and the only CARE solution P = 0 does not stabilise.
    #[test]
    fn undetectable_imaginary_mode_is_rejected() {
        let err = solve_care(&scalar(0.0), &scalar(1.0), &scalar(0.0), &scalar(1.0)).unwrap_err();
        assert!(
            matches!(err, RiccatiError::ImaginaryAxisEigenvalue { .. }),
            "{err}"
        );
    }

    /// A stable plant with Q = 0 is fine: P = 0 is the stabilising solution.
    #[test]
    fn stable_plant_with_zero_weight_gives_zero_p() {
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 2.0, 0.0, -3.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let p = solve_care(&a, &b, &DMatrix::zeros(2, 2), &scalar(1.0)).unwrap();
        assert!(p.norm() < 1e-12, "{p}");
    }

    #[test]
    fn bad_inputs_give_typed_errors() {
        let a = DMatrix::identity(2, 2);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = scalar(1.0);
        assert!(matches!(
            solve_care(&a, &DMatrix::zeros(3, 1), &q, &r),
            Err(RiccatiError::DimensionMismatch(_))
        ));
        assert!(matches!(
            solve_care(&a, &b, &q, &DMatrix::identity(2, 2)),
            Err(RiccatiError::DimensionMismatch(_))
        ));
        let mut a_nan = a.clone();
        a_nan[(0, 1)] = f64::NAN;
        assert_eq!(
            solve_care(&a_nan, &b, &q, &r),
            Err(RiccatiError::NonFinite("A"))
        );
        assert!(matches!(
            solve_care(&a, &b, &q, &scalar(0.0)),
            Err(RiccatiError::RNotPositiveDefinite(_))
        ));
        assert!(matches!(
            solve_care(&a, &b, &q, &scalar(-1.0)),
            Err(RiccatiError::RNotPositiveDefinite(_))
        ));
        let q_asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(matches!(
            solve_care(&a, &b, &q_asym, &r),
            Err(RiccatiError::QNotSymmetricPsd(_))
        ));
        let q_indef = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        assert!(matches!(
            solve_care(&a, &b, &q_indef, &r),
            Err(RiccatiError::QNotSymmetricPsd(_))
        ));
    }
}
