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
/// Ancestors' coordinates have smaller indices, so k <= l.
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

    /// Per-body spatial inertia about the origin and its accumulation (M^S) into `ms`.
    pub(super) fn body_inertia(&self, i: usize) -> (Inertia6, Vec3, Mat3) {
        let bk = &self.topo.bodies[i];
        let a = &self.state.rot[i];
        let g = self.state.pos[i] + a * bk.com;
        let m = bk.mass;
        // J_G = A J A^T and J_O = J_G + m (|g|^2 I - g g^T), both symmetric: the 6 entries of
        // the upper triangle, each in the operation order of the dense products.
        let aj = a * bk.inertia;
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
                let (va, _) = self.point_vel_acc0(a, &p_a);
                let (vb, _) = self.point_vel_acc0(b, &p_b);
                let d = p_b - p_a;
                let l = d.norm();
                // Coincident endpoints: no direction, no force (documented).
                let u = if l > 1e-12 { d / l } else { Vec3::zeros() };
                (l, u.dot(&(vb - va)), u, p_a, p_b)
            }
        }
    }

    /// Forms `R_z^T M R_z` in `mr`, in the leaves-first order of [`linalg::arrow_cholesky_factor`]
    /// (the independent coordinates reversed, upper triangle, the envelope `part.env_first`),
    /// and `R_z^T (rhs - M S_c)` in `fr` (independent order), using that the independent rows
    /// of R_z are unit rows and the dependent rows are non-zero only in the coupled columns
    /// `cset`.
    pub(super) fn form_reduced(&mut self) {
        let n = self.topo.n;
        let m = self.part.m;
        let ni = n - m;
        let mf = self.ws.mfull.as_slice();
        let mr = self.ws.mr.as_mut_slice();
        // entry (p, q), p <= q in independent positions, of the reversed matrix's upper triangle
        let at = |p: usize, q: usize| (ni - 1 - q) + (ni - 1 - p) * ni;
        // M_ii inside the envelope (column i of the reversed order is independent position
        // ni - 1 - i), gathered through the indices of `part.env_src`
        let mut src = self.part.env_src.as_slice();
        for (i, &f) in self.part.env_first.iter().enumerate() {
            let (col, rest) = src.split_at(i + 1 - f);
            for (d, &k) in mr[i * ni + f..=i * ni + i].iter_mut().zip(col) {
                *d = mf[k];
            }
            src = rest;
        }
        if m == 0 {
            self.ws.fr.copy_from_slice(&self.ws.rhs);
            return;
        }
        // f = rhs - M S_c (S_c is non-zero on the dependent rows only; M symmetric, so the
        // columns of M serve as its rows)
        self.ws.frhs.copy_from_slice(&self.ws.rhs);
        for r in 0..m {
            let sr = self.part.s[r];
            let col = &mf[self.part.dep[r] * n..(self.part.dep[r] + 1) * n];
            for (f, x) in self.ws.frhs.iter_mut().zip(col) {
                *f -= x * sr;
            }
        }
        for b in 0..ni {
            self.ws.fr[b] = self.ws.frhs[self.part.indep[b]];
        }
        let nc = self.part.cset.len();
        // Z = M[:, dep] R_dC (n x nc), column by column (contiguous axpys)
        let rdc = self.part.rdc.as_slice();
        let ldr = self.part.rdc.nrows();
        let z = self.ws.zwork.as_mut_slice();
        for c in 0..nc {
            let zc = &mut z[c * n..(c + 1) * n];
            zc.fill(0.0);
            for r in 0..m {
                let coef = rdc[r + c * ldr];
                if coef != 0.0 {
                    let col = &mf[self.part.dep[r] * n..(self.part.dep[r] + 1) * n];
                    for (x, y) in zc.iter_mut().zip(col) {
                        *x += y * coef;
                    }
                }
            }
        }
        for c in 0..nc {
            let jc = self.part.cset[c];
            let zc = &z[c * n..(c + 1) * n];
            // upper triangle (p <= q) of Y E_C^T + E_C Y^T, Y = Z[indep, :]:
            // column jc gets Y[p, c] for p <= jc; row jc gets Y[q, c] for q >= jc
            for p in 0..=jc {
                mr[at(p, jc)] += zc[self.part.indep[p]];
            }
            for q in jc..ni {
                mr[at(jc, q)] += zc[self.part.indep[q]];
            }
            // W = R_dC^T M_dd R_dC, upper triangle
            for d in 0..nc {
                let jd = self.part.cset[d];
                if jd < jc {
                    continue;
                }
                let zd = &z[d * n..(d + 1) * n];
                let mut v = 0.0;
                for r in 0..m {
                    v += rdc[r + c * ldr] * zd[self.part.dep[r]];
                }
                mr[at(jc, jd)] += v;
            }
            let mut v = 0.0;
            for r in 0..m {
                v += rdc[r + c * ldr] * self.ws.frhs[self.part.dep[r]];
            }
            self.ws.fr[jc] += v;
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
        // Body inertias and velocity-dependent forces, Q-bar - M-bar P.
        let grav = self.topo.gravity;
        for i in 0..self.topo.bodies.len() {
            if self.topo.bodies[i].inert {
                self.ws.qs[i] = Vec6::zeros();
                self.ws.ms[i] = Inertia6::zero();
                continue;
            }
            let (i6, g, jg) = self.body_inertia(i);
            let z = self.state.vel[i];
            let s = top(&z);
            let w = bot(&z);
            let vg = s + w.cross(&g);
            let mass = i6.m;
            let fg = grav * mass;
            let e = self.state.ext[i];
            let f = fg + top(&e);
            let n_o = g.cross(&fg) + bot(&e);
            let wv = w.cross(&vg);
            let q = six(
                f - wv * mass,
                n_o - g.cross(&wv) * mass - w.cross(&(jg * w)),
            );
            self.ws.qs[i] = q - i6.mul(&self.state.pacc[i]);
            self.ws.ms[i] = i6;
        }
        // Point force elements act on the bodies' Q.
        for ei in 0..self.topo.elements.len() {
            let el = self.topo.elements[ei];
            if let ForceElement::Point {
                a,
                b,
                k,
                c,
                l0,
                preload,
                ..
            } = el
            {
                let (l, ld, u, p_a, p_b) = self.element_kinematics(&el);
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
        assemble_mass_upper(
            &self.topo.bodies,
            &self.topo.mass_pattern,
            &self.state.bcol,
            &self.ws.ms,
            &mut self.ws.mfull,
        );
        // form_reduced reads whole columns of M for the dependent coordinates: mirror those
        for r in 0..self.part.m {
            let d = self.part.dep[r];
            for k in d + 1..n {
                self.ws.mfull[(k, d)] = self.ws.mfull[(d, k)];
            }
        }

        self.form_reduced();
        if !linalg::arrow_cholesky_factor(
            &mut self.ws.mr,
            ni,
            &self.part.env_first,
            &mut self.ws.root_w,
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
