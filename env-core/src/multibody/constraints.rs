//! Loop-closure constraints: `Phi`, `Phi_z`, `Phi'_z z'`, the coordinate partition, the
//! Newton-Raphson position solve and `R_z`.

use super::spatial::{bot, top};
use super::{Model, Vec3, Vec6, linalg};
use crate::CoreError;

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum ConKind {
    /// |p_B - p_A|^2 - L^2 with the stored L^2.
    Distance(f64),
    Point,
}

#[derive(Clone, Debug)]
pub(super) struct Constraint {
    pub(super) kind: ConKind,
    pub(super) a: Option<usize>,
    pub(super) pa: Vec3,
    pub(super) b: Option<usize>,
    pub(super) pb: Vec3,
    /// First row in Phi.
    pub(super) row: usize,
    /// Coordinates on the paths from the common ancestor (exclusive) to B (+1) and to A (-1).
    /// Common-ancestor coordinates move both points rigidly and are left out: exactly for a
    /// rod, to O(residual) for a cut spherical joint.
    pub(super) cols: Vec<(usize, f64)>,
}

impl Model {
    // ------------------------------------------------------------------ constraints

    pub(super) fn eval_phi(&mut self) {
        for ci in 0..self.topo.constraints.len() {
            let c = &self.topo.constraints[ci];
            let d = self.point_pos(c.b, &c.pb) - self.point_pos(c.a, &c.pa);
            let row = c.row;
            match c.kind {
                ConKind::Distance(l2) => self.state.phi[row] = d.norm_squared() - l2,
                ConKind::Point => {
                    self.state.phi[row] = d.x;
                    self.state.phi[row + 1] = d.y;
                    self.state.phi[row + 2] = d.z;
                }
            }
        }
    }

    /// Analytic Phi_z on the structural entries (velocity of each point per unit coordinate
    /// rate: b^s + b^w x p).
    pub(super) fn eval_phiz(&mut self) {
        for ci in 0..self.topo.constraints.len() {
            let c = &self.topo.constraints[ci];
            let p_a = self.point_pos(c.a, &c.pa);
            let p_b = self.point_pos(c.b, &c.pb);
            let d = p_b - p_a;
            let row = c.row;
            for &(k, sign) in &c.cols {
                let b = &self.state.bcol[k];
                let p = if sign > 0.0 { &p_b } else { &p_a };
                let v = (top(b) + bot(b).cross(p)) * sign;
                match c.kind {
                    ConKind::Distance(_) => self.ws.phiz[(row, k)] = 2.0 * d.dot(&v),
                    ConKind::Point => {
                        self.ws.phiz[(row, k)] = v.x;
                        self.ws.phiz[(row + 1, k)] = v.y;
                        self.ws.phiz[(row + 2, k)] = v.z;
                    }
                }
            }
        }
    }

    /// Phi'_z z' analytically from the point velocities and accelerations at z'' = 0.
    pub(super) fn eval_cvec(&mut self) {
        for ci in 0..self.topo.constraints.len() {
            let c = &self.topo.constraints[ci];
            let p_a = self.point_pos(c.a, &c.pa);
            let p_b = self.point_pos(c.b, &c.pb);
            let (va, aa) = self.point_vel_acc0(c.a, &p_a);
            let (vb, ab) = self.point_vel_acc0(c.b, &p_b);
            let row = c.row;
            match c.kind {
                ConKind::Distance(_) => {
                    let dv = vb - va;
                    self.ws.cvec[row] = 2.0 * dv.norm_squared() + 2.0 * (p_b - p_a).dot(&(ab - aa));
                }
                ConKind::Point => {
                    let da = ab - aa;
                    self.ws.cvec[row] = da.x;
                    self.ws.cvec[row + 1] = da.y;
                    self.ws.cvec[row + 2] = da.z;
                }
            }
        }
    }

