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
    if n == 0 {
        return (0.0, 0.0);
    }
    for k in 0..n {
        let colk = &s[k * ld..k * ld + n];
        let mut p = k;
        let mut best = colk[k].abs();
        for (i, v) in colk.iter().enumerate().skip(k + 1) {
            if v.abs() > best {
                best = v.abs();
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
        let (left, right) = s.split_at_mut((k + 1) * ld);
        let colk = &mut left[k * ld..k * ld + n];
        let inv = 1.0 / colk[k];
        for x in &mut colk[k + 1..] {
            *x *= inv;
        }
        let lk = &colk[k + 1..];
        for j in k + 1..n {
            let colj = &mut right[(j - k - 1) * ld..(j - k - 1) * ld + n];
            let ukj = colj[k];
            if ukj != 0.0 {
                for (x, l) in colj[k + 1..].iter_mut().zip(lk) {
                    *x -= l * ukj;
                }
            }
        }
    }
    (min_p, max_p)
}

/// Solves `A x = b` in place (`b` becomes `x`) with the factors of [`lu_factor`].
pub(crate) fn lu_solve(a: &DMatrix<f64>, n: usize, piv: &[usize], b: &mut [f64]) {
    let ld = a.nrows();
    let s = a.as_slice();
    let b = &mut b[..n];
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
            let col = &s[j * ld + j + 1..j * ld + n];
            for (x, l) in b[j + 1..].iter_mut().zip(col) {
                *x -= l * bj;
            }
        }
    }
    // backward, upper
    for j in (0..n).rev() {
        let col = &s[j * ld..j * ld + j + 1];
        b[j] /= col[j];
        let bj = b[j];
        if bj != 0.0 {
            for (x, u) in b[..j].iter_mut().zip(col) {
                *x -= u * bj;
            }
        }
    }
}

/// Cholesky `A = U^T U` of the leading `n x n` block of the symmetric `a`, in place, by
/// columns of U (up-looking): every inner product runs over two contiguous column segments.
/// Only the upper triangle is read and written. Returns `false` if `A` is not positive
/// definite (a non-positive or non-finite pivot).
pub(crate) fn cholesky_factor(a: &mut DMatrix<f64>, n: usize) -> bool {
    let ld = a.nrows();
    if ld == n && a.ncols() == n {
        // Fixed-size instances for the usual sizes: known loop bounds let the compiler drop
        // the bounds checks and unroll the short inner products.
        macro_rules! fixed {
            ($($k:literal)*) => {
                match n {
                    $($k => return cholesky_fixed::<$k>(a.as_mut_slice()),)*
                    _ => {}
                }
            };
        }
        fixed!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24);
    }
    let s = a.as_mut_slice();
    for i in 0..n {
        let (done, rest) = s.split_at_mut(i * ld);
        let ci = &mut rest[..i + 1];
        for j in 0..i {
            let cj = &done[j * ld..j * ld + j + 1];
            let mut acc = ci[j];
            for (x, y) in ci[..j].iter().zip(&cj[..j]) {
                acc -= x * y;
            }
            ci[j] = acc / cj[j];
        }
        let mut d = ci[i];
        for x in &ci[..i] {
            d -= x * x;
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        ci[i] = d.sqrt();
    }
    true
}

fn cholesky_fixed<const N: usize>(s: &mut [f64]) -> bool {
    let (cols, _) = s.as_chunks_mut::<N>();
    for i in 0..N {
        let (done, rest) = cols.split_at_mut(i);
        let ci = &mut rest[0];
        for j in 0..i {
            let cj = &done[j];
            let mut acc = ci[j];
            for k in 0..j {
                acc -= ci[k] * cj[k];
            }
            ci[j] = acc / cj[j];
        }
        let mut d = ci[i];
        for k in 0..i {
            d -= ci[k] * ci[k];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        ci[i] = d.sqrt();
    }
    true
}

/// Solves `U^T U x = b` in place with the factor of [`cholesky_factor`].
pub(crate) fn cholesky_solve(a: &DMatrix<f64>, n: usize, b: &mut [f64]) {
    let ld = a.nrows();
    let s = a.as_slice();
    let b = &mut b[..n];
    // U^T y = b: row j of U^T is column j of U
    for j in 0..n {
        let col = &s[j * ld..j * ld + j + 1];
        let mut acc = b[j];
        for (x, u) in b[..j].iter().zip(col) {
            acc -= x * u;
        }
        b[j] = acc / col[j];
    }
    // U x = y
    for j in (0..n).rev() {
        let col = &s[j * ld..j * ld + j + 1];
        b[j] /= col[j];
        let bj = b[j];
        for (x, u) in b[..j].iter_mut().zip(col) {
            *x -= u * bj;
        }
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
        // only the upper triangle is read
        let mut g = a.clone();
        g[(1, 0)] = f64::NAN;
        g[(2, 0)] = 1e300;
        assert!(cholesky_factor(&mut g, 3));
        let mut z = b.clone();
        cholesky_solve(&g, 3, &mut z);
        assert_eq!(y, z);
        let mut bad = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!cholesky_factor(&mut bad, 2));
    }

    /// The fixed-size (n = 16) and generic (n = 30) Cholesky paths agree with nalgebra's
    /// Cholesky on random SPD matrices to 1e-12 relative.
    #[test]
    fn cholesky_fixed_and_generic_paths_match_nalgebra() {
        for n in [16usize, 30] {
            let mut seed = 12345u64;
            let mut rnd = || {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            let g = DMatrix::from_fn(n, n, |_, _| rnd());
            let a = &g * g.transpose() + DMatrix::identity(n, n) * n as f64;
            let b: Vec<f64> = (0..n).map(|_| rnd()).collect();
            let reference = a
                .clone()
                .cholesky()
                .unwrap()
                .solve(&nalgebra::DVector::from_column_slice(&b));
            let mut f = a.clone();
            assert!(cholesky_factor(&mut f, n));
            let mut x = b.clone();
            cholesky_solve(&f, n, &mut x);
            for i in 0..n {
                assert!(
                    (x[i] - reference[i]).abs() < 1e-12 * reference.amax(),
                    "n={n}"
                );
            }
        }
    }
}
