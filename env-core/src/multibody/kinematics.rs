//! Forward kinematics (positions, orientations, joint columns `b`), the velocity pass (`Z_i`,
//! `P_i`) and the state update that solves the dependent coordinates.

use super::joint::{Kind, axis_rotation, cardan};
use super::spatial::{bot, six, top};
use super::{Mat3, Model, Vec3, Vec6};
use crate::CoreError;

/// The body lists of the position solve (`Partition::fk_first`, `nr_con`, `nr_rest`).
#[derive(Clone, Copy, Debug)]
pub(super) enum FkList {
    /// All bodies but the rest: run once before the Newton-Raphson iterations.
    First,
    /// The loop bodies some constraint point depends on: run at every iteration.
    Constrained,
    /// The other bodies below a dependent coordinate: run once after convergence.
    Rest,
}

impl super::State {
    /// Global position of the point `local` (body coordinates) of body `b` (`None`: ground).
    #[inline]
    pub(super) fn point_pos(&self, b: Option<usize>, local: &Vec3) -> Vec3 {
        point_at(&self.pos, &self.rot, b, local)
    }

    /// Velocity and acceleration at z'' = 0 of a global point p of body b (`None`: ground).
    #[inline(always)]
    pub(super) fn point_vel_acc0(&self, b: Option<usize>, p: &Vec3) -> (Vec3, Vec3) {
        match b {
            Some(i) => {
                let z = &self.vel[i];
                let w = bot(z);
                let v = top(z) + w.cross(p);
                let pa = &self.pacc[i];
                let a = top(pa) + bot(pa).cross(p) + w.cross(&v);
                (v, a)
            }
            None => (Vec3::zeros(), Vec3::zeros()),
        }
    }
}

/// [`super::State::point_pos`] from the body positions and orientations alone (for callers
/// that write other parts of the state meanwhile).
#[inline]
pub(super) fn point_at(pos: &[Vec3], rot: &[Mat3], b: Option<usize>, local: &Vec3) -> Vec3 {
    match b {
        Some(i) => pos[i] + rot[i] * local,
        None => *local,
    }
}

impl Model {
    /// Positions, orientations and joint columns b of body i from its parent's.
    #[inline]
    pub(super) fn fk_body(&mut self, i: usize) {
        let bk = &self.topo.bodies[i];
        let (rp, ap) = match bk.parent {
            Some(p) => (self.state.pos[p], self.state.rot[p]),
            None => (Vec3::zeros(), Mat3::identity()),
        };
        let rj = rp + ap * bk.placement;
        let q0 = bk.q0;
        match bk.kind {
            Kind::Revolute => {
                let t = self.state.z[q0];
                let (u, a) = if bk.axis_kind < 3 {
                    // rotation about parent axis e_k: column k unchanged, the other two turn
                    let (sn, cs) = t.sin_cos();
                    let k = bk.axis_kind as usize;
                    let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
                    let c0: Vec3 = ap.column(k).into_owned();
                    let c1: Vec3 = ap.column(k1).into_owned();
                    let c2: Vec3 = ap.column(k2).into_owned();
                    let mut a = Mat3::zeros();
                    a.set_column(k, &c0);
                    a.set_column(k1, &(c1 * cs + c2 * sn));
                    a.set_column(k2, &(c2 * cs - c1 * sn));
                    (c0, a)
                } else {
                    (ap * bk.axis, ap * axis_rotation(&bk.axis, t))
                };
                self.state.rot[i] = if bk.pl_identity { a } else { a * bk.rot_pl };
                self.state.pos[i] = rj;
                self.state.bcol[q0] = six(rj.cross(&u), u);
            }
            Kind::Prismatic => {
                let u = ap * bk.axis;
                self.state.rot[i] = if bk.pl_identity { ap } else { ap * bk.rot_pl };
                self.state.pos[i] = rj + u * self.state.z[q0];
                self.state.bcol[q0] = six(u, Vec3::zeros());
            }
            Kind::Spherical => {
                let (r, g) = cardan(self.state.z[q0], self.state.z[q0 + 1], self.state.z[q0 + 2]);
                let a = ap * r;
                self.state.rot[i] = if bk.pl_identity { a } else { a * bk.rot_pl };
                self.state.pos[i] = rj;
                for k in 0..3 {
                    let gk = ap * g[k];
                    self.state.bcol[q0 + k] = six(rj.cross(&gk), gk);
                }
            }
            Kind::Floating => {
                let t = Vec3::new(self.state.z[q0], self.state.z[q0 + 1], self.state.z[q0 + 2]);
                let r_i = rj + ap * t;
                for k in 0..3 {
                    let e: Vec3 = ap.column(k).into_owned();
                    self.state.bcol[q0 + k] = six(e, Vec3::zeros());
                }
                let (r, g) = cardan(
                    self.state.z[q0 + 3],
                    self.state.z[q0 + 4],
                    self.state.z[q0 + 5],
                );
                let a = ap * r;
                self.state.rot[i] = if bk.pl_identity { a } else { a * bk.rot_pl };
                self.state.pos[i] = r_i;
                for k in 0..3 {
                    let gk = ap * g[k];
                    self.state.bcol[q0 + 3 + k] = six(r_i.cross(&gk), gk);
                }
            }
            Kind::Fixed => {
                self.state.rot[i] = if bk.pl_identity { ap } else { ap * bk.rot_pl };
                self.state.pos[i] = rj;
            }
        }
    }