    /// Chooses dependent coordinates by Gaussian elimination with full pivoting on Phi_z
    /// (the current `phiz`). At build (`initial`), all rows are candidates and rows without a
    /// pivot are redundant; later, the active rows must keep full rank. Allocation-free after
    /// build (the index vectors have capacity n).
    pub(super) fn choose_partition(&mut self, initial: bool) -> Result<(), CoreError> {
        let n = self.topo.n;
        let m_all = self.topo.m_all;
        self.ws.part_work.copy_from(&self.ws.phiz);
        for r in 0..m_all {
            self.ws.row_used[r] = false;
        }
        for k in 0..n {
            self.ws.col_used[k] = false;
        }
        // Rows that may pivot.
        let mut scale = 0.0_f64;
        for r in 0..m_all {
            for k in 0..n {
                scale = scale.max(self.ws.part_work[(r, k)].abs());
            }
        }
        if !initial {
            // only the active rows take part
            for r in 0..m_all {
                self.ws.row_used[r] = true;
            }
            for j in 0..self.part.active_rows.len() {
                self.ws.row_used[self.part.active_rows[j]] = false;
            }
        }
        let tol = 1e-9 * scale.max(1e-300);
        let target = if initial {
            m_all
        } else {
            self.part.active_rows.len()
        };
        self.part.dep.clear();
        self.part.active_rows.clear();
        for _ in 0..target {
            // best pivot, first among non-preferred columns
            let mut best = (0.0_f64, usize::MAX, usize::MAX);
            let mut best_pref = (0.0_f64, usize::MAX, usize::MAX);
            for r in 0..m_all {
                if self.ws.row_used[r] {
                    continue;
                }
                for k in 0..n {
                    if self.ws.col_used[k] {
                        continue;
                    }
                    let v = self.ws.part_work[(r, k)].abs();
                    if self.part.preferred[k] {
                        if v > best_pref.0 {
                            best_pref = (v, r, k);
                        }
                    } else if v > best.0 {
                        best = (v, r, k);
                    }
                }
            }
            // A preferred column is taken only when no other gives a usable pivot.
            let (v, r, k) = if best.0 > 1e-6 * scale {
                best
            } else if best_pref.0 > best.0 {
                best_pref
            } else {
                best
            };
            if v.is_nan() || v <= tol {
                break;
            }
            self.ws.row_used[r] = true;
            self.ws.col_used[k] = true;
            self.part.dep.push(k);
            self.part.active_rows.push(r);
            let pv = self.ws.part_work[(r, k)];
            for r2 in 0..m_all {
                if self.ws.row_used[r2] {
                    continue;
                }
                let f = self.ws.part_work[(r2, k)] / pv;
                if f != 0.0 {
                    for k2 in 0..n {
                        let x = self.ws.part_work[(r, k2)];
                        self.ws.part_work[(r2, k2)] -= f * x;
                    }
                }
            }
        }
        if !initial && self.part.dep.len() < target {
            return Err(CoreError::Singular(
                "the constraint Jacobian lost rank: no valid coordinate partition".into(),
            ));
        }
        self.part.dep.sort_unstable();
        self.part.active_rows.sort_unstable();
        self.part.m = self.part.dep.len();
        self.part.indep.clear();
        for k in 0..n {
            self.part.indep_pos[k] = usize::MAX;
            if !self.ws.col_used[k] {
                self.part.indep_pos[k] = self.part.indep.len();
                self.part.indep.push(k);
            }
        }
        self.part.cset.clear();
        for (j, &k) in self.part.indep.iter().enumerate() {
            if self.topo.in_loop[k] {
                self.part.cset.push(j);
            }
        }
        for k in 0..n {
            self.part.dep_pos[k] = usize::MAX;
        }
        for (a, &k) in self.part.dep.iter().enumerate() {
            self.part.dep_pos[k] = a;
        }
        self.reduced_envelope();
        self.rdc_pattern();
        self.phizd_blocks();
        self.reduced_program();
        let ni = self.part.indep.len();
        self.part.prog.finish(&self.topo.bodies, ni);
        for a in self.ws.sacc.iter_mut() {
            *a = Vec6::zeros();
        }
        self.part.nr_bodies.clear();
        for i in 0..self.topo.bodies.len() {
            let bk = &self.topo.bodies[i];
            let mut f = bk.parent.is_some_and(|p| self.ws.body_flag[p]);
            for k in bk.q0..bk.q0 + bk.nq {
                if self.ws.col_used[k] {
                    f = true;
                }
            }
            self.ws.body_flag[i] = f;
            if f {
                self.part.nr_bodies.push(i);
            }
        }
        self.part.generation += 1;
        self.part.lu_valid = false;
        Ok(())
    }

    /// Whether coordinates `k` and `l` have a structural mass-matrix entry: one's body is an
    /// ancestor of the other's, or the same.
    fn coords_coupled(&self, k: usize, l: usize) -> bool {
        let (a, mut b) = {
            let (x, y) = (self.topo.coord_body[k], self.topo.coord_body[l]);
            (x.min(y), x.max(y))
        };
        // parents have smaller indices than their children
        while b > a {
            match self.topo.bodies[b].parent {
                Some(p) => b = p,
                None => return false,
            }
        }
        b == a
    }

