//! Applied forces, force elements, the backward pass of inertias and forces, the mass matrix
//! and the reduced equations `(R_z^T M R_z) z''_i = R_z^T (rhs - M S_c)`.

use super::joint::BodyKin;
use super::spatial::{Inertia6, bot, dot6, six, top};
use super::{BodyId, Mat3, Model, Vec3, Vec6, linalg};
use crate::CoreError;
use nalgebra::DMatrix;

#[derive(Clone, Copy, Debug)]
pub(super) enum ForceElement {
    Joint {
        coord: usize,
        k: f64,
        c: f64,
        rest: f64,
        preload: f64,
    },
    Point {
        a: Option<usize>,
        pa: Vec3,
        b: Option<usize>,
        pb: Vec3,
        k: f64,
        c: f64,
        l0: f64,
        preload: f64,
    },
}

/// For every coordinate l, the coordinates k <= l with a structural M_kl (l's own body's up to
/// l, then each ancestor's), flattened: `rows[start[l]..start[l + 1]]`. Built once so the
/// assembly is one flat loop per column instead of a walk up the tree.
#[derive(Clone, Debug, Default)]
pub(super) struct MassPattern {
    pub(super) start: Vec<usize>,
    pub(super) rows: Vec<usize>,
}

impl MassPattern {
    pub(super) fn new(bodies: &[BodyKin], n: usize) -> Self {
        let mut start = Vec::with_capacity(n + 1);
        let mut rows = Vec::new();
        start.push(0);
        for bl in bodies {
            for cl in bl.q0..bl.q0 + bl.nq {
                rows.extend(bl.q0..=cl);
                let mut j = bl.parent;
                while let Some(jj) = j {
                    let bj = &bodies[jj];
                    rows.extend(bj.q0..bj.q0 + bj.nq);
                    j = bj.parent;
                }
                start.push(rows.len());
            }
        }
        MassPattern { start, rows }
    }
}

/// Fills the upper triangle of M (pattern entries only) from M^S and the b columns:
/// M_kl = b_k^T M^S_l b_l for k on the path to l (k's body an ancestor of l's, or l's own).
/// Ancestors' coordinates have smaller indices, so k <= l. (Diagnostics: the dynamics form
/// `R_z^T M R_z` by [`ReducedProgram`] without M.)
pub(super) fn assemble_mass_upper(
    bodies: &[BodyKin],
    pattern: &MassPattern,
    bcol: &[Vec6],
    ms: &[Inertia6],
    out: &mut DMatrix<f64>,
) {
    let n = out.nrows();
    let o = out.as_mut_slice();
    let mut cl = 0;
    for (l, bl) in bodies.iter().enumerate() {
        let msl = &ms[l];
        for _ in 0..bl.nq {
            let x = msl.mul(&bcol[cl]);
            let col = &mut o[cl * n..cl * n + cl + 1];
            for &k in &pattern.rows[pattern.start[cl]..pattern.start[cl + 1]] {
                col[k] = dot6(&bcol[k], &x);
            }
            cl += 1;
        }
    }
}

