//! Loop-closure constraints: `Phi`, `Phi_z`, `Phi'_z z'`, the coordinate partition, the
//! Newton-Raphson position solve and `R_z`.

use super::kinematics::{FkList, point_at};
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

    /// Phi at the current positions. Stores each constraint's two points (global) in
    /// `ws.con_ends`, which [`Self::eval_phiz`] and [`Self::eval_cvec`] read: they are called
    /// only at the configuration of the last `eval_phi` (after convergence, or inside an
    /// iteration before the step).
    pub(super) fn eval_phi(&mut self) {
        let (pos, rot, phi) = (&self.state.pos, &self.state.rot, &mut self.state.phi);
        for (c, e) in self
            .topo
            .constraints
            .iter()
            .zip(self.ws.con_ends.iter_mut())
        {
            let p_a = point_at(pos, rot, c.a, &c.pa);
            let p_b = point_at(pos, rot, c.b, &c.pb);
            *e = (p_a, p_b);
            let d = p_b - p_a;
            let row = c.row;
            match c.kind {
                ConKind::Distance(l2) => phi[row] = d.norm_squared() - l2,
                ConKind::Point => {
                    phi[row] = d.x;
                    phi[row + 1] = d.y;
                    phi[row + 2] = d.z;
                }
            }
        }
    }

    /// Analytic Phi_z on the structural entries (velocity of each point per unit coordinate
    /// rate: b^s + b^w x p). The column's sign (+1 toward B, -1 toward A) is applied to the
    /// finished entry: negation is exact, so this equals scaling the velocity first.
    pub(super) fn eval_phiz(&mut self) {
        let (state, phiz) = (&self.state, &mut self.ws.phiz);
        for (c, &(p_a, p_b)) in self.topo.constraints.iter().zip(&self.ws.con_ends) {
            let row = c.row;
            let vel = |k: usize, sign: f64| {
                let b = &state.bcol[k];
                top(b) + bot(b).cross(if sign > 0.0 { &p_b } else { &p_a })
            };
            match c.kind {
                ConKind::Distance(_) => {
                    let d = p_b - p_a;
                    for &(k, sign) in &c.cols {
                        let e = 2.0 * d.dot(&vel(k, sign));
                        phiz[(row, k)] = if sign > 0.0 { e } else { -e };
                    }
                }
                ConKind::Point => {
                    for &(k, sign) in &c.cols {
                        let v = vel(k, sign);
                        let v = if sign > 0.0 { v } else { -v };
                        phiz.fixed_view_mut::<3, 1>(row, k).copy_from(&v);
                    }
                }
            }
        }
    }

    /// Phi'_z z' analytically from the point velocities and accelerations at z'' = 0.
    pub(super) fn eval_cvec(&mut self) {
        let (state, cvec) = (&self.state, &mut self.ws.cvec);
        for (c, &(p_a, p_b)) in self.topo.constraints.iter().zip(&self.ws.con_ends) {
            let (va, aa) = state.point_vel_acc0(c.a, &p_a);
            let (vb, ab) = state.point_vel_acc0(c.b, &p_b);
            let row = c.row;
            match c.kind {
                ConKind::Distance(_) => {
                    let dv = vb - va;
                    cvec[row] = 2.0 * dv.norm_squared() + 2.0 * (p_b - p_a).dot(&(ab - aa));
                }
                ConKind::Point => {
                    let da = ab - aa;
                    cvec[row] = da.x;
                    cvec[row + 1] = da.y;
                    cvec[row + 2] = da.z;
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
        // The Newton-Raphson iterations re-run only the loop bodies some constraint point
        // depends on (the knuckles); the others below a dependent coordinate (the wheels)
        // are run once, after convergence.
        let nb = self.topo.bodies.len();
        self.ws.body_need[..nb].fill(false);
        for c in &self.topo.constraints {
            for i in [c.a, c.b].into_iter().flatten() {
                self.ws.body_need[i] = true;
            }
        }
        for i in (0..nb).rev() {
            if let (true, Some(p)) = (self.ws.body_need[i], self.topo.bodies[i].parent) {
                self.ws.body_need[p] = true;
            }
        }
        self.part.nr_con.clear();
        self.part.nr_rest.clear();
        self.part.fk_first.clear();
        for i in 0..nb {
            match (self.ws.body_flag[i], self.ws.body_need[i]) {
                (true, false) => self.part.nr_rest.push(i),
                (true, true) => {
                    self.part.nr_con.push(i);
                    self.part.fk_first.push(i);
                }
                (false, _) => self.part.fk_first.push(i),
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
        for (bi, &(o, k)) in part.blocks.iter().enumerate() {
            let (rows, deps) = (&part.active_rows[o..o + k], &part.dep[o..o + k]);
            let (bmn, bmx) = if k == super::LOOP_BLOCK {
                let a = &mut part.lu3[bi];
                for (col, &kd) in a.iter_mut().zip(deps) {
                    for (x, &r) in col.iter_mut().zip(rows) {
                        *x = self.ws.phiz[(r, kd)];
                    }
                }
                linalg::lu_factor3(a, &mut part.piv3[bi])
            } else {
                for (a, &r) in (o..).zip(rows) {
                    for (b, &kd) in (o..).zip(deps) {
                        part.lu[(a, b)] = self.ws.phiz[(r, kd)];
                    }
                }
                linalg::lu_factor(&mut part.lu, o, k, &mut part.piv[o..o + k])
            };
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
        if self.topo.m_all == 0 || self.part.nr_rest.is_empty() {
            // (also before the first partition, when the body lists are empty)
            self.fk_all();
            if self.topo.m_all == 0 {
                return Ok(0);
            }
        } else {
            self.fk_list(FkList::First);
        }
        let r = self.newton_raphson(chord);
        self.fk_list(FkList::Rest);
        r
    }

    /// The iterations of [`Self::solve_positions`], after the forward kinematics of all
    /// bodies but `part.nr_rest`.
    fn newton_raphson(&mut self, chord: bool) -> Result<usize, CoreError> {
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
            self.fk_list(FkList::Constrained);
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
        let phiz = &self.ws.phiz;
        for c in 0..part.cset.len() {
            let k = part.indep[part.cset[c]];
            for (bi, &(o, nb)) in part.blocks.iter().enumerate() {
                let nz = part.rdc_nz[o + c * m];
                let rows = &part.active_rows[o..o + nb];
                let out = &mut part.rdc.as_mut_slice()[o + c * m..o + c * m + nb];
                if nb == super::LOOP_BLOCK {
                    // a corner's block on the stack: no slices for the kernel
                    let mut x = [0.0; super::LOOP_BLOCK];
                    if nz {
                        for (xa, &r) in x.iter_mut().zip(rows) {
                            *xa = -phiz[(r, k)];
                        }
                        linalg::lu_solve3(&part.lu3[bi], &part.piv3[bi], &mut x);
                    }
                    out.copy_from_slice(&x);
                } else if nz {
                    for (xa, &r) in out.iter_mut().zip(rows) {
                        *xa = -phiz[(r, k)];
                    }
                    linalg::lu_solve(&part.lu, o, nb, &part.piv[o..o + nb], out);
                } else {
                    out.fill(0.0);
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

#[cfg(test)]
mod tests {
    use super::super::LOOP_BLOCK;
    use super::linalg;
    use crate::road::Road;
    use crate::sim::{SimSettings, Simulation};
    use crate::vehicle::VehicleConfig;
    use nalgebra::DMatrix;

    /// On the paper vehicle over the first bump (its states, not random matrices), the 3x3
    /// kernels give what the slice LU gives on the same blocks of Phi_zd: the factors and R_dC
    /// bit for bit. Both run the same operations in the same order, so exact equality is the
    /// tolerance. Also checks that the vehicle takes the fixed path at all (two 3x3 blocks).
    #[test]
    fn vehicle_loop_blocks_match_the_slice_lu_bit_for_bit() {
        let s = SimSettings {
            initial_speed_m_per_s: 25.0 / 3.6,
            ..SimSettings::default()
        };
        let cfg = VehicleConfig::paper_default();
        let mut sim = Simulation::new(&cfg, &Road::paper_default(), &s).expect("vehicle");
        let mut checked = 0;
        for i in 0..2200 {
            sim.step(0.0).unwrap();
            if i < 1400 || i % 50 != 0 {
                continue;
            }
            let m = sim.vehicle().model();
            let p = &m.part;
            assert_eq!(p.blocks.len(), 2);
            for (bi, &(o, k)) in p.blocks.iter().enumerate() {
                assert_eq!(k, LOOP_BLOCK);
                let mut a =
                    DMatrix::from_fn(k, k, |r, c| m.ws.phiz[(p.active_rows[o + r], p.dep[o + c])]);
                let mut piv = [0; LOOP_BLOCK];
                let (mn, _) = linalg::lu_factor(&mut a, 0, k, &mut piv);
                assert!(mn > 0.0);
                assert_eq!(piv, p.piv3[bi]);
                for r in 0..k {
                    for c in 0..k {
                        assert_eq!(a[(r, c)].to_bits(), p.lu3[bi][c][r].to_bits());
                    }
                }
                for c in 0..p.cset.len() {
                    let kc = p.indep[p.cset[c]];
                    let mut x: Vec<f64> = (0..k)
                        .map(|r| -m.ws.phiz[(p.active_rows[o + r], kc)])
                        .collect();
                    linalg::lu_solve(&a, 0, k, &piv, &mut x);
                    for (r, xr) in x.iter().enumerate() {
                        let got = p.rdc[(o + r, c)];
                        if p.rdc_nz[o + c * p.m] {
                            assert_eq!(xr.to_bits(), got.to_bits());
                        } else {
                            assert_eq!(got, 0.0);
                        }
                    }
                }
            }
            checked += 1;
        }
        assert_eq!(checked, 16);
    }
}
