//! [`ModelBuilder`]: bodies, force elements and loop-closure constraints from data, checked,
//! then assembled into a [`Model`] with every workspace preallocated.

use super::constraints::{ConKind, Constraint};
use super::dynamics::{ForceElement, MassPattern};
use super::joint::{BodyKin, Kind};
use super::{
    BodyDef, BodyId, Joint, Mat3, Model, Partition, State, Topology, Vec3, Vec6, Workspace,
};
use crate::CoreError;
use nalgebra::DMatrix;

fn finite3(v: &Vec3) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A constraint as added: kind, optional rod length, bodies and local points.
type PendingConstraint = (
    ConKind,
    Option<f64>,
    Option<usize>,
    Vec3,
    Option<usize>,
    Vec3,
);

/// Builds a [`Model`]: bodies (parents first), force elements, loop-closure constraints.
#[derive(Clone, Debug)]
pub struct ModelBuilder {
    gravity: Vec3,
    names: Vec<String>,
    bodies: Vec<BodyKin>,
    n: usize,
    elements: Vec<ForceElement>,
    constraints: Vec<PendingConstraint>,
    preferred: Vec<usize>,
}

impl ModelBuilder {
    /// An empty model with gravity `gravity` (m/s^2, global axes, e.g. `(0, 0, -9.81)`).
    pub fn new(gravity: Vec3) -> Self {
        ModelBuilder {
            gravity,
            names: Vec::new(),
            bodies: Vec::new(),
            n: 0,
            elements: Vec::new(),
            constraints: Vec::new(),
            preferred: Vec::new(),
        }
    }

    fn check_body(&self, b: Option<BodyId>, field: &str) -> Result<Option<usize>, CoreError> {
        match b {
            None => Ok(None),
            Some(BodyId(i)) if i < self.bodies.len() => Ok(Some(i)),
            Some(BodyId(i)) => Err(CoreError::invalid(
                field,
                i,
                format!("an existing body id (< {})", self.bodies.len()),
            )),
        }
    }

    /// Adds a body and its joint; returns its id. Parents must be added before children.
    pub fn add_body(&mut self, def: BodyDef) -> Result<BodyId, CoreError> {
        let field = |f: &str| format!("body `{}`.{f}", def.name);
        let parent = match def.parent {
            None => None,
            Some(BodyId(p)) if p < self.bodies.len() => Some(p),
            Some(BodyId(p)) => {
                return Err(CoreError::Model(format!(
                    "body `{}`: parent {p} is not an already added body (parents before children; {} bodies so far)",
                    def.name,
                    self.bodies.len()
                )));
            }
        };
        if !(def.mass.is_finite() && def.mass >= 0.0) {
            return Err(CoreError::invalid(
                field("mass"),
                def.mass,
                "finite, >= 0 kg",
            ));
        }
        if !finite3(&def.placement) {
            return Err(CoreError::invalid(
                field("placement"),
                format!("{:?}", def.placement.as_slice()),
                "finite",
            ));
        }
        if !finite3(&def.com) {
            return Err(CoreError::invalid(
                field("com"),
                format!("{:?}", def.com.as_slice()),
                "finite",
            ));
        }
        let rp = *def.placement_rotation.matrix();
        if !rp.iter().all(|x| x.is_finite())
            || (rp.transpose() * rp - Mat3::identity()).abs().max() > 1e-9
            || rp.determinant() <= 0.0
        {
            return Err(CoreError::invalid(
                field("placement_rotation"),
                format!("{:?}", rp.as_slice()),
                "a finite proper rotation",
            ));
        }
        let j = def.inertia;
        if !j.iter().all(|x| x.is_finite()) {
            return Err(CoreError::invalid(
                field("inertia"),
                format!("{:?}", j.as_slice()),
                "finite",
            ));
        }
        let scale = j.abs().max();
        if (j - j.transpose()).abs().max() > 1e-9 * scale.max(1e-300) {
            return Err(CoreError::invalid(
                field("inertia"),
                format!("{:?}", j.as_slice()),
                "symmetric",
            ));
        }
        if scale > 0.0 {
            let eig = nalgebra::SymmetricEigen::new(j).eigenvalues;
            if eig.min() < -1e-12 * scale {
                return Err(CoreError::invalid(
                    field("inertia"),
                    format!("{:?}", j.as_slice()),
                    "positive semi-definite",
                ));
            }
        }
        let (kind, axis) = match def.joint {
            Joint::Revolute { axis } | Joint::Prismatic { axis } => {
                let nrm = axis.norm();
                if !finite3(&axis) || nrm <= 1e-12 {
                    return Err(CoreError::invalid(
                        field("joint.axis"),
                        format!("{:?}", axis.as_slice()),
                        "finite, non-zero",
                    ));
                }
                let k = if matches!(def.joint, Joint::Revolute { .. }) {
                    Kind::Revolute
                } else {
                    Kind::Prismatic
                };
                (k, axis / nrm)
            }
            Joint::Spherical => (Kind::Spherical, Vec3::zeros()),
            Joint::Floating => (Kind::Floating, Vec3::zeros()),
            Joint::Fixed => (Kind::Fixed, Vec3::zeros()),
        };
        let nq = def.joint.n_coords();
        let axis_kind = if kind != Kind::Revolute {
            3
        } else if axis == Vec3::x() {
            0
        } else if axis == Vec3::y() {
            1
        } else if axis == Vec3::z() {
            2
        } else {
            3
        };
        self.bodies.push(BodyKin {
            pl_identity: rp == Mat3::identity(),
            axis_kind,
            inert: def.mass == 0.0 && j == Mat3::zeros(),
            inertia_diagonal: j == Mat3::from_diagonal(&j.diagonal()),
            parent,
            kind,
            axis,
            placement: def.placement,
            rot_pl: rp,
            mass: def.mass,
            com: def.com,
            inertia: (j + j.transpose()) * 0.5,
            q0: self.n,
            nq,
        });
        self.n += nq;
        self.names.push(def.name);
        Ok(BodyId(self.bodies.len() - 1))
    }