/// `R_z^T M R_z` accumulated by the tree, with equivalent columns. Body L's twist per unit
/// rate of independent coordinate j is `c_Lj = sum over L's own coordinates k of b_k R_kj`:
/// `b_k` for an own independent coordinate and, for a body with dependent coordinates,
/// `sum b_k R_dC(k, c)` for each coupled column c its loop group reaches. With `C_L` these
/// columns, `R_z^T M R_z = sum over L [C_L^T M^S_L C_L + sum over strict ancestors K of L
/// (C_K^T M^S_L C_L + C_L^T M^S_L C_K)]`: the semi-recursive mass matrix of a tree whose
/// loop bodies move with the coupled coordinates, so neither M nor its dependent columns are
/// formed. Built with the partition (capacities reserved at build: allocation-free).
#[derive(Clone, Debug, Default)]
pub(super) struct ReducedProgram {
    /// Equivalent columns of body L: `first[L]..first[L + 1]` (bodies in tree order).
    pub(super) first: Vec<usize>,
    /// Independent position j of each equivalent column.
    pub(super) col_j: Vec<usize>,
    /// Terms of equivalent column e, `terms[term_start[e]..term_start[e + 1]]`: a coordinate
    /// k and the flat index of its factor in R_dC (`usize::MAX`: the unit factor of an own
    /// independent coordinate).
    pub(super) term_start: Vec<usize>,
    pub(super) terms: Vec<(usize, usize)>,
    /// Where each equivalent column is read in the column buffer of [`Self::columns`]: `k`
    /// for a plain `b_k` (the buffer starts with all b columns, copied whole), `n + i` for
    /// the i-th column of `mixed`.
    pub(super) col_src: Vec<usize>,
    /// The equivalent columns that are not a single `b_k` (the loop bodies').
    pub(super) mixed: Vec<usize>,
    /// Number of coordinates n (the b columns at the head of the buffer).
    pub(super) n: usize,
    /// For equivalent column e of body L, `entries[entry_start[e]..entry_start[e + 1]]`: the
    /// products `c_e2 . (M^S_L c_e)` to add (e2 one of L's columns up to e, then every
    /// ancestor's), as e2's place in the column buffer, the flat index of the entry in the reversed upper triangle that
    /// [`linalg::arrow_cholesky_factor`] reads, and a weight: 2 when a cross term and its
    /// transpose land on the same diagonal entry, else 1.
    pub(super) entry_start: Vec<usize>,
    pub(super) entries: Vec<(usize, usize, f64)>,
    /// The dense root block ([`Self::split_root`]): whether it is split off, the root's
    /// columns' places in the column buffer in the arrow factor's trailing order, and for
    /// each equivalent column the leading row of the factor's coupling rows `W` its products
    /// with them go to (`usize::MAX`: a root column, or not below the root).
    pub(super) root_split: bool,
    pub(super) root_src: [usize; linalg::ROOT],
    pub(super) root_row: Vec<usize>,
    /// What [`Self::accumulate`] reads per equivalent column, in one record (built by
    /// [`Self::finish`]).
    pub(super) ops: Vec<ColumnOp>,
}

/// One equivalent column's step of [`ReducedProgram::accumulate`]: its place in the column
/// buffer, its range of entries and its row of the arrow factor's `W` (`usize::MAX`: none),
/// read as one record instead of four indexed lookups.
#[derive(Clone, Copy, Debug)]
pub(super) struct ColumnOp {
    src: usize,
    start: usize,
    end: usize,
    root_row: usize,
}

impl ReducedProgram {
    /// Reserves for any partition of these bodies: a body has at most its own coordinates
    /// plus every loop coordinate as equivalent columns (only loop coordinates become
    /// dependent or coupled).
    pub(super) fn reserve(&mut self, bodies: &[BodyKin], in_loop: &[bool]) {
        let nloop = in_loop.iter().filter(|&&x| x).count();
        let ecap = |b: &BodyKin| {
            let looped = (b.q0..b.q0 + b.nq).any(|k| in_loop[k]);
            b.nq + if looped { nloop } else { 0 }
        };
        let (mut ne, mut nt, mut nn) = (0, 0, 0);
        for b in bodies {
            let e = ecap(b);
            ne += e;
            nt += e * (1 + b.nq);
            let mut path = e;
            let mut p = b.parent;
            while let Some(pp) = p {
                path += ecap(&bodies[pp]);
                p = bodies[pp].parent;
            }
            nn += e * path;
        }
        self.first.reserve(bodies.len() + 1);
        self.col_j.reserve(ne);
        self.term_start.reserve(ne + 1);
        self.terms.reserve(nt);
        self.col_src.reserve(ne);
        self.mixed.reserve(ne);
        self.entry_start.reserve(ne + 1);
        self.entries.reserve(nn);
        self.root_row.reserve(ne);
        self.ops.reserve(ne);
    }

    /// Completes the program after its entries are built (`ni` independent coordinates):
    /// [`Self::split_root`], then the per-column records.
    pub(super) fn finish(&mut self, bodies: &[BodyKin], ni: usize) {
        self.split_root(bodies, ni);
        self.ops.clear();
        for e in 0..self.col_j.len() {
            self.ops.push(ColumnOp {
                src: self.col_src[e],
                start: self.entry_start[e],
                end: self.entry_start[e + 1],
                root_row: self.root_row.get(e).copied().unwrap_or(usize::MAX),
            });
        }
    }