    pub(super) fn fk_all(&mut self) {
        for i in 0..self.topo.bodies.len() {
            self.fk_body(i);
        }
    }

    /// [`Self::fk_body`] over one of the partition's body lists, in tree order.
    pub(super) fn fk_list(&mut self, list: FkList) {
        let n = match list {
            FkList::First => self.part.fk_first.len(),
            FkList::Constrained => self.part.nr_con.len(),
            FkList::Rest => self.part.nr_rest.len(),
        };
        for j in 0..n {
            let i = match list {
                FkList::First => self.part.fk_first[j],
                FkList::Constrained => self.part.nr_con[j],
                FkList::Rest => self.part.nr_rest[j],
            };
            self.fk_body(i);
        }
    }

    /// Z_i and P_i (accumulated d_i = b'_i z'_i) of every body, from z' and the b columns.
    pub(super) fn velocity_pass(&mut self) {
        for i in 0..self.topo.bodies.len() {
            let bk = &self.topo.bodies[i];
            let (zp, pp) = match bk.parent {
                Some(p) => (self.state.vel[p], self.state.pacc[p]),
                None => (Vec6::zeros(), Vec6::zeros()),
            };
            let sp = top(&zp);
            let wp = bot(&zp);
            let r = self.state.pos[i];
            let q0 = bk.q0;
            let mut zi = zp;
            let mut d = Vec6::zeros();
            match bk.kind {
                Kind::Revolute => {
                    let b = self.state.bcol[q0];
                    let qd = self.state.zd[q0];
                    let u = bot(&b);
                    let rdot = sp + wp.cross(&r);
                    let udot = wp.cross(&u);
                    zi += b * qd;
                    d = six(rdot.cross(&u) + r.cross(&udot), udot) * qd;
                }
                Kind::Prismatic => {
                    let b = self.state.bcol[q0];
                    let qd = self.state.zd[q0];
                    zi += b * qd;
                    d = six(wp.cross(&top(&b)) * qd, Vec3::zeros());
                }
                Kind::Spherical | Kind::Floating => {
                    let mut rdot = sp + wp.cross(&r);
                    let mut k0 = q0;
                    if bk.kind == Kind::Floating {
                        let mut dt = Vec3::zeros();
                        for k in 0..3 {
                            let e = top(&self.state.bcol[q0 + k]);
                            let td = self.state.zd[q0 + k];
                            dt += wp.cross(&e) * td;
                            rdot += e * td;
                            zi += self.state.bcol[q0 + k] * td;
                        }
                        d = six(dt, Vec3::zeros());
                        k0 = q0 + 3;
                    }
                    // g'_k = (w_p + sum_{j<k} g_j phi'_j) x g_k: the k-th Cardan axis turns with
                    // the intermediate frame.
                    let mut wacc = wp;
                    for k in k0..k0 + 3 {
                        let b = self.state.bcol[k];
                        let g = bot(&b);
                        let qd = self.state.zd[k];
                        let gdot = wacc.cross(&g);
                        d += six(rdot.cross(&g) + r.cross(&gdot), gdot) * qd;
                        wacc += g * qd;
                        zi += b * qd;
                    }
                }
                Kind::Fixed => {}
            }
            self.state.vel[i] = zi;
            self.state.pacc[i] = pp + d;
        }
    }

    #[inline]
    pub(super) fn point_pos(&self, b: Option<usize>, local: &Vec3) -> Vec3 {
        self.state.point_pos(b, local)
    }

    /// Sets the full state: independent coordinates and rates taken from `z` and `z_dot`, the
    /// dependent entries of `z` used as the Newton-Raphson initial guess (their rates are
    /// recomputed). Same effects as [`Model::update`].
    pub fn set_state(&mut self, z: &[f64], z_dot: &[f64]) -> Result<(), CoreError> {
        if z.len() != self.topo.n || z_dot.len() != self.topo.n {
            return Err(CoreError::invalid(
                "z.len",
                z.len().min(z_dot.len()),
                format!("{} (coordinates)", self.topo.n),
            ));
        }
        if z.iter().chain(z_dot).any(|x| !x.is_finite()) {
            return Err(CoreError::invalid("z", "non-finite", "finite"));
        }
        for &k in &self.part.dep {
            self.state.z[k] = z[k];
        }
        let zi: Vec<f64> = self.part.indep.iter().map(|&k| z[k]).collect();
        let zid: Vec<f64> = self.part.indep.iter().map(|&k| z_dot[k]).collect();
        self.update_inner(&zi, &zid, false)
    }