    /// Index in z of the `k`-th coordinate of `body`'s joint.
    pub fn coord_index(&self, body: BodyId, k: usize) -> Result<usize, CoreError> {
        let i = self
            .check_body(Some(body), "body")?
            .ok_or_else(|| CoreError::Model("ground has no coordinates".into()))?;
        let b = &self.bodies[i];
        if k >= b.nq {
            return Err(CoreError::invalid(
                "coord",
                k,
                format!("< {} (coordinates of `{}`)", b.nq, self.names[i]),
            ));
        }
        Ok(b.q0 + k)
    }

    /// Number of coordinates so far.
    pub fn n_coords(&self) -> usize {
        self.n
    }

    /// Spring-damper on one coordinate of a body's joint (torsion bar on a revolute joint, leaf
    /// rate on a prismatic): generalized force `Q = -k (q - q_rest) - c q' + preload`
    /// (k in N m/rad or N/m; c in N m s/rad or N s/m; preload in N m or N). Returns the force
    /// element index.
    pub fn add_joint_spring_damper(
        &mut self,
        body: BodyId,
        coord: usize,
        stiffness: f64,
        damping: f64,
        rest: f64,
        preload: f64,
    ) -> Result<usize, CoreError> {
        let z = self.coord_index(body, coord)?;
        crate::error::check_range("stiffness", stiffness, 0.0, f64::MAX)?;
        crate::error::check_range("damping", damping, 0.0, f64::MAX)?;
        crate::error::check_range("rest", rest, f64::MIN, f64::MAX)?;
        crate::error::check_range("preload", preload, f64::MIN, f64::MAX)?;
        self.elements.push(ForceElement::Joint {
            coord: z,
            k: stiffness,
            c: damping,
            rest,
            preload,
        });
        Ok(self.elements.len() - 1)
    }

