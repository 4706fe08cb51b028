//! Small dense factorizations on preallocated storage (no heap allocation), column-major.
//!
//! nalgebra's decompositions take their matrix by value; the engine factors the same few
//! workspaces at every evaluation, so these work in place on a leading `n x n` block.

use nalgebra::DMatrix;

/// LU with partial (row) pivoting of the leading `n x n` block of `a`, in place.
/// Returns `(min |u_kk|, max |u_kk|)`; a zero pivot gives `min = 0` (the factors are then
/// unusable). `piv[k]` is the row swapped with row `k` at step `k`.
pub(crate) fn lu_factor(a: &mut DMatrix<f64>, n: usize, piv: &mut [usize]) -> (f64, f64) {
    let ld = a.nrows();
    let s = a.as_mut_slice();
    let mut min_p = f64::INFINITY;
    let mut max_p = 0.0_f64;
    for k in 0..n {
        // pivot search in column k
        let mut p = k;
        let mut best = s[k + k * ld].abs();
        for i in k + 1..n {
            let v = s[i + k * ld].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        piv[k] = p;
        if !best.is_finite() || best == 0.0 {
            return (0.0, max_p);
        }
        min_p = min_p.min(best);
        max_p = max_p.max(best);
        if p != k {
            for j in 0..n {
                s.swap(k + j * ld, p + j * ld);
            }
        }
        let inv = 1.0 / s[k + k * ld];
        for i in k + 1..n {
            s[i + k * ld] *= inv;
        }
        for j in k + 1..n {
            let ukj = s[k + j * ld];
            if ukj != 0.0 {
                for i in k + 1..n {
                    s[i + j * ld] -= s[i + k * ld] * ukj;
                }
            }
        }
    }
    if n == 0 {
        min_p = 0.0;
    }
    (min_p, max_p)
}

/// Solves `A x = b` in place (`b` becomes `x`) with the factors of [`lu_factor`].
pub(crate) fn lu_solve(a: &DMatrix<f64>, n: usize, piv: &[usize], b: &mut [f64]) {
    let ld = a.nrows();
    let s = a.as_slice();
    for k in 0..n {
        let p = piv[k];
        if p != k {
            b.swap(k, p);
        }
    }
    // forward, unit lower
    for j in 0..n {
        let bj = b[j];
        if bj != 0.0 {
            for i in j + 1..n {
                b[i] -= s[i + j * ld] * bj;
            }
        }
    }
    // backward, upper
    for j in (0..n).rev() {
        b[j] /= s[j + j * ld];
        let bj = b[j];
        if bj != 0.0 {
            for i in 0..j {
                b[i] -= s[i + j * ld] * bj;
            }
        }
    }
}

/// Cholesky `A = L L^T` of the leading `n x n` block of the symmetric `a` (lower triangle
/// used), in place, right-looking by columns. Returns `false` if `A` is not positive
/// definite (a non-positive or non-finite pivot).
pub(crate) fn cholesky_factor(a: &mut DMatrix<f64>, n: usize) -> bool {
    let ld = a.nrows();
    let s = a.as_mut_slice();
    for j in 0..n {
        let d = s[j + j * ld];
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let l = d.sqrt();
        s[j + j * ld] = l;
        let inv = 1.0 / l;
        for i in j + 1..n {
            s[i + j * ld] *= inv;
        }
        // trailing update of the lower triangle: A[i,k] -= L[i,j] L[k,j], k > j, i >= k
        for k in j + 1..n {
            let lkj = s[k + j * ld];
            if lkj != 0.0 {
                for i in k..n {
                    s[i + k * ld] -= s[i + j * ld] * lkj;
                }
            }
        }
    }
    true
}

/// Solves `L L^T x = b` in place with the factor of [`cholesky_factor`].
pub(crate) fn cholesky_solve(a: &DMatrix<f64>, n: usize, b: &mut [f64]) {
    let ld = a.nrows();
    let s = a.as_slice();
    for j in 0..n {
        b[j] /= s[j + j * ld];
        let bj = b[j];
        for i in j + 1..n {
            b[i] -= s[i + j * ld] * bj;
        }
    }
    for j in (0..n).rev() {
        let mut acc = b[j];
        for i in j + 1..n {
            acc -= s[i + j * ld] * b[i];
        }
        b[j] = acc / s[j + j * ld];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// LU solve reproduces a known solution of a pivoting-requiring system to roundoff.
    #[test]
    fn lu_solves_system_needing_pivoting() {
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0]);
        let x = [1.0, -2.0, 0.5];
        let b: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| a[(i, j)] * x[j]).sum())
            .collect();
        let mut f = a.clone();
        let mut piv = [0; 3];
        let (mn, _) = lu_factor(&mut f, 3, &mut piv);
        assert!(mn > 0.0);
        let mut y = b.clone();
        lu_solve(&f, 3, &piv, &mut y);
        for i in 0..3 {
            assert!((y[i] - x[i]).abs() < 1e-14);
        }
    }

    /// Cholesky solve reproduces a known solution; a non-PD matrix is reported.
    #[test]
    fn cholesky_solves_spd_and_rejects_indefinite() {
        let a = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let x = [0.3, -1.0, 2.0];
        let b: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| a[(i, j)] * x[j]).sum())
            .collect();
        let mut f = a.clone();
        assert!(cholesky_factor(&mut f, 3));
        let mut y = b.clone();
        cholesky_solve(&f, 3, &mut y);
        for i in 0..3 {
            assert!((y[i] - x[i]).abs() < 1e-14);
        }
        let mut bad = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!cholesky_factor(&mut bad, 2));
    }
}