    /// Splits the products with a floating root's columns off the entries (after the build,
    /// `ni` independent coordinates): every column below the root has exactly [`linalg::ROOT`]
    /// of them, and they fill the arrow factor's coupling block `B` row by row, so
    /// [`Self::accumulate`] forms them as one fixed 6 x 6 product per column into the rows
    /// of `W` instead of six indexed scatters, and the factor reads `B` without a gather. Same
    /// products added in the same order: the same bits. Left unsplit (the plain entries)
    /// unless body 0 is a root whose 6 columns are its own independent coordinates 0..6 (the
    /// factor's trailing block) and no other column lands in that block.
    fn split_root(&mut self, bodies: &[BodyKin], ni: usize) {
        const R: usize = linalg::ROOT;
        self.root_split = false;
        self.root_row.clear();
        let ne = self.col_j.len();
        let nl = ni.wrapping_sub(R);
        let ok = ni > R
            && bodies.first().is_some_and(|b| b.parent.is_none())
            && self.first.get(1) == Some(&R)
            && (0..R).all(|e| self.col_j[e] == e && self.col_src[e] < self.n)
            && self.col_j[R..].iter().all(|&j| j >= R);
        if !ok {
            return;
        }
        // reversed trailing column nl + c is independent position R - 1 - c
        for c in 0..R {
            self.root_src[c] = self.col_src[R - 1 - c];
        }
        let is_root_entry = |t: usize| t / ni >= nl && t % ni < nl;
        for (l, b) in bodies.iter().enumerate() {
            let mut below = false;
            let mut p = b.parent;
            while let Some(k) = p {
                below |= k == 0;
                p = bodies[k].parent;
            }
            for e in self.first[l]..self.first[l + 1] {
                self.root_row.push(if below {
                    ni - 1 - self.col_j[e]
                } else {
                    usize::MAX
                });
            }
        }
        // every column below the root: its root entries are the 6 products, unit weight
        for e in 0..ne {
            let es = &self.entries[self.entry_start[e]..self.entry_start[e + 1]];
            let r = self.root_row[e];
            let mut count = 0;
            for &(src, t, w) in es {
                if is_root_entry(t) {
                    let c = t / ni - nl;
                    if r == usize::MAX || t % ni != r || src != self.root_src[c] || w != 1.0 {
                        self.root_row.clear();
                        return;
                    }
                    count += 1;
                }
            }
            if r != usize::MAX && count != R {
                self.root_row.clear();
                return;
            }
        }
        // drop them from the entries, in place (the write index never passes the read one)
        let mut wr = 0;
        let mut start = self.entry_start[0];
        for e in 0..ne {
            let end = self.entry_start[e + 1];
            self.entry_start[e] = wr;
            for i in start..end {
                let en = self.entries[i];
                if !is_root_entry(en.1) {
                    self.entries[wr] = en;
                    wr += 1;
                }
            }
            start = end;
        }
        self.entry_start[ne] = wr;
        self.entries.truncate(wr);
        self.root_split = true;
    }

    /// Writes the coupling rows of [`Self::accumulate`] into the reversed upper triangle `mr`
    /// (leading dimension `ni`), where the unsplit entries would have put them.
    pub(super) fn root_into(&self, root_b: &[[f64; linalg::ROOT]], mr: &mut [f64], ni: usize) {
        if self.root_split {
            let nl = ni - linalg::ROOT;
            for (p, row) in root_b[..nl].iter().enumerate() {
                for (c, &v) in row.iter().enumerate() {
                    mr[p + (nl + c) * ni] += v;
                }
            }
        }
    }

    /// Length of the column buffer of [`Self::columns`].
    pub(super) fn buffer_len(&self) -> usize {
        self.n + self.mixed.len()
    }