    /// Point-to-point spring-damper between a point of body `a` (None = ground) and a point of
    /// body `b` (local coordinates, m; global for the ground): tension-positive force along the
    /// line `F = k (L - free_length) + c L' - preload` (k in N/m, c in N s/m, preload in N,
    /// compressive-positive as for a strut). Returns the force element index.
    pub fn add_point_spring_damper(
        &mut self,
        a: Option<BodyId>,
        point_a: Vec3,
        b: Option<BodyId>,
        point_b: Vec3,
        stiffness: f64,
        damping: f64,
        free_length: f64,
        preload: f64,
    ) -> Result<usize, CoreError> {
        let ia = self.check_body(a, "a")?;
        let ib = self.check_body(b, "b")?;
        if ia == ib {
            return Err(CoreError::Model(
                "point spring-damper joins a body to itself".into(),
            ));
        }
        if !finite3(&point_a) || !finite3(&point_b) {
            return Err(CoreError::invalid("point", "non-finite", "finite"));
        }
        crate::error::check_range("stiffness", stiffness, 0.0, f64::MAX)?;
        crate::error::check_range("damping", damping, 0.0, f64::MAX)?;
        crate::error::check_range("free_length", free_length, 0.0, f64::MAX)?;
        crate::error::check_range("preload", preload, f64::MIN, f64::MAX)?;
        self.elements.push(ForceElement::Point {
            a: ia,
            pa: point_a,
            b: ib,
            pb: point_b,
            k: stiffness,
            c: damping,
            l0: free_length,
            preload,
        });
        Ok(self.elements.len() - 1)
    }

    fn add_constraint(
        &mut self,
        kind: ConKind,
        length: Option<f64>,
        a: Option<BodyId>,
        point_a: Vec3,
        b: Option<BodyId>,
        point_b: Vec3,
    ) -> Result<usize, CoreError> {
        let ia = self.check_body(a, "a")?;
        let ib = self.check_body(b, "b")?;
        if ia == ib {
            return Err(CoreError::Model(
                "constraint joins a body (or the ground) to itself".into(),
            ));
        }
        if !finite3(&point_a) || !finite3(&point_b) {
            return Err(CoreError::invalid("point", "non-finite", "finite"));
        }
        self.constraints
            .push((kind, length, ia, point_a, ib, point_b));
        Ok(self.constraints.len() - 1)
    }

    /// Removed rod: `|p_B - p_A|^2 - L^2 = 0` (1 equation). `length` (m) `None` = measured at
    /// the reference configuration (z = the initial guess of [`ModelBuilder::build`]).
    /// Returns the constraint index.
    pub fn add_distance_constraint(
        &mut self,
        a: Option<BodyId>,
        point_a: Vec3,
        b: Option<BodyId>,
        point_b: Vec3,
        length: Option<f64>,
    ) -> Result<usize, CoreError> {
        if let Some(l) = length {
            crate::error::check_range("length", l, 1e-9, f64::MAX)?;
        }
        self.add_constraint(ConKind::Distance(0.0), length, a, point_a, b, point_b)
    }

    /// Cut spherical joint: `p_B - p_A = 0` (3 equations; for a planar mechanism the
    /// out-of-plane one is structurally redundant and is dropped at build). Returns the
    /// constraint index.
    pub fn add_point_constraint(
        &mut self,
        a: Option<BodyId>,
        point_a: Vec3,
        b: Option<BodyId>,
        point_b: Vec3,
    ) -> Result<usize, CoreError> {
        self.add_constraint(ConKind::Point, None, a, point_a, b, point_b)
    }

    /// Asks that coordinate `k` of `body` stay independent if the constraints allow it (e.g.
    /// the lower-arm angle of a suspension).
    pub fn prefer_independent(&mut self, body: BodyId, k: usize) -> Result<(), CoreError> {
        let z = self.coord_index(body, k)?;
        if !self.preferred.contains(&z) {
            self.preferred.push(z);
        }
        Ok(())
    }