    /// The envelope of `R_z^T M R_z` in the leaves-first order (`part.env_first`), from the
    /// structure: `M_ii` where the bodies are on one path, and for a coupled column (in `cset`)
    /// every row whose coordinate shares a mass entry with some dependent coordinate (R_dC is
    /// taken as dense, a superset). Reversing the tree order puts descendants before ancestors,
    /// so a branch's columns reach only as far as its own and its ancestors' rows.
    fn reduced_envelope(&mut self) {
        let ni = self.part.indep.len();
        let coupled_col = |s: &Self, a: usize| s.topo.in_loop[s.part.indep[a]];
        let touches_dep = |s: &Self, a: usize| {
            let k = s.part.indep[a];
            s.part.dep.iter().any(|&d| s.coords_coupled(d, k))
        };
        let pattern = |s: &Self, a: usize, b: usize| {
            let (ca, cb) = (coupled_col(s, a), coupled_col(s, b));
            s.coords_coupled(s.part.indep[a], s.part.indep[b])
                || (ca && cb)
                || (ca && touches_dep(s, b))
                || (cb && touches_dep(s, a))
        };
        self.part.env_first.clear();
        self.part.env_first.resize(ni, 0);
        for a in 0..ni {
            let last = (a + 1..ni)
                .rev()
                .find(|&b| pattern(self, a, b))
                .unwrap_or(a);
            self.part.env_first[ni - 1 - a] = ni - 1 - last;
        }
    }

    /// Whether constraint `ci` has an active row.
    fn constraint_active(&self, ci: usize) -> bool {
        let c = &self.topo.constraints[ci];
        let rows = if c.kind == ConKind::Point { 3 } else { 1 };
        self.part
            .active_rows
            .iter()
            .any(|&r| r >= c.row && r < c.row + rows)
    }

    /// `part.rdc_nz` from the loop groups: active constraints joined through a shared
    /// dependent coordinate (`ws.con_group` labels each by its group's smallest index).
    fn rdc_pattern(&mut self) {
        let nk = self.topo.constraints.len();
        let (m, nc) = (self.part.m, self.part.cset.len());
        for ci in 0..nk {
            self.ws.con_group[ci] = ci;
        }
        let shares_dep = |s: &Self, a: usize, b: usize| {
            let (ca, cb) = (&s.topo.constraints[a].cols, &s.topo.constraints[b].cols);
            ca.iter()
                .any(|&(k, _)| s.part.dep_pos[k] != usize::MAX && cb.iter().any(|&(k2, _)| k2 == k))
        };
        let mut changed = true;
        while changed {
            changed = false;
            for a in 0..nk {
                for b in a + 1..nk {
                    let (ga, gb) = (self.ws.con_group[a], self.ws.con_group[b]);
                    if ga != gb
                        && self.constraint_active(a)
                        && self.constraint_active(b)
                        && shares_dep(self, a, b)
                    {
                        self.ws.con_group[a] = ga.min(gb);
                        self.ws.con_group[b] = ga.min(gb);
                        changed = true;
                    }
                }
            }
        }
        self.part.rdc_nz.clear();
        self.part.rdc_nz.resize(m * nc, false);
        for c in 0..nc {
            let kc = self.part.indep[self.part.cset[c]];
            for ci in 0..nk {
                let has = self.topo.constraints[ci].cols.iter().any(|&(k, _)| k == kc);
                if !has || !self.constraint_active(ci) {
                    continue;
                }
                for cj in 0..nk {
                    if self.ws.con_group[cj] != self.ws.con_group[ci] || !self.constraint_active(cj)
                    {
                        continue;
                    }
                    for &(k, _) in &self.topo.constraints[cj].cols {
                        let a = self.part.dep_pos[k];
                        if a != usize::MAX {
                            self.part.rdc_nz[a + c * m] = true;
                        }
                    }
                }
            }
        }
    }

    /// Loop group (`ws.con_group`) of the constraint holding equation `row`.
    fn row_group(&self, row: usize) -> usize {
        let ci = self
            .topo
            .constraints
            .iter()
            .rposition(|c| c.row <= row)
            .expect("every row belongs to a constraint");
        self.ws.con_group[ci]
    }

    /// Loop group of dependent coordinate `k`: that of an active constraint containing it.
    fn dep_group(&self, k: usize) -> Option<usize> {
        (0..self.topo.constraints.len())
            .find(|&ci| {
                self.constraint_active(ci)
                    && self.topo.constraints[ci].cols.iter().any(|c| c.0 == k)
            })
            .map(|ci| self.ws.con_group[ci])
    }