    /// The column buffer at the current b columns and R_dC (`rdc` column-major): all b
    /// columns, then the mixed equivalent columns.
    pub(super) fn columns(&self, bcol: &[Vec6], rdc: &[f64], out: &mut [Vec6]) {
        let (plain, mixed) = out.split_at_mut(self.n);
        plain.copy_from_slice(bcol);
        let term = |&(k, r): &(usize, usize)| {
            if r == usize::MAX {
                bcol[k]
            } else {
                bcol[k] * rdc[r]
            }
        };
        for (&e, o) in self.mixed.iter().zip(mixed) {
            let ts = &self.terms[self.term_start[e]..self.term_start[e + 1]];
            let mut c = term(&ts[0]);
            for t in &ts[1..] {
                c += term(t);
            }
            *o = c;
        }
    }

    /// Adds `R_z^T M R_z` (upper triangle, reversed order, leading dimension as `mr`'s
    /// entries were indexed at build) into `mr` from M^S per body and the equivalent columns;
    /// with the root split ([`Self::split_root`]), its coupling block `B` into the rows of
    /// `root_b` instead (to be zeroed by the caller).
    pub(super) fn accumulate(
        &self,
        ms: &[Inertia6],
        cols: &[Vec6],
        mr: &mut [f64],
        root_b: &mut [[f64; linalg::ROOT]],
    ) {
        let rc = if self.root_split {
            self.root_src.map(|k| cols[k])
        } else {
            [Vec6::zeros(); linalg::ROOT]
        };
        for (l, msl) in ms.iter().enumerate() {
            for op in &self.ops[self.first[l]..self.first[l + 1]] {
                let x = msl.mul(&cols[op.src]);
                for &(e2, t, w) in &self.entries[op.start..op.end] {
                    mr[t] += w * dot6(&cols[e2], &x);
                }
                if let Some(row) = root_b.get_mut(op.root_row) {
                    for (b, c) in row.iter_mut().zip(&rc) {
                        *b += dot6(c, &x);
                    }
                }
            }
        }
    }
}

impl Model {
    /// Applies a force (global, N) at a global point (m) of body `b`, until the next update.
    pub fn apply_force(&mut self, b: BodyId, point: Vec3, force: Vec3) {
        self.state.ext[b.0] += six(force, point.cross(&force));
        self.state.accelerations_valid = false;
    }
    /// Applies a torque (global, N m) to body `b`, until the next update.
    pub fn apply_torque(&mut self, b: BodyId, torque: Vec3) {
        self.state.ext[b.0] += six(Vec3::zeros(), torque);
        self.state.accelerations_valid = false;
    }
    /// Applies a generalized force on coordinate `z_index` (N m on a rotation, N on a
    /// translation; e.g. a drive torque on a wheel spin joint), until the next update.
    pub fn apply_joint_force(&mut self, z_index: usize, q: f64) {
        self.state.qext[z_index] += q;
        self.state.accelerations_valid = false;
    }

    /// Sets the damping coefficient `c` (N s/m) of point spring-damper `element` (the index
    /// [`super::ModelBuilder::add_point_spring_damper`] returned), from the next accelerations
    /// on: a continuously variable damper. Not a point element, or a negative or non-finite
    /// `c`: an error, and nothing changes.
    pub fn set_point_damping(&mut self, element: usize, c: f64) -> Result<(), CoreError> {
        crate::error::check_range("damping", c, 0.0, f64::MAX)?;
        match self.topo.elements.get_mut(element) {
            Some(ForceElement::Point { c: ce, .. }) => {
                *ce = c;
                self.state.accelerations_valid = false;
                Ok(())
            }
            _ => Err(CoreError::invalid(
                "element",
                element,
                "the index of a point spring-damper",
            )),
        }
    }

    // ------------------------------------------------------------------ dynamics

