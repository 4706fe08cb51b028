//! Diagnostics that allocate or walk the whole model: energies, momenta, the brute-force mass
//! matrix, R_z and the accumulated inertia (for tests and validation, not for the inner loop).

use super::dynamics::{ForceElement, MassPattern, assemble_mass_upper};
use super::joint::BodyKin;
use super::spatial::{Inertia6, bot, top};
use super::{BodyId, Model, Vec3, Vec6};
use nalgebra::{DMatrix, Matrix6};

/// Full symmetric M: the upper triangle, then mirrored (diagnostics).
pub(super) fn assemble_mass(
    bodies: &[BodyKin],
    pattern: &MassPattern,
    bcol: &[Vec6],
    ms: &[Inertia6],
    out: &mut DMatrix<f64>,
) {
    assemble_mass_upper(bodies, pattern, bcol, ms, out);
    out.fill_lower_triangle_with_upper_triangle();
}

impl Model {
    /// Kinetic energy `sum 1/2 m v_g^2 + 1/2 w^T J_g w`, J.
    pub fn kinetic_energy(&self) -> f64 {
        let mut t = 0.0;
        for i in 0..self.topo.bodies.len() {
            let (_, g, jg) = self.body_inertia(i);
            let z = &self.state.vel[i];
            let w = bot(z);
            let vg = top(z) + w.cross(&g);
            t += 0.5 * self.topo.bodies[i].mass * vg.norm_squared() + 0.5 * w.dot(&(jg * w));
        }
        t
    }
    /// Potential energy, J: gravity `-sum m gravity . g` plus springs `1/2 k (x - x0)^2 -
    /// preload (x - x0)` (x the element length, x0 its rest/free length). The preload term is
    /// included so that the total energy is conserved with preloaded springs.
    pub fn potential_energy(&self) -> f64 {
        let mut v = 0.0;
        for i in 0..self.topo.bodies.len() {
            let (_, g, _) = self.body_inertia(i);
            v -= self.topo.bodies[i].mass * self.topo.gravity.dot(&g);
        }
        for el in &self.topo.elements {
            let (l, ..) = self.element_kinematics(el);
            let (k, x0, pre) = match *el {
                ForceElement::Joint {
                    k, rest, preload, ..
                } => (k, rest, preload),
                ForceElement::Point { k, l0, preload, .. } => (k, l0, preload),
            };
            v += 0.5 * k * (l - x0) * (l - x0) - pre * (l - x0);
        }
        v
    }
    /// Linear momentum `sum m v_g`, kg m/s.
    pub fn linear_momentum(&self) -> Vec3 {
        let mut p = Vec3::zeros();
        for i in 0..self.topo.bodies.len() {
            let (_, g, _) = self.body_inertia(i);
            let z = &self.state.vel[i];
            p += (top(z) + bot(z).cross(&g)) * self.topo.bodies[i].mass;
        }
        p
    }
    /// Angular momentum about the global point `about`, kg m^2/s.
    pub fn angular_momentum(&self, about: Vec3) -> Vec3 {
        let mut h = Vec3::zeros();
        for i in 0..self.topo.bodies.len() {
            let (_, g, jg) = self.body_inertia(i);
            let z = &self.state.vel[i];
            let w = bot(z);
            let vg = top(z) + w.cross(&g);
            h += (g - about).cross(&vg) * self.topo.bodies[i].mass + jg * w;
        }
        h
    }

    /// M^S per body: the spatial inertias accumulated over the subtrees (allocates).
    fn subtree_inertias(&self) -> Vec<Inertia6> {
        let nb = self.topo.bodies.len();
        let mut ms: Vec<Inertia6> = (0..nb).map(|i| self.body_inertia(i).0).collect();
        for i in (0..nb).rev() {
            if let Some(p) = self.topo.bodies[i].parent {
                let x = ms[i];
                ms[p].add(&x);
            }
        }
        ms
    }

    /// The full mass matrix M (n_coords x n_coords) at the current state (allocates).
    pub fn mass_matrix(&self) -> DMatrix<f64> {
        let ms = self.subtree_inertias();
        let mut out = DMatrix::zeros(self.topo.n, self.topo.n);
        assemble_mass(
            &self.topo.bodies,
            &self.topo.mass_pattern,
            &self.state.bcol,
            &ms,
            &mut out,
        );
        out
    }