    /// `part.blocks` (after `rdc_pattern`): runs of one loop group in the active-row order,
    /// kept only if the dependent order has the same group at every position and no group
    /// comes back after its run; otherwise Phi_zd is factored as one block.
    fn phizd_blocks(&mut self) {
        let m = self.part.m;
        self.part.blocks.clear();
        let mut ok = true;
        let mut o = 0;
        while o < m && ok {
            let g = self.row_group(self.part.active_rows[o]);
            let mut e = o;
            while e < m && self.row_group(self.part.active_rows[e]) == g {
                ok &= self.dep_group(self.part.dep[e]) == Some(g);
                e += 1;
            }
            ok &= (e..m).all(|a| {
                self.row_group(self.part.active_rows[a]) != g
                    && self.dep_group(self.part.dep[a]) != Some(g)
            });
            self.part.blocks.push((o, e - o));
            o = e;
        }
        if !ok {
            self.part.blocks.clear();
            self.part.blocks.push((0, m));
        }
        if m == 0 {
            self.part.blocks.clear();
        }
    }

    /// The [`super::dynamics::ReducedProgram`] of the current partition (after `rdc_pattern`).
    fn reduced_program(&mut self) {
        let ni = self.part.indep.len();
        let m = self.part.m;
        let part = &mut self.part;
        let p = &mut part.prog;
        p.first.clear();
        p.col_j.clear();
        p.term_start.clear();
        p.terms.clear();
        p.entry_start.clear();
        p.entries.clear();
        p.col_src.clear();
        p.mixed.clear();
        p.n = self.topo.n;
        for bl in &self.topo.bodies {
            p.first.push(p.col_j.len());
            let own = bl.q0..bl.q0 + bl.nq;
            let has_dep = own.clone().any(|k| part.dep_pos[k] != usize::MAX);
            for (j, &k) in part.indep.iter().enumerate() {
                let start = p.terms.len();
                if own.contains(&k) {
                    p.terms.push((k, usize::MAX));
                }
                let coupled = part.cset.iter().position(|&x| x == j);
                if let (true, Some(c)) = (has_dep, coupled) {
                    for kd in own.clone() {
                        let a = part.dep_pos[kd];
                        if a != usize::MAX && part.rdc_nz[a + c * m] {
                            p.terms.push((kd, a + c * m));
                        }
                    }
                }
                if p.terms.len() > start {
                    if p.terms.len() == start + 1 && p.terms[start].1 == usize::MAX {
                        p.col_src.push(k);
                    } else {
                        p.col_src.push(p.n + p.mixed.len());
                        p.mixed.push(p.col_j.len());
                    }
                    p.term_start.push(start);
                    p.col_j.push(j);
                }
            }
        }
        p.first.push(p.col_j.len());
        p.term_start.push(p.terms.len());
        // entry (p, q), p <= q in independent positions, of the reversed upper triangle
        let at = |a: usize, b: usize| {
            let (lo, hi) = (a.min(b), a.max(b));
            (ni - 1 - hi) + (ni - 1 - lo) * ni
        };
        for (l, bl) in self.topo.bodies.iter().enumerate() {
            for e in p.first[l]..p.first[l + 1] {
                p.entry_start.push(p.entries.len());
                let j = p.col_j[e];
                for e2 in p.first[l]..=e {
                    p.entries.push((p.col_src[e2], at(p.col_j[e2], j), 1.0));
                }
                let mut anc = bl.parent;
                while let Some(k) = anc {
                    for e2 in p.first[k]..p.first[k + 1] {
                        let j2 = p.col_j[e2];
                        let w = if j2 == j { 2.0 } else { 1.0 };
                        p.entries.push((p.col_src[e2], at(j2, j), w));
                    }
                    anc = self.topo.bodies[k].parent;
                }
            }
        }
        p.entry_start.push(p.entries.len());
    }

    pub(super) fn max_active_residual(&self) -> f64 {
        let mut r = 0.0_f64;
        for &row in &self.part.active_rows {
            let v = self.state.phi[row].abs();
            if !v.is_finite() {
                return f64::INFINITY;
            }
            r = r.max(v);
        }
        r
    }