    /// Sets the independent positions `zi` and velocities `zi_dot` (ordered as
    /// [`Model::independent`]), solves the dependent positions (Newton-Raphson warm-started
    /// from the last solution plus a first-order predictor) and velocities (R_z), runs the
    /// kinematics, and clears the external forces. `Err(ConstraintsNotConverged)` if NR fails
    /// (the previous state is then restored); re-chooses the partition if Phi_zd degenerates
    /// (see [`Model::partition_generation`]). No heap allocation.
    pub fn update(&mut self, zi: &[f64], zi_dot: &[f64]) -> Result<(), CoreError> {
        self.update_inner(zi, zi_dot, true)
    }

    pub(super) fn update_inner(
        &mut self,
        zi: &[f64],
        zi_dot: &[f64],
        predict: bool,
    ) -> Result<(), CoreError> {
        let ni = self.topo.n - self.part.m;
        if zi.len() != ni || zi_dot.len() != ni {
            return Err(CoreError::invalid(
                "zi.len",
                zi.len().min(zi_dot.len()),
                format!("{ni} (independent coordinates)"),
            ));
        }
        if let Some(x) = zi.iter().chain(zi_dot).find(|x| !x.is_finite()) {
            return Err(CoreError::invalid("zi", x, "finite"));
        }
        self.state.accelerations_valid = false;
        self.ws.z_save.copy_from_slice(&self.state.z);
        if predict && self.part.m > 0 {
            // z_d += R_dC (z_C,new - z_C,old): leaves an O(dz^2) residual for NR.
            let dzc = &mut self.ws.tmp_c[..self.part.cset.len()];
            for (x, &j) in dzc.iter_mut().zip(&self.part.cset) {
                *x = zi[j] - self.state.z[self.part.indep[j]];
            }
            self.part.rdc_apply(dzc, &mut self.state.z, true);
        }
        for (j, &k) in self.part.indep.iter().enumerate() {
            self.state.z[k] = zi[j];
            self.state.zd[k] = zi_dot[j];
        }
        if let Err(e) = self.solve_positions(true) {
            // retry from the previous dependent coordinates without the predictor
            for &k in &self.part.dep {
                self.state.z[k] = self.ws.z_save[k];
            }
            if self.solve_positions(false).is_err() {
                self.state.z.copy_from_slice(&self.ws.z_save);
                self.fk_all();
                self.eval_phi();
                return Err(e);
            }
        }
        if self.part.m > 0 {
            self.eval_phiz();
            self.part.lu_valid = false;
            let (mn, mx) = self.factor_phizd();
            if mn == 0.0 {
                self.state.z.copy_from_slice(&self.ws.z_save);
                self.fk_all();
                self.eval_phi();
                return Err(CoreError::Singular(
                    "Phi_zd is singular at the solved configuration".into(),
                ));
            }
            self.part.lu_valid = true;
            self.compute_rdc();
            let zdc = &mut self.ws.tmp_c[..self.part.cset.len()];
            for (x, &j) in zdc.iter_mut().zip(&self.part.cset) {
                *x = self.state.zd[self.part.indep[j]];
            }
            self.part.rdc_apply(zdc, &mut self.state.zd, false);
            if mn < 1e-6 * mx {
                // Degenerating partition: the full z, z' are consistent; choose anew here.
                self.choose_partition(false)?;
                let (mn2, _) = self.factor_phizd();
                self.part.lu_valid = mn2 > 0.0;
                if mn2 == 0.0 {
                    return Err(CoreError::Singular(
                        "Phi_zd singular after re-partition".into(),
                    ));
                }
                self.compute_rdc();
            }
        }
        self.velocity_pass();
        if self.part.m > 0 {
            self.eval_cvec();
            for (a, &r) in self.part.active_rows.iter().enumerate() {
                self.ws.tmp_m[a] = -self.ws.cvec[r];
            }
            self.part.phizd_solve(&mut self.ws.tmp_m);
            self.part.s.copy_from_slice(&self.ws.tmp_m);
        }
        for e in self.state.ext.iter_mut() {
            *e = Vec6::zeros();
        }
        for q in self.state.qext.iter_mut() {
            *q = 0.0;
        }
        Ok(())
    }
}