    /// The full second velocity transformation R_z (n_coords x n_independent) at the current
    /// state (allocates): z' = R_z z'_i.
    pub fn velocity_transform(&self) -> DMatrix<f64> {
        let ni = self.topo.n - self.part.m;
        let mut r = DMatrix::zeros(self.topo.n, ni);
        for (j, &k) in self.part.indep.iter().enumerate() {
            r[(k, j)] = 1.0;
        }
        for a in 0..self.part.m {
            for c in 0..self.part.cset.len() {
                r[(self.part.dep[a], self.part.cset[c])] = self.part.rdc[(a, c)];
            }
        }
        r
    }

    /// R_z^T M R_z at the current state (allocates).
    pub fn reduced_mass_matrix(&self) -> DMatrix<f64> {
        let r = self.velocity_transform();
        r.transpose() * self.mass_matrix() * r
    }

    /// `R_z^T M R_z` as the dynamics form it, accumulated by the tree with the equivalent
    /// columns of the loop bodies, without M (allocates): to be compared with the
    /// brute-force [`Model::reduced_mass_matrix`].
    pub fn reduced_mass_matrix_by_tree(&self) -> DMatrix<f64> {
        let ms = self.subtree_inertias();
        let prog = &self.part.prog;
        let mut cols = vec![Vec6::zeros(); prog.buffer_len()];
        prog.columns(&self.state.bcol, self.part.rdc.as_slice(), &mut cols);
        let ni = self.topo.n - self.part.m;
        let mut rev = vec![0.0; ni * ni];
        let mut root_b = vec![[0.0; super::linalg::ROOT]; ni];
        prog.accumulate(&ms, &cols, &mut rev, &mut root_b);
        prog.root_into(&root_b, &mut rev, ni);
        // column i, row j <= i of the reversed order: independent positions ni-1-i, ni-1-j
        let mut out = DMatrix::zeros(ni, ni);
        for i in 0..ni {
            for j in 0..=i {
                let v = rev[j + i * ni];
                out[(ni - 1 - i, ni - 1 - j)] = v;
                out[(ni - 1 - j, ni - 1 - i)] = v;
            }
        }
        out
    }

    /// The largest |entry| of [`Model::reduced_mass_matrix`] outside the envelope that the
    /// factorisation reads (allocates): `0.0` exactly when the structural envelope, derived
    /// from the tree and the loops, holds every non-zero.
    pub fn reduced_mass_envelope_excess(&self) -> f64 {
        let mr = self.reduced_mass_matrix();
        let ni = mr.nrows();
        let mut worst = 0.0_f64;
        // column i, row j of the leaves-first order are independent positions ni-1-i, ni-1-j
        for (i, &f) in self.part.env_first.iter().enumerate() {
            for j in 0..f {
                worst = worst.max(mr[(ni - 1 - j, ni - 1 - i)].abs());
            }
        }
        worst
    }

    /// Whether the dynamics form the reduced mass matrix's floating-root block apart (fixed 6x6
    /// products into the arrow factor's coupling rows) rather than by the program's indexed
    /// entries (diagnostic: body 0 floating on the ground, its coordinates independent).
    pub fn reduced_mass_root_split(&self) -> bool {
        self.part.prog.root_split
    }

    /// The first row of each column of the reduced mass matrix's envelope, in the
    /// leaves-first order (the independent coordinates reversed) it is factored in.
    pub fn reduced_mass_envelope(&self) -> &[usize] {
        &self.part.env_first
    }

    /// The 6x6 spatial inertia `M^S_i` accumulated over body `b`'s subtree (global, about the
    /// origin) at the current state (diagnostic).
    pub fn accumulated_inertia(&self, b: BodyId) -> Matrix6<f64> {
        let nb = self.topo.bodies.len();
        let mut acc = Inertia6::zero();
        for i in b.0..nb {
            let mut x = Some(i);
            while let Some(j) = x {
                if j == b.0 {
                    acc.add(&self.body_inertia(i).0);
                    break;
                }
                x = self.topo.bodies[j].parent;
            }
        }
        acc.to_matrix()
    }
}
