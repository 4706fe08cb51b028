//! Small dense factorizations on preallocated storage (no heap allocation), column-major.
//!
//! nalgebra's decompositions take their matrix by value; the engine factors the same few
//! workspaces at every evaluation, so these work in place on a leading `n x n` block.

use nalgebra::DMatrix;

/// LU with partial (row) pivoting of the diagonal block `o..o + n` of `a` (rows and
/// columns), in place; the rest of `a` is neither read nor written, so the diagonal blocks of
/// a block-diagonal matrix are factored each on its own. Returns `(min |u_kk|, max |u_kk|)`;
/// a zero pivot gives `min = 0` (the factors are then unusable). `piv[k]` is the row (of the
/// block) swapped with row `k` at step `k`.
pub(crate) fn lu_factor(a: &mut DMatrix<f64>, o: usize, n: usize, piv: &mut [usize]) -> (f64, f64) {
    let ld = a.nrows();
    let s = &mut a.as_mut_slice()[o * ld + o..];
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
        // (the slice of a last block ends before a whole column of `ld` rows)
        let (left, right) = s.split_at_mut(((k + 1) * ld).min(s.len()));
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

/// Solves `A x = b` in place (`b`, of the block's length, becomes `x`) with the factors of
/// [`lu_factor`] of the diagonal block `o..o + n`.
pub(crate) fn lu_solve(a: &DMatrix<f64>, o: usize, n: usize, piv: &[usize], b: &mut [f64]) {
    let ld = a.nrows();
    let s = &a.as_slice()[o * ld + o..];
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

/// [`lu_factor`] of a 3x3 block held in a stack array (`a[j][i]`: column j, row i), with the
/// same operations in the same order, so the factors are the same bits. One front corner's
/// loop block is 3x3 (three rods, three knuckle angles); at that size the slice version's
/// cost is mostly bounds checks, slicing and loop control. The steps are written out with
/// constant `k`, so every loop has a constant trip count and unrolls (a loop over `k` does
/// not: its inner trip counts vary).
pub(crate) fn lu_factor3(a: &mut [[f64; 3]; 3], piv: &mut [usize; 3]) -> (f64, f64) {
    let mut range = (f64::INFINITY, 0.0_f64);
    if lu_step(a, piv, 0, &mut range)
        && lu_step(a, piv, 1, &mut range)
        && lu_step(a, piv, 2, &mut range)
    {
        range
    } else {
        (0.0, range.1)
    }
}

/// Step `k` of [`lu_factor`] on a fixed-size block; `false` on a zero or non-finite pivot.
/// `range` accumulates `(min, max)` of the pivot magnitudes.
#[inline(always)]
fn lu_step<const N: usize>(
    a: &mut [[f64; N]; N],
    piv: &mut [usize; N],
    k: usize,
    range: &mut (f64, f64),
) -> bool {
    let mut p = k;
    let mut best = a[k][k].abs();
    for i in k + 1..N {
        if a[k][i].abs() > best {
            best = a[k][i].abs();
            p = i;
        }
    }
    piv[k] = p;
    if !best.is_finite() || best == 0.0 {
        return false;
    }
    range.0 = range.0.min(best);
    range.1 = range.1.max(best);
    if p != k {
        for col in a.iter_mut() {
            col.swap(k, p);
        }
    }
    let inv = 1.0 / a[k][k];
    for i in k + 1..N {
        a[k][i] *= inv;
    }
    let lk = a[k];
    for col in a.iter_mut().skip(k + 1) {
        let ukj = col[k];
        if ukj != 0.0 {
            for i in k + 1..N {
                col[i] -= lk[i] * ukj;
            }
        }
    }
    true
}

/// [`lu_solve`] with the factors of [`lu_factor3`] (same operations, same bits; written out
/// by step for the same reason).
#[inline(always)]
pub(crate) fn lu_solve3(a: &[[f64; 3]; 3], piv: &[usize; 3], b: &mut [f64; 3]) {
    for k in 0..3 {
        let p = piv[k];
        if p != k {
            b.swap(k, p);
        }
    }
    forward_step(a, b, 0);
    forward_step(a, b, 1);
    backward_step(a, b, 2);
    backward_step(a, b, 1);
    backward_step(a, b, 0);
}

/// Column `j` of the unit lower forward substitution.
#[inline(always)]
fn forward_step<const N: usize>(a: &[[f64; N]; N], b: &mut [f64; N], j: usize) {
    let bj = b[j];
    if bj != 0.0 {
        for i in j + 1..N {
            b[i] -= a[j][i] * bj;
        }
    }
}

/// Column `j` of the upper back substitution.
#[inline(always)]
fn backward_step<const N: usize>(a: &[[f64; N]; N], b: &mut [f64; N], j: usize) {
    b[j] /= a[j][j];
    let bj = b[j];
    if bj != 0.0 {
        for i in 0..j {
            b[i] -= a[j][i] * bj;
        }
    }
}

/// Envelope (profile) Cholesky `A = U^T U` of the leading `n x n` block of the symmetric `a`,
/// in place, by columns of U: column `i` is read and written from row `first[i]` to `i` only
/// (`first[i] <= i`; entries above are structural zeros of A and stay zeros of U, since an
/// envelope Cholesky has no fill outside the envelope). Each inner product runs over the
/// rows both columns share. Returns `false` if `A` is not positive definite.
///
/// With a tree's coordinates ordered leaves first, every column of a branch starts at the
/// branch and the root's columns come last: the factor costs about the root's dense block and
/// the branches' few couplings to it instead of `n^3 / 6`.
pub(crate) fn envelope_cholesky_factor(a: &mut DMatrix<f64>, n: usize, first: &[usize]) -> bool {
    let ld = a.nrows();
    let s = a.as_mut_slice();
    let first = &first[..n];
    // Plain indexed loops: the columns of a branch are a few entries long, where slicing and
    // vector prologues cost more than the arithmetic.
    for i in 0..n {
        let fi = first[i];
        let ci = i * ld;
        for j in fi..i {
            let cj = j * ld;
            let mut acc = s[ci + j];
            for k in first[j].max(fi)..j {
                acc -= s[ci + k] * s[cj + k];
            }
            s[ci + j] = acc / s[cj + j];
        }
        let mut d = s[ci + i];
        for k in fi..i {
            d -= s[ci + k] * s[ci + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        s[ci + i] = d.sqrt();
    }
    true
}

/// Solves `U^T U x = b` in place with the factor of [`envelope_cholesky_factor`] (same
/// `first`).
pub(crate) fn envelope_cholesky_solve(a: &DMatrix<f64>, n: usize, first: &[usize], b: &mut [f64]) {
    envelope_forward(a, n, first, b);
    envelope_backward(a, n, first, b);
}

/// `U^T y = b` in place on the leading `n` entries: row j of U^T is column j of U.
fn envelope_forward(a: &DMatrix<f64>, n: usize, first: &[usize], b: &mut [f64]) {
    let ld = a.nrows();
    let s = a.as_slice();
    for (j, &f) in first[..n].iter().enumerate() {
        let cj = j * ld;
        let mut acc = b[j];
        for k in f..j {
            acc -= b[k] * s[cj + k];
        }
        b[j] = acc / s[cj + j];
    }
}

/// `U x = y` in place on the leading `n` entries.
fn envelope_backward(a: &DMatrix<f64>, n: usize, first: &[usize], b: &mut [f64]) {
    let ld = a.nrows();
    let s = a.as_slice();
    for j in (0..n).rev() {
        let cj = j * ld;
        let bj = b[j] / s[cj + j];
        b[j] = bj;
        for k in first[j]..j {
            b[k] -= s[cj + k] * bj;
        }
    }
}

/// Width of the dense trailing block of [`arrow_cholesky_factor`]: a floating base's six
/// coordinates, which every other coordinate of a tree couples to.
pub(crate) const ROOT: usize = 6;

/// Cholesky `A = U^T U` of an arrow matrix `[A_l B; B^T C]` (upper triangle of the leading
/// `n x n` block of `a`): `A_l`, the first `n - ROOT` columns, within its envelope `first`
/// (the branches, [`envelope_cholesky_factor`]); `C`, the last [`ROOT`] columns, dense. Then
/// `U = [U_l W; 0 U_c]` with `U_l^T W = B`, held row by row in `w` (one [`ROOT`]-vector per
/// leading row, so each update is a fixed-width vector operation), and
/// `U_c^T U_c = C - W^T W` (the Schur complement) written over `C`. Exact for any pattern of
/// `B` and `C` (entries above `first` are taken as zeros); `n < ROOT` falls back to the
/// envelope form. With `b_in_w`, `B` is read from the rows of `w` (filled by the caller, as
/// [`super::dynamics::ReducedProgram::accumulate`] does) and its place in `a` is not read.
/// Returns `false` if `A` is not positive definite.
// (out of line: see `Model::body_terms`)
#[inline(never)]
pub(crate) fn arrow_cholesky_factor(
    a: &mut DMatrix<f64>,
    n: usize,
    first: &[usize],
    w: &mut [[f64; ROOT]],
    b_in_w: bool,
) -> bool {
    if n < ROOT {
        return envelope_cholesky_factor(a, n, first);
    }
    let nl = n - ROOT;
    if !envelope_cholesky_factor(a, nl, first) {
        return false;
    }
    let ld = a.nrows();
    let s = a.as_mut_slice();
    let w = &mut w[..nl];
    // W = U_l^-T B, row by row (forward substitution with U_l's columns)
    for j in 0..nl {
        let mut x = [0.0; ROOT];
        if b_in_w {
            x = w[j];
        } else {
            for (c, xc) in x.iter_mut().enumerate() {
                // above the envelope: a structural zero, not necessarily stored
                if j >= first[nl + c] {
                    *xc = s[j + (nl + c) * ld];
                }
            }
        }
        let f = first[j];
        let (col, ujj) = s[j * ld + f..=j * ld + j].split_at(j - f);
        for (wk, &u) in w[f..j].iter().zip(col) {
            for c in 0..ROOT {
                x[c] -= u * wk[c];
            }
        }
        let inv = 1.0 / ujj[0];
        for xc in &mut x {
            *xc *= inv;
        }
        w[j] = x;
    }
    // S = C - W^T W, the full square (fixed-width rows vectorise; S stays symmetric)
    let mut sm = [[0.0; ROOT]; ROOT];
    for (i, si) in sm.iter_mut().enumerate() {
        for (r, x) in si.iter_mut().enumerate() {
            let (p, q) = (nl + r.min(i), nl + r.max(i));
            if p >= first[q] {
                *x = s[p + q * ld];
            }
        }
    }
    for wj in w.iter() {
        for (si, &wi) in sm.iter_mut().zip(wj) {
            for (x, &wr) in si.iter_mut().zip(wj) {
                *x -= wr * wi;
            }
        }
    }
    // U_c: column i of the factor in sm[i][..=i]
    for i in 0..ROOT {
        for j in 0..i {
            let mut acc = sm[i][j];
            for k in 0..j {
                acc -= sm[i][k] * sm[j][k];
            }
            sm[i][j] = acc / sm[j][j];
        }
        let mut d = sm[i][i];
        for k in 0..i {
            d -= sm[i][k] * sm[i][k];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        sm[i][i] = d.sqrt();
    }
    for (i, si) in sm.iter().enumerate() {
        for (r, &x) in si[..=i].iter().enumerate() {
            s[(nl + r) + (nl + i) * ld] = x;
        }
    }
    true
}

/// Solves `U^T U x = b` in place with the factor of [`arrow_cholesky_factor`] (same `first`
/// and `w`).
#[inline(never)]
pub(crate) fn arrow_cholesky_solve(
    a: &DMatrix<f64>,
    n: usize,
    first: &[usize],
    w: &[[f64; ROOT]],
    b: &mut [f64],
) {
    if n < ROOT {
        envelope_cholesky_solve(a, n, first, b);
        return;
    }
    let nl = n - ROOT;
    let ld = a.nrows();
    let s = a.as_slice();
    let w = &w[..nl];
    envelope_forward(a, nl, first, b);
    // U_c^T y_c = b_c - W^T y_l
    let mut t = [0.0; ROOT];
    t.copy_from_slice(&b[nl..n]);
    for (wj, &yj) in w.iter().zip(&b[..nl]) {
        for c in 0..ROOT {
            t[c] -= wj[c] * yj;
        }
    }
    let uc = |r: usize, i: usize| s[(nl + r) + (nl + i) * ld];
    for i in 0..ROOT {
        let mut acc = t[i];
        for k in 0..i {
            acc -= uc(k, i) * t[k];
        }
        t[i] = acc / uc(i, i);
    }
    // U_c x_c = y_c
    for i in (0..ROOT).rev() {
        t[i] /= uc(i, i);
        for k in 0..i {
            t[k] -= uc(k, i) * t[i];
        }
    }
    b[nl..n].copy_from_slice(&t);
    // U_l x_l = y_l - W x_c
    for (wj, y) in w.iter().zip(&mut b[..nl]) {
        let mut acc = 0.0;
        for c in 0..ROOT {
            acc += wj[c] * t[c];
        }
        *y -= acc;
    }
    envelope_backward(a, nl, first, b);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3x3 system that needs pivoting (a zero leading entry), its solution x and A x.
    fn pivoting_system() -> (DMatrix<f64>, [f64; 3], Vec<f64>) {
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0]);
        let x = [1.0, -2.0, 0.5];
        let b = (0..3)
            .map(|i| (0..3).map(|j| a[(i, j)] * x[j]).sum())
            .collect();
        (a, x, b)
    }

    /// LU solve reproduces a known solution of a pivoting-requiring system to roundoff, alone
    /// and as the second diagonal block of a larger matrix, whose other entries are then
    /// neither read (NaN there) nor written.
    #[test]
    fn lu_solves_system_needing_pivoting() {
        let (a, x, b) = pivoting_system();
        for (size, o) in [(3, 0), (5, 2)] {
            let mut f = DMatrix::from_element(size, size, f64::NAN);
            f.view_mut((o, o), (3, 3)).copy_from(&a);
            let mut piv = [0; 3];
            let (mn, mx) = lu_factor(&mut f, o, 3, &mut piv);
            assert!(mn > 0.0 && mx.is_finite());
            assert!(f.view((0, 0), (size, o)).iter().all(|v| v.is_nan()));
            assert!(f.view((0, o), (o, 3)).iter().all(|v| v.is_nan()));
            let mut y = b.clone();
            lu_solve(&f, o, 3, &piv, &mut y);
            for i in 0..3 {
                assert!((y[i] - x[i]).abs() < 1e-14);
            }
        }
    }

    /// The fixed-size LU gives the same bits as the slice version (factors, pivots, pivot
    /// range and solution) on random 3x3 blocks, some with a zero or tiny leading entry to
    /// force pivoting, or a zero column (singular): both run the same IEEE operations in the
    /// same order (Rust does not contract or reorder them), so any difference, even one ulp,
    /// would mean the two had diverged, and exact equality is the right test.
    #[test]
    fn fixed_lu_equals_slice_lu_bit_for_bit() {
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for case in 0..500 {
            let mut fixed = [[0.0; 3]; 3];
            for col in fixed.iter_mut() {
                for x in col.iter_mut() {
                    *x = rnd();
                }
            }
            match case % 5 {
                1 => fixed[0][0] = 0.0,
                2 => fixed[0][0] = 1e-300,
                3 => fixed[1] = [0.0, fixed[1][1], 0.0],
                4 => fixed[0] = [0.0; 3],
                _ => {}
            }
            let mut dense = DMatrix::from_fn(3, 3, |i, j| fixed[j][i]);
            let (mut pf, mut pd) = ([0; 3], [0; 3]);
            let rf = lu_factor3(&mut fixed, &mut pf);
            let rd = lu_factor(&mut dense, 0, 3, &mut pd);
            assert_eq!(rf, rd);
            assert_eq!(pf, pd);
            for i in 0..3 {
                for j in 0..3 {
                    assert_eq!(fixed[j][i].to_bits(), dense[(i, j)].to_bits());
                }
            }
            if rf.0 == 0.0 {
                continue;
            }
            let b = [rnd(), rnd(), 0.0];
            let (mut xf, mut xd) = (b, b.to_vec());
            lu_solve3(&fixed, &pf, &mut xf);
            lu_solve(&dense, 0, 3, &pd, &mut xd);
            assert!(xf.iter().zip(&xd).all(|(u, v)| u.to_bits() == v.to_bits()));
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
        assert!(envelope_cholesky_factor(&mut f, 3, &[0; 3]));
        let mut y = b.clone();
        envelope_cholesky_solve(&f, 3, &[0; 3], &mut y);
        for i in 0..3 {
            assert!((y[i] - x[i]).abs() < 1e-14);
        }
        // only the upper triangle is read
        let mut g = a.clone();
        g[(1, 0)] = f64::NAN;
        g[(2, 0)] = 1e300;
        assert!(envelope_cholesky_factor(&mut g, 3, &[0; 3]));
        let mut z = b.clone();
        envelope_cholesky_solve(&g, 3, &[0; 3], &mut z);
        assert_eq!(y, z);
        let mut bad = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!envelope_cholesky_factor(&mut bad, 2, &[0; 2]));
    }

    /// The envelope and the arrow Cholesky of an arrow matrix (leaf blocks, then a dense
    /// 6-column root block, as the reduced mass matrix in the leaves-first order) solve like
    /// nalgebra's dense Cholesky to 1e-12 relative, without reading above the envelope.
    #[test]
    fn envelope_cholesky_of_an_arrow_matrix_matches_nalgebra() {
        let n = 16;
        // leaf blocks [0, 3), [3, 5), [5, 10) (rows 5..10 a 5-block), root 10..16
        let block_start = [0usize, 0, 0, 3, 3, 5, 5, 5, 5, 5];
        let first: Vec<usize> = (0..n)
            .map(|i| if i < 10 { block_start[i] } else { 0 })
            .collect();
        let mut seed = 777u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut a = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in first[i]..i {
                let v = rnd();
                a[(j, i)] = v;
                a[(i, j)] = v;
            }
            a[(i, i)] = n as f64;
        }
        let b: Vec<f64> = (0..n).map(|_| rnd()).collect();
        let reference = a
            .clone()
            .cholesky()
            .unwrap()
            .solve(&nalgebra::DVector::from_column_slice(&b));
        let mut f = a.clone();
        // garbage above the envelope must not be read
        for i in 0..n {
            for j in 0..first[i] {
                f[(j, i)] = f64::NAN;
            }
        }
        let mut g = f.clone();
        assert!(envelope_cholesky_factor(&mut f, n, &first));
        let mut x = b.clone();
        envelope_cholesky_solve(&f, n, &first, &mut x);
        for i in 0..n {
            assert!((x[i] - reference[i]).abs() < 1e-12 * reference.amax());
        }
        // the arrow form: the same leaves, the last six columns as the dense block
        let mut w = vec![[0.0; ROOT]; n];
        let mut g_in_w = g.clone();
        assert!(arrow_cholesky_factor(&mut g, n, &first, &mut w, false));
        let mut y = b.clone();
        arrow_cholesky_solve(&g, n, &first, &w, &mut y);
        for i in 0..n {
            assert!((y[i] - reference[i]).abs() < 1e-12 * reference.amax());
        }
        // B handed over in the rows of w (its place in the matrix not read): the same
        // operations in the same order, so the same bits
        let nl = n - ROOT;
        let mut w2 = vec![[0.0; ROOT]; n];
        for j in 0..nl {
            for c in 0..ROOT {
                if j >= first[nl + c] {
                    w2[j][c] = g_in_w[(j, nl + c)];
                }
                g_in_w[(j, nl + c)] = f64::NAN;
            }
        }
        assert!(arrow_cholesky_factor(&mut g_in_w, n, &first, &mut w2, true));
        let mut y2 = b.clone();
        arrow_cholesky_solve(&g_in_w, n, &first, &w2, &mut y2);
        assert_eq!(y, y2);
        let mut bad = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!envelope_cholesky_factor(&mut bad, 2, &[0, 0]));
    }

    /// The arrow Cholesky with a full envelope (a dense matrix: leading block and the dense
    /// trailing block) agrees with nalgebra's Cholesky on random SPD matrices to 1e-12
    /// relative.
    #[test]
    fn dense_arrow_cholesky_matches_nalgebra() {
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
            let first = vec![0; n];
            let mut w = vec![[0.0; ROOT]; n];
            assert!(arrow_cholesky_factor(&mut f, n, &first, &mut w, false));
            let mut x = b.clone();
            arrow_cholesky_solve(&f, n, &first, &w, &mut x);
            for i in 0..n {
                assert!(
                    (x[i] - reference[i]).abs() < 1e-12 * reference.amax(),
                    "n={n}"
                );
            }
        }
    }
}