    /// Copies the diagonal blocks of Phi_zd (active rows x dependent columns) into `lu` and
    /// factors them (`(min, max)` pivot magnitude over all blocks).
    pub(super) fn factor_phizd(&mut self) -> (f64, f64) {
        let (mut mn, mut mx) = (f64::INFINITY, 0.0_f64);
        let part = &mut self.part;
        for &(o, k) in &part.blocks {
            for a in o..o + k {
                let r = part.active_rows[a];
                for b in o..o + k {
                    part.lu[(a, b)] = self.ws.phiz[(r, part.dep[b])];
                }
            }
            let (bmn, bmx) = linalg::lu_factor(&mut part.lu, o, k, &mut part.piv[o..o + k]);
            mx = mx.max(bmx);
            if bmn == 0.0 {
                return (0.0, mx);
            }
            mn = mn.min(bmn);
        }
        if part.blocks.is_empty() {
            return (0.0, 0.0);
        }
        (mn, mx)
    }

    /// Newton-Raphson on the dependent coordinates after a full forward kinematics. With
    /// `chord`, the steps first reuse the LU of Phi_zd from the previous converged
    /// configuration (its error is O(step), so it contracts by about that factor per
    /// iteration); a fresh Jacobian is taken as soon as the residual stops falling fast.
    pub(super) fn solve_positions(&mut self, chord: bool) -> Result<usize, CoreError> {
        self.fk_all();
        if self.topo.m_all == 0 {
            return Ok(0);
        }
        let mut use_chord = chord && self.part.lu_valid;
        let mut prev = f64::INFINITY;
        let mut res = f64::INFINITY;
        for iter in 0..=self.max_iter {
            self.eval_phi();
            res = self.max_active_residual();
            if res <= self.tol {
                return Ok(iter);
            }
            if !res.is_finite() || iter == self.max_iter {
                break;
            }
            if use_chord && res > 0.1 * prev {
                use_chord = false;
            }
            if !use_chord {
                self.part.lu_valid = false;
                self.eval_phiz();
                let (mn, _) = self.factor_phizd();
                if mn == 0.0 {
                    break;
                }
            }
            prev = res;
            for (a, &r) in self.part.active_rows.iter().enumerate() {
                self.ws.tmp_m[a] = self.state.phi[r];
            }
            self.part.phizd_solve(&mut self.ws.tmp_m);
            for (a, &k) in self.part.dep.iter().enumerate() {
                self.state.z[k] -= self.ws.tmp_m[a];
            }
            self.fk_nr();
        }
        Err(CoreError::ConstraintsNotConverged {
            residual: res,
            iterations: self.max_iter,
        })
    }

    /// R_z (dependent rows, coupled columns) = -Phi_zd^-1 Phi_zC with the current LU, block
    /// by block: a block whose loop group does not contain the column gets zeros.
    pub(super) fn compute_rdc(&mut self) {
        let m = self.part.m;
        let part = &mut self.part;
        for c in 0..part.cset.len() {
            let k = part.indep[part.cset[c]];
            for &(o, nb) in &part.blocks {
                let x = &mut self.ws.tmp_m[o..o + nb];
                if part.rdc_nz[o + c * m] {
                    for (xa, &r) in x.iter_mut().zip(&part.active_rows[o..o + nb]) {
                        *xa = -self.ws.phiz[(r, k)];
                    }
                    linalg::lu_solve(&part.lu, o, nb, &part.piv[o..o + nb], x);
                } else {
                    x.fill(0.0);
                }
                for (a, &xa) in x.iter().enumerate() {
                    part.rdc[(o + a, c)] = xa;
                }
            }
        }
    }

    /// Newton-Raphson tolerance on max |Phi| (m or m^2; default 1e-12).
    pub fn set_constraint_tolerance(&mut self, tol: f64) -> Result<(), CoreError> {
        self.tol = crate::error::check_range("constraint_tolerance", tol, 1e-15, 1e-3)?;
        Ok(())
    }

    /// Forces the given coordinates (indices into z) to stay independent if the constraints
    /// allow it, re-choosing the partition at the current state (positions and velocities
    /// kept). May allocate; not for the inner loop.
    pub fn set_preferred_independent(&mut self, coords: &[usize]) -> Result<(), CoreError> {
        if let Some(&k) = coords.iter().find(|&&k| k >= self.topo.n) {
            return Err(CoreError::invalid(
                "coords",
                k,
                format!("< {} (coordinates)", self.topo.n),
            ));
        }
        for p in self.part.preferred.iter_mut() {
            *p = false;
        }
        for &k in coords {
            self.part.preferred[k] = true;
        }
        if self.topo.m_all > 0 {
            self.eval_phiz();
            self.choose_partition(false)?;
        }
        let zi: Vec<f64> = self.part.indep.iter().map(|&k| self.state.z[k]).collect();
        let zid: Vec<f64> = self.part.indep.iter().map(|&k| self.state.zd[k]).collect();
        self.update_inner(&zi, &zid, false)
    }
}