    /// Assembles: measures unset rod lengths at `z0`, chooses the coordinate partition by LU
    /// with full pivoting on `Phi_z` at `z0` (independent = the rest), solves the dependent
    /// coordinates of `z0` (an initial guess for them) with zero velocities, and preallocates
    /// every workspace.
    pub fn build(self, z0: &[f64]) -> Result<Model, CoreError> {
        if !finite3(&self.gravity) {
            return Err(CoreError::invalid(
                "gravity",
                format!("{:?}", self.gravity.as_slice()),
                "finite",
            ));
        }
        let n = self.n;
        if z0.len() != n {
            return Err(CoreError::invalid(
                "z0.len",
                z0.len(),
                format!("{n} (coordinates)"),
            ));
        }
        if let Some(x) = z0.iter().find(|x| !x.is_finite()) {
            return Err(CoreError::invalid("z0", x, "finite"));
        }
        let nb = self.bodies.len();
        let mut coord_body = vec![0; n];
        for (i, b) in self.bodies.iter().enumerate() {
            for k in 0..b.nq {
                coord_body[b.q0 + k] = i;
            }
        }
        // Constraint rows and structural columns.
        let path = |mut x: Option<usize>| {
            let mut v = Vec::new();
            while let Some(i) = x {
                v.push(i);
                x = self.bodies[i].parent;
            }
            v
        };
        let mut constraints = Vec::new();
        let mut rows = 0;
        for &(kind, _, a, pa, b, pb) in &self.constraints {
            let path_a = path(a);
            let path_b = path(b);
            let mut cols = Vec::new();
            for (p, other, sign) in [(&path_b, &path_a, 1.0), (&path_a, &path_b, -1.0)] {
                for &i in p {
                    if other.contains(&i) {
                        break; // common ancestor reached: above it both points move together
                    }
                    let bk = &self.bodies[i];
                    for k in 0..bk.nq {
                        cols.push((bk.q0 + k, sign));
                    }
                }
            }
            constraints.push(Constraint {
                kind,
                a,
                pa,
                b,
                pb,
                row: rows,
                cols,
            });
            rows += if kind == ConKind::Point { 3 } else { 1 };
        }
        let m_all = rows;
        let mass_pattern = MassPattern::new(&self.bodies, n);
        let preferred = {
            let mut p = vec![false; n];
            for &z in &self.preferred {
                p[z] = true;
            }
            p
        };
        let mut model = Model {
            topo: Topology {
                mass_pattern,
                gravity: self.gravity,
                names: self.names,
                bodies: self.bodies,
                n,
                coord_body,
                elements: self.elements,
                constraints,
                m_all,
                in_loop: vec![false; n],
            },
            state: State::new(z0, nb, m_all),
            part: Partition::new(n, nb, m_all, preferred),
            ws: Workspace::new(n, nb, m_all),
            tol: 1e-12,
            max_iter: 25,
        };
        for c in &model.topo.constraints {
            for &(k, _) in &c.cols {
                model.topo.in_loop[k] = true;
            }
        }
        model.fk_all();
        // Measure unset rod lengths at z0, then store L^2.
        for (ci, &(_, len, ..)) in self.constraints.iter().enumerate() {
            if let ConKind::Distance(_) = model.topo.constraints[ci].kind {
                let l2 = match len {
                    Some(l) => l * l,
                    None => {
                        let c = &model.topo.constraints[ci];
                        let d = model.point_pos(c.b, &c.pb) - model.point_pos(c.a, &c.pa);
                        let l2 = d.norm_squared();
                        if l2.is_nan() || l2 <= 1e-18 {
                            return Err(CoreError::Model(format!(
                                "distance constraint {ci}: zero length at the reference configuration"
                            )));
                        }
                        l2
                    }
                };
                model.topo.constraints[ci].kind = ConKind::Distance(l2);
            }
        }
        let (bodies, in_loop) = (&model.topo.bodies, &model.topo.in_loop);
        model.part.prog.reserve(bodies, in_loop);
        // the b columns and one mixed column per reserved slot: re-partitions never allocate
        model.ws.ecol = vec![Vec6::zeros(); n + model.part.prog.mixed.capacity()];
        // Partition at z0 over all rows; rank-deficient rows are structurally redundant.
        model.eval_phi();
        model.eval_phiz();
        model.choose_partition(true)?;
        let m = model.part.m;
        let ni = n - m;
        model.part.lu = DMatrix::zeros(m, m);
        model.part.piv = vec![0; m];
        model.ws.tmp_m = vec![0.0; m];
        model.part.s = vec![0.0; m];
        model.part.rdc = DMatrix::zeros(m, ni);
        model.ws.mr = DMatrix::zeros(ni, ni);
        model.ws.root_w = vec![[0.0; super::linalg::ROOT]; ni];
        model.ws.fr = vec![0.0; ni];

        model.solve_positions(false)?;
        // Redundant rows must be satisfied too, else the model is inconsistent.
        let worst = model.constraint_residual();
        if worst > 1e-9 {
            return Err(CoreError::Model(format!(
                "redundant constraint equations are not satisfied at the solved configuration (residual {worst:e})"
            )));
        }
        let zi: Vec<f64> = model.part.indep.iter().map(|&k| model.state.z[k]).collect();
        let zero = vec![0.0; ni];
        model.update(&zi, &zero)?;
        Ok(model)
    }
}