    /// Body `i`'s spatial inertia about the origin (M-bar), its CG (global, m) and its inertia
    /// about the CG in global axes J_G (kg m^2). Inlined into the body loop of
    /// [`Model::accelerations`], so the 25 numbers stay in registers instead of a returned copy.
    #[inline(always)]
    pub(super) fn body_inertia(&self, i: usize) -> (Inertia6, Vec3, Mat3) {
        let bk = &self.topo.bodies[i];
        let a = &self.state.rot[i];
        let g = self.state.pos[i] + a * bk.com;
        let m = bk.mass;
        // J_G = A J A^T and J_O = J_G + m (|g|^2 I - g g^T), both symmetric: the 6 entries of
        // the upper triangle, each in the operation order of the dense products. With principal
        // body axes A J scales A's columns: the dense product's values (its other terms are
        // zeros) for 9 multiplications instead of 27 and 18 additions.
        let aj = if bk.inertia_diagonal {
            let mut aj = *a;
            for c in 0..3 {
                let d = bk.inertia[(c, c)];
                for r in 0..3 {
                    aj[(r, c)] *= d;
                }
            }
            aj
        } else {
            a * bk.inertia
        };
        let g2 = g.norm_squared();
        let mut jg = Mat3::zeros();
        let mut jo = Mat3::zeros();
        for r in 0..3 {
            for c in r..3 {
                let v = aj[(r, 0)] * a[(c, 0)] + aj[(r, 1)] * a[(c, 1)] + aj[(r, 2)] * a[(c, 2)];
                let d = if r == c { g2 } else { 0.0 };
                let o = v + (d - g[r] * g[c]) * m;
                jg[(r, c)] = v;
                jg[(c, r)] = v;
                jo[(r, c)] = o;
                jo[(c, r)] = o;
            }
        }
        (Inertia6 { m, h: g * m, j: jo }, g, jg)
    }

    /// Velocity (m/s) of the global point `p` of body `b` (the ground: zero).
    #[inline]
    pub(super) fn point_vel(&self, b: Option<usize>, p: &Vec3) -> Vec3 {
        match b {
            Some(i) => {
                let z = &self.state.vel[i];
                top(z) + bot(z).cross(p)
            }
            None => Vec3::zeros(),
        }
    }

    /// Length (m or rad), its rate, the unit direction a -> b and the two global endpoints of
    /// force element `e`. Inlined: its 5-value result is otherwise returned through memory
    /// (0.14k instructions per evaluation for the vehicle's 4 dampers).
    #[inline(always)]
    pub(super) fn element_kinematics(&self, e: &ForceElement) -> (f64, f64, Vec3, Vec3, Vec3) {
        match *e {
            ForceElement::Joint { coord, .. } => (
                self.state.z[coord],
                self.state.zd[coord],
                Vec3::zeros(),
                Vec3::zeros(),
                Vec3::zeros(),
            ),
            ForceElement::Point { a, pa, b, pb, .. } => {
                let p_a = self.point_pos(a, &pa);
                let p_b = self.point_pos(b, &pb);
                let va = self.point_vel(a, &p_a);
                let vb = self.point_vel(b, &p_b);
                let d = p_b - p_a;
                let l = d.norm();
                // Coincident endpoints: no direction, no force (documented).
                let u = if l > 1e-12 { d / l } else { Vec3::zeros() };
                (l, u.dot(&(vb - va)), u, p_a, p_b)
            }
        }
    }

    /// Body inertias and velocity-dependent forces, Q-bar - M-bar (P + S_c's part), into
    /// `ws.ms` and `ws.qs`. Kept out of line, as the arrow factor and solve are: inlined into
    /// [`Model::accelerations`] the phases cost 0.2k instructions more per evaluation
    /// (register pressure), and apart callgrind counts each phase.
    #[inline(never)]
    fn body_terms(&mut self) {
        let grav = self.topo.gravity;
        for i in 0..self.topo.bodies.len() {
            if self.topo.bodies[i].inert {
                self.ws.qs[i] = Vec6::zeros();
                self.ws.ms[i] = Inertia6::zero();
                continue;
            }
            let (i6, g, jg) = self.body_inertia(i);
            let z = &self.state.vel[i];
            let w = bot(z);
            let p = self.state.pacc[i] + self.ws.sacc[i];
            let pw = bot(&p);
            // Q-bar - M-bar P of SEMIRECURSIVE.md regrouped about the CG: with
            // a = w x v_g + P_s + P_w x g (the CG's acceleration at z'' = 0), the force is
            // F = m (gravity - a) + f_ext and the moment about the origin
            // g x m (gravity - a) + n_ext - J_G P_w - w x (J_G w) (M-bar P = [m (P_s + P_w x g);
            // m g x (P_s + P_w x g) + J_G P_w]): 5 cross products instead of 8.
            let vg = top(z) + w.cross(&g);
            let a = w.cross(&vg) + top(&p) + pw.cross(&g);
            let e = &self.state.ext[i];
            let fm = (grav - a) * i6.m;
            let jw = jg * w;
            self.ws.qs[i] = six(fm + top(e), g.cross(&fm) + bot(e) - jg * pw - w.cross(&jw));
            self.ws.ms[i] = i6;
        }
    }

    /// Gravity + force elements + applied forces; backward pass; reduced equations; Cholesky.
    /// Writes `z''_i` (ordered as [`Model::independent`]). No heap allocation.
    pub fn accelerations(&mut self, zi_ddot: &mut [f64]) -> Result<(), CoreError> {
        let n = self.topo.n;
        let m = self.part.m;
        let ni = n - m;
        if zi_ddot.len() != ni {
            return Err(CoreError::invalid(
                "zi_ddot.len",
                zi_ddot.len(),
                format!("{ni} (independent coordinates)"),
            ));
        }
        // S_c taken into the bias accelerations: the twist accelerations of z''_d = S_c,
        // accumulated down the loop bodies (the others keep zero), so that the backward pass
        // gives rhs - M S_c directly.
        for j in 0..self.part.nr_bodies.len() {
            let i = self.part.nr_bodies[j];
            let bk = &self.topo.bodies[i];
            let mut a = bk.parent.map_or(Vec6::zeros(), |p| self.ws.sacc[p]);
            for k in bk.q0..bk.q0 + bk.nq {
                let d = self.part.dep_pos[k];
                if d != usize::MAX {
                    a += self.state.bcol[k] * self.part.s[d];
                }
            }
            self.ws.sacc[i] = a;
        }
        self.body_terms();
        // Point force elements act on the bodies' Q.
        for el in &self.topo.elements {
            if let ForceElement::Point {
                a,
                b,
                k,
                c,
                l0,
                preload,
                ..
            } = *el
            {
                let (l, ld, u, p_a, p_b) = self.element_kinematics(el);
                let tension = k * (l - l0) + c * ld - preload;
                let fb = -u * tension;
                if let Some(ib) = b {
                    self.ws.qs[ib] += six(fb, p_b.cross(&fb));
                }
                if let Some(ia) = a {
                    self.ws.qs[ia] -= six(fb, p_a.cross(&fb));
                }
            }
        }
        // Backward pass: children after parents, so reverse order accumulates leaves first.
        for i in (0..self.topo.bodies.len()).rev() {
            if let Some(p) = self.topo.bodies[i].parent {
                let msi = self.ws.ms[i];
                self.ws.ms[p].add(&msi);
                let qsi = self.ws.qs[i];
                self.ws.qs[p] += qsi;
            }
        }
        for k in 0..n {
            self.ws.rhs[k] = dot6(&self.state.bcol[k], &self.ws.qs[self.topo.coord_body[k]])
                + self.state.qext[k];
        }
        for ei in 0..self.topo.elements.len() {
            if let ForceElement::Joint {
                coord,
                k,
                c,
                rest,
                preload,
            } = self.topo.elements[ei]
            {
                self.ws.rhs[coord] +=
                    -k * (self.state.z[coord] - rest) - c * self.state.zd[coord] + preload;
            }
        }
        // R_z^T (rhs - M S_c): the independent rows of R_z are unit rows, the dependent ones
        // R_dC on the coupled columns.
        for (f, &k) in self.ws.fr.iter_mut().zip(&self.part.indep) {
            *f = self.ws.rhs[k];
        }
        let ldr = self.part.rdc.nrows();
        let rdc = self.part.rdc.as_slice();
        for (c, &jc) in self.part.cset.iter().enumerate() {
            let mut v = 0.0;
            for (a, &d) in self.part.dep.iter().enumerate() {
                v += rdc[a + c * ldr] * self.ws.rhs[d];
            }
            self.ws.fr[jc] += v;
        }
        self.part
            .prog
            .columns(&self.state.bcol, rdc, &mut self.ws.ecol);
        let mr = self.ws.mr.as_mut_slice();
        mr.fill(0.0);
        let prog = &self.part.prog;
        if prog.root_split {
            self.ws.root_w.fill([0.0; linalg::ROOT]);
        }
        prog.accumulate(&self.ws.ms, &self.ws.ecol, mr, &mut self.ws.root_w);
        if !linalg::arrow_cholesky_factor(
            &mut self.ws.mr,
            ni,
            &self.part.env_first,
            &mut self.ws.root_w,
            prog.root_split,
        ) {
            return Err(CoreError::Singular(
                "reduced mass matrix is not positive definite (a massless leaf body?)".into(),
            ));
        }
        // the factor is in the leaves-first (reversed) order
        self.ws.fr.reverse();
        linalg::arrow_cholesky_solve(
            &self.ws.mr,
            ni,
            &self.part.env_first,
            &self.ws.root_w,
            &mut self.ws.fr,
        );
        self.ws.fr.reverse();
        for a in 0..ni {
            let x = self.ws.fr[a];
            if !x.is_finite() {
                return Err(CoreError::NonFinite {
                    time: f64::NAN,
                    what: "accelerations".into(),
                });
            }
            zi_ddot[a] = x;
            self.state.zdd[self.part.indep[a]] = x;
        }
        for r in 0..m {
            let mut v = self.part.s[r];
            for c in 0..self.part.cset.len() {
                v += self.part.rdc[(r, c)] * self.ws.fr[self.part.cset[c]];
            }
            self.state.zdd[self.part.dep[r]] = v;
        }
        // Z'_i = P_i + sum over the path of b z''.
        for i in 0..self.topo.bodies.len() {
            let bk = &self.topo.bodies[i];
            let mut a = match bk.parent {
                Some(p) => self.state.acc[p] - self.state.pacc[p],
                None => Vec6::zeros(),
            };
            for k in bk.q0..bk.q0 + bk.nq {
                a += self.state.bcol[k] * self.state.zdd[k];
            }
            self.state.acc[i] = a + self.state.pacc[i];
        }
        self.state.accelerations_valid = true;
        Ok(())
    }

    /// z'' of all coordinates after [`Model::accelerations`] (rad/s^2 or m/s^2).
    pub fn full_accelerations(&self) -> &[f64] {
        &self.state.zdd
    }
    /// Global acceleration of a point given in body coordinates, m/s^2, after
    /// [`Model::accelerations`].
    pub fn point_acceleration(&self, b: BodyId, local: Vec3) -> Vec3 {
        let p = self.point_position(b, local);
        let z = &self.state.vel[b.0];
        let w = bot(z);
        let v = top(z) + w.cross(&p);
        let a = &self.state.acc[b.0];
        top(a) + bot(a).cross(&p) + w.cross(&v)
    }
    /// Angular acceleration of a body, global, rad/s^2, after [`Model::accelerations`].
    pub fn angular_acceleration(&self, b: BodyId) -> Vec3 {
        bot(&self.state.acc[b.0])
    }
    /// Whether the accelerations are those of the current state and applied forces.
    pub fn accelerations_valid(&self) -> bool {
        self.state.accelerations_valid
    }

    /// Number of force elements.
    pub fn force_element_count(&self) -> usize {
        self.topo.elements.len()
    }
    /// Length of force element `e`: the coordinate value for a joint spring-damper (rad or m),
    /// the distance between the endpoints for a point spring-damper (m).
    pub fn force_element_length(&self, e: usize) -> f64 {
        self.element_kinematics(&self.topo.elements[e]).0
    }
    /// Rate of [`Model::force_element_length`] (rad/s or m/s).
    pub fn force_element_rate(&self, e: usize) -> f64 {
        self.element_kinematics(&self.topo.elements[e]).1
    }
    /// Force of element `e`: the generalized force Q for a joint spring-damper (N m or N),
    /// the tension F for a point spring-damper (N).
    pub fn force_element_force(&self, e: usize) -> f64 {
        let el = self.topo.elements[e];
        let (l, ld, ..) = self.element_kinematics(&el);
        match el {
            ForceElement::Joint {
                k,
                c,
                rest,
                preload,
                ..
            } => -k * (l - rest) - c * ld + preload,
            ForceElement::Point {
                k, c, l0, preload, ..
            } => k * (l - l0) + c * ld - preload,
        }
    }
}
