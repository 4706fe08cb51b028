//! A general semi-recursive multibody engine (García de Jalón, Callejo and Hidalgo).
//!
//! Bodies form a tree described by data ([`BodyDef`]); each body is joined to its parent by a
//! [`Joint`] with relative coordinates `z`. Velocities use the first velocity transformation
//! `Z = T R_d z'`, where `Z_i = [s'_i; w_i]` is the velocity of the body point momentarily at the
//! global origin and its angular velocity; inertia and forces are accumulated from the leaves by
//! a backward pass. Closed loops are cut at chosen joints ([`ModelBuilder::add_point_constraint`])
//! or rods ([`ModelBuilder::add_distance_constraint`]); the loop-closure constraints
//! `Phi(z) = 0` and the second velocity transformation `z' = R_z z'_i` reduce the equations to
//! the independent coordinates only:
//!
//! `(R_z^T M R_z) z''_i = R_z^T (rhs - M S_c)`.
//!
//! Only `z_i`, `z'_i` are integrated by the caller; the dependent coordinates are recovered at
//! every [`Model::update`] by Newton-Raphson (warm-started with a first-order predictor), their
//! rates by `R_z`, so the constraints do not drift. The equations are in
//! `/work/shared/SEMIRECURSIVE.md` (all vectors global, `a~` the skew matrix of `a`).
//!
//! [`Model::update`] and [`Model::accelerations`] do no heap allocation: every workspace is sized
//! in [`ModelBuilder::build`].
//!
//! Conventions: SI units; joint coordinates in rad (rotations) or m (translations). Cardan
//! angles `phi = (a, b, c)` of a spherical or floating joint give the relative rotation
//! `R = Rx(a) Ry(b) Rz(c)` about the parent's axes: the child orientation is
//! `A_child = A_parent R(phi) R_placement`; `R` is singular at `b = ±90°`.
//!
//! Notes:
//! - Constraint Jacobians leave out the coordinates of the bodies common to both endpoint
//!   paths (they move both points rigidly): exact for a rod, O(residual) for a cut ball joint,
//!   and it keeps each loop local (a suspension loop does not touch the chassis coordinates).
//! - For a planar mechanism a cut ball joint has a structurally redundant equation; rows
//!   without a pivot at build are dropped (and must stay satisfied, which is checked).
//! - If the partition is re-chosen inside [`Model::update`], [`Model::partition_generation`]
//!   changes and the integrator must restart from the full state.
//! - Query methods taking a [`BodyId`] or coordinate index panic on ids not of this model
//!   (like slice indexing); everything built from user data returns [`CoreError`].

mod linalg;

use crate::CoreError;
use nalgebra::{DMatrix, Matrix3, Matrix6, Rotation3, Vector3, Vector6};

/// A 3-vector (m, m/s, N, ... as documented where used).
pub type Vec3 = Vector3<f64>;
/// A 3x3 matrix.
pub type Mat3 = Matrix3<f64>;
/// A rotation matrix.
pub type Rot3 = Rotation3<f64>;
/// A 6-vector `[translational; rotational]` (a body velocity `[s'; w]`, a joint column `b`).
pub type Vec6 = Vector6<f64>;

/// Identifies a body of a model: its position in the order of [`ModelBuilder::add_body`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BodyId(pub usize);

/// The parent of a body joined to the ground (the inertial frame).
pub const GROUND: Option<BodyId> = None;

/// The joint between a body and its parent, and so its relative coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Joint {
    /// Rotation about a fixed axis (1 coordinate, rad). `axis`: direction in the parent frame
    /// (normalised by the engine), through the joint origin.
    Revolute {
        /// Axis direction in the parent frame (any non-zero length).
        axis: Vec3,
    },
    /// Translation along a fixed axis (1 coordinate, m). `axis`: direction in the parent frame.
    Prismatic {
        /// Axis direction in the parent frame (any non-zero length).
        axis: Vec3,
    },
    /// Ball joint: 3 Cardan angles x-y-z about the parent's axes (rad), relative rotation
    /// `R = Rx Ry Rz`, relative angular velocity `w_rel = G(phi) phi'`.
    Spherical,
    /// Six coordinates: 3 translations along the parent's axes (m), then 3 Cardan angles x-y-z
    /// (rad) about the parent's axes, centred at the child frame origin.
    Floating,
    /// Rigid attachment, no coordinates.
    Fixed,
}

impl Joint {
    /// Number of coordinates of the joint.
    pub fn n_coords(&self) -> usize {
        match self {
            Joint::Revolute { .. } | Joint::Prismatic { .. } => 1,
            Joint::Spherical => 3,
            Joint::Floating => 6,
            Joint::Fixed => 0,
        }
    }
}

/// The data of one body and of the joint to its parent.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyDef {
    /// Name for diagnostics.
    pub name: String,
    /// Parent body (`None` = ground). Parents must be added before their children.
    pub parent: Option<BodyId>,
    /// Joint to the parent.
    pub joint: Joint,
    /// Joint origin in the parent body frame (the child frame origin at z = 0), m.
    pub placement: Vec3,
    /// Child frame orientation relative to the parent at z = 0 (usually identity).
    pub placement_rotation: Rot3,
    /// Mass, kg, >= 0 (0 allowed for massless intermediate bodies).
    pub mass: f64,
    /// Centre of gravity in the body frame, m.
    pub com: Vec3,
    /// Inertia tensor about the CG in body axes, kg m^2 (symmetric positive semi-definite).
    pub inertia: Mat3,
}

impl BodyDef {
    /// A massless body at the parent's frame origin with identity placement rotation; set the
    /// other fields with struct-update syntax.
    pub fn new(name: impl Into<String>, parent: Option<BodyId>, joint: Joint) -> Self {
        BodyDef {
            name: name.into(),
            parent,
            joint,
            placement: Vec3::zeros(),
            placement_rotation: Rot3::identity(),
            mass: 0.0,
            com: Vec3::zeros(),
            inertia: Mat3::zeros(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Revolute,
    Prismatic,
    Spherical,
    Floating,
    Fixed,
}

/// Static data of a body used by the kinematics (Copy so the hot loops can read it while
/// writing the state arrays).
#[derive(Clone, Copy, Debug)]
struct BodyKin {
    parent: Option<usize>,
    kind: Kind,
    axis: Vec3,
    placement: Vec3,
    rot_pl: Mat3,
    mass: f64,
    com: Vec3,
    inertia: Mat3,
    q0: usize,
    nq: usize,
    /// placement_rotation is the identity (skip a 3x3 product).
    pl_identity: bool,
    /// Revolute axis along a parent axis: 0 = x, 1 = y, 2 = z (cheaper rotation), 3 = general.
    axis_kind: u8,
    /// No mass and no inertia: contributes nothing to M and Q.
    inert: bool,
}

#[derive(Clone, Copy, Debug)]
enum ForceElement {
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

#[derive(Clone, Copy, Debug, PartialEq)]
enum ConKind {
    /// |p_B - p_A|^2 - L^2 with the stored L^2.
    Distance(f64),
    Point,
}

#[derive(Clone, Debug)]
struct Constraint {
    kind: ConKind,
    a: Option<usize>,
    pa: Vec3,
    b: Option<usize>,
    pb: Vec3,
    /// First row in Phi.
    row: usize,
    /// Coordinates on the paths from the common ancestor (exclusive) to B (+1) and to A (-1).
    /// Common-ancestor coordinates move both points rigidly and are left out: exactly for a
    /// rod, to O(residual) for a cut spherical joint.
    cols: Vec<(usize, f64)>,
}

/// The spatial inertia `[m I, -h~; h~, J]` about the global origin (h = m g the first moment,
/// J the inertia about the origin): the structure of every M-bar and of their sums, stored in
/// 13 numbers instead of 36.
#[derive(Clone, Copy, Debug)]
struct Inertia6 {
    m: f64,
    h: Vec3,
    j: Mat3,
}

impl Inertia6 {
    fn zero() -> Self {
        Inertia6 {
            m: 0.0,
            h: Vec3::zeros(),
            j: Mat3::zeros(),
        }
    }
    fn mul(&self, v: &Vec6) -> Vec6 {
        let s = top(v);
        let w = bot(v);
        six(s * self.m - self.h.cross(&w), self.h.cross(&s) + self.j * w)
    }
    fn add(&mut self, o: &Inertia6) {
        self.m += o.m;
        self.h += o.h;
        self.j += o.j;
    }
    fn to_matrix(self) -> Matrix6<f64> {
        let mut out = Matrix6::zeros();
        let hx = skew(&self.h);
        out.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Mat3::identity() * self.m));
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-hx));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&hx);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.j);
        out
    }
}

#[inline]
fn top(v: &Vec6) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}
#[inline]
fn bot(v: &Vec6) -> Vec3 {
    Vec3::new(v[3], v[4], v[5])
}
#[inline]
fn six(a: Vec3, b: Vec3) -> Vec6 {
    Vec6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}
fn skew(a: &Vec3) -> Mat3 {
    Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Rotation by `t` about the unit axis `n`: `c I + s n~ + (1 - c) n n^T`.
#[inline]
fn axis_rotation(n: &Vec3, t: f64) -> Mat3 {
    let (s, c) = t.sin_cos();
    let k = 1.0 - c;
    Mat3::new(
        c + k * n.x * n.x,
        k * n.x * n.y - s * n.z,
        k * n.x * n.z + s * n.y,
        k * n.y * n.x + s * n.z,
        c + k * n.y * n.y,
        k * n.y * n.z - s * n.x,
        k * n.z * n.x - s * n.y,
        k * n.z * n.y + s * n.x,
        c + k * n.z * n.z,
    )
}

/// Cardan x-y-z: `R = Rx(a) Ry(b) Rz(c)` and the columns of `G` (w_rel = G phi', parent axes):
/// `g1 = e_x`, `g2 = Rx(a) e_y`, `g3 = Rx(a) Ry(b) e_z`.
#[inline]
fn cardan(a: f64, b: f64, c: f64) -> (Mat3, [Vec3; 3]) {
    let (sa, ca) = a.sin_cos();
    let (sb, cb) = b.sin_cos();
    let (sc, cc) = c.sin_cos();
    let r = Mat3::new(
        cb * cc,
        -cb * sc,
        sb,
        sa * sb * cc + ca * sc,
        -sa * sb * sc + ca * cc,
        -sa * cb,
        -ca * sb * cc + sa * sc,
        ca * sb * sc + sa * cc,
        ca * cb,
    );
    let g = [
        Vec3::new(1.0, 0.0, 0.0),
        Vec3::new(0.0, ca, sa),
        Vec3::new(sb, -sa * cb, ca * cb),
    ];
    (r, g)
}

/// For every coordinate l, the coordinates k <= l with a structural M_kl (l's own body's up to
/// l, then each ancestor's), flattened: `rows[start[l]..start[l + 1]]`. Built once so the
/// assembly is one flat loop per column instead of a walk up the tree.
#[derive(Clone, Debug, Default)]
struct MassPattern {
    start: Vec<usize>,
    rows: Vec<usize>,
}

impl MassPattern {
    fn new(bodies: &[BodyKin], n: usize) -> Self {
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

/// 6-vector dot product written out on fixed-size arrays (constant indices, no loop).
#[inline(always)]
fn dot6(a: &Vec6, b: &Vec6) -> f64 {
    let a: &[f64; 6] = a.as_ref();
    let b: &[f64; 6] = b.as_ref();
    (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) + (a[3] * b[3] + a[4] * b[4] + a[5] * b[5])
}

/// Fills the upper triangle of M (pattern entries only) from M^S and the b columns:
/// M_kl = b_k^T M^S_l b_l for k on the path to l (k's body an ancestor of l's, or l's own).
/// Ancestors' coordinates have smaller indices, so k <= l.
fn assemble_mass_upper(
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

/// Full symmetric M: the upper triangle, then mirrored (diagnostics).
fn assemble_mass(
    bodies: &[BodyKin],
    pattern: &MassPattern,
    bcol: &[Vec6],
    ms: &[Inertia6],
    out: &mut DMatrix<f64>,
) {
    assemble_mass_upper(bodies, pattern, bcol, ms, out);
    out.fill_lower_triangle_with_upper_triangle();
}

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
        let mut model = Model {
            mass_pattern,
            gravity: self.gravity,
            names: self.names,
            bodies: self.bodies,
            n,
            coord_body,
            elements: self.elements,
            constraints,
            m_all,
            m: 0,
            preferred: {
                let mut p = vec![false; n];
                for &z in &self.preferred {
                    p[z] = true;
                }
                p
            },
            tol: 1e-12,
            max_iter: 25,
            z: z0.to_vec(),
            zd: vec![0.0; n],
            zdd: vec![0.0; n],
            z_save: vec![0.0; n],
            rot: vec![Mat3::identity(); nb],
            pos: vec![Vec3::zeros(); nb],
            vel: vec![Vec6::zeros(); nb],
            pacc: vec![Vec6::zeros(); nb],
            acc: vec![Vec6::zeros(); nb],
            bcol: vec![Vec6::zeros(); n],
            ext: vec![Vec6::zeros(); nb],
            qext: vec![0.0; n],
            ms: vec![Inertia6::zero(); nb],
            qs: vec![Vec6::zeros(); nb],
            phi: vec![0.0; m_all],
            phiz: DMatrix::zeros(m_all, n),
            cvec: vec![0.0; m_all],
            dep: Vec::with_capacity(n),
            indep: Vec::with_capacity(n),
            active_rows: Vec::with_capacity(m_all),
            indep_pos: vec![usize::MAX; n],
            cset: Vec::with_capacity(n),
            nr_bodies: Vec::with_capacity(nb),
            in_loop: vec![false; n],
            body_flag: vec![false; nb],
            part_work: DMatrix::zeros(m_all, n),
            row_used: vec![false; m_all],
            col_used: vec![false; n],
            lu: DMatrix::zeros(0, 0),
            piv: Vec::new(),
            tmp_m: Vec::new(),
            s: Vec::new(),
            rdc: DMatrix::zeros(0, 0),
            mfull: DMatrix::zeros(n, n),
            rhs: vec![0.0; n],
            frhs: vec![0.0; n],
            mr: DMatrix::zeros(0, 0),
            fr: Vec::new(),
            zwork: DMatrix::zeros(0, 0),
            generation: 0,
            accelerations_valid: false,
            lu_valid: false,
        };
        for c in &model.constraints {
            for &(k, _) in &c.cols {
                model.in_loop[k] = true;
            }
        }
        model.fk_all();
        // Measure unset rod lengths at z0, then store L^2.
        for (ci, &(_, len, ..)) in self.constraints.iter().enumerate() {
            if let ConKind::Distance(_) = model.constraints[ci].kind {
                let l2 = match len {
                    Some(l) => l * l,
                    None => {
                        let c = &model.constraints[ci];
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
                model.constraints[ci].kind = ConKind::Distance(l2);
            }
        }
        // Partition at z0 over all rows; rank-deficient rows are structurally redundant.
        model.eval_phi();
        model.eval_phiz();
        model.choose_partition(true)?;
        let m = model.m;
        let ni = n - m;
        model.lu = DMatrix::zeros(m, m);
        model.piv = vec![0; m];
        model.tmp_m = vec![0.0; m];
        model.s = vec![0.0; m];
        model.rdc = DMatrix::zeros(m, ni);
        model.mr = DMatrix::zeros(ni, ni);
        model.fr = vec![0.0; ni];
        model.zwork = DMatrix::zeros(n, ni);
        model.solve_positions(false)?;
        // Redundant rows must be satisfied too, else the model is inconsistent.
        let worst = model.constraint_residual();
        if worst > 1e-9 {
            return Err(CoreError::Model(format!(
                "redundant constraint equations are not satisfied at the solved configuration (residual {worst:e})"
            )));
        }
        let zi: Vec<f64> = model.indep.iter().map(|&k| model.z[k]).collect();
        let zero = vec![0.0; ni];
        model.update(&zi, &zero)?;
        Ok(model)
    }
}

/// An assembled multibody model and its current state. See the module documentation.
#[derive(Clone, Debug)]
pub struct Model {
    gravity: Vec3,
    names: Vec<String>,
    bodies: Vec<BodyKin>,
    n: usize,
    coord_body: Vec<usize>,
    mass_pattern: MassPattern,
    elements: Vec<ForceElement>,
    constraints: Vec<Constraint>,
    /// All constraint equations.
    m_all: usize,
    /// Active (independent) constraint equations = dependent coordinates.
    m: usize,
    preferred: Vec<bool>,
    tol: f64,
    max_iter: usize,
    // state
    z: Vec<f64>,
    zd: Vec<f64>,
    zdd: Vec<f64>,
    z_save: Vec<f64>,
    rot: Vec<Mat3>,
    pos: Vec<Vec3>,
    /// Z_i = [s'_i; w_i].
    vel: Vec<Vec6>,
    /// P_i: accumulated d_j = b'_j z'_j along the path (Z'_i at z'' = 0).
    pacc: Vec<Vec6>,
    /// Z'_i after accelerations().
    acc: Vec<Vec6>,
    /// b_k per coordinate.
    bcol: Vec<Vec6>,
    /// External [f; n_O] per body.
    ext: Vec<Vec6>,
    qext: Vec<f64>,
    ms: Vec<Inertia6>,
    qs: Vec<Vec6>,
    phi: Vec<f64>,
    phiz: DMatrix<f64>,
    /// Phi'_z z'.
    cvec: Vec<f64>,
    // partition
    dep: Vec<usize>,
    indep: Vec<usize>,
    active_rows: Vec<usize>,
    indep_pos: Vec<usize>,
    /// Positions in `indep` of the independent coordinates some constraint depends on.
    cset: Vec<usize>,
    /// Bodies whose position depends on a dependent coordinate (re-run in NR iterations).
    nr_bodies: Vec<usize>,
    in_loop: Vec<bool>,
    body_flag: Vec<bool>,
    part_work: DMatrix<f64>,
    row_used: Vec<bool>,
    col_used: Vec<bool>,
    lu: DMatrix<f64>,
    piv: Vec<usize>,
    tmp_m: Vec<f64>,
    /// Dependent part of S_c.
    s: Vec<f64>,
    /// Dependent rows of R_z restricted to the columns `cset` (m x |cset|).
    rdc: DMatrix<f64>,
    mfull: DMatrix<f64>,
    rhs: Vec<f64>,
    frhs: Vec<f64>,
    mr: DMatrix<f64>,
    fr: Vec<f64>,
    /// M[:, dep] R_dC (n x |cset|).
    zwork: DMatrix<f64>,
    generation: u64,
    accelerations_valid: bool,
    /// `lu` holds the factors of Phi_zd at the last converged configuration (chord NR).
    lu_valid: bool,
}

impl Model {
    // ------------------------------------------------------------------ kinematics

    /// Positions, orientations and joint columns b of body i from its parent's.
    #[inline]
    fn fk_body(&mut self, i: usize) {
        let bk = self.bodies[i];
        let (rp, ap) = match bk.parent {
            Some(p) => (self.pos[p], self.rot[p]),
            None => (Vec3::zeros(), Mat3::identity()),
        };
        let rj = rp + ap * bk.placement;
        let q0 = bk.q0;
        match bk.kind {
            Kind::Revolute => {
                let t = self.z[q0];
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
                self.rot[i] = if bk.pl_identity { a } else { a * bk.rot_pl };
                self.pos[i] = rj;
                self.bcol[q0] = six(rj.cross(&u), u);
            }
            Kind::Prismatic => {
                let u = ap * bk.axis;
                self.rot[i] = if bk.pl_identity { ap } else { ap * bk.rot_pl };
                self.pos[i] = rj + u * self.z[q0];
                self.bcol[q0] = six(u, Vec3::zeros());
            }
            Kind::Spherical => {
                let (r, g) = cardan(self.z[q0], self.z[q0 + 1], self.z[q0 + 2]);
                let a = ap * r;
                self.rot[i] = if bk.pl_identity { a } else { a * bk.rot_pl };
                self.pos[i] = rj;
                for k in 0..3 {
                    let gk = ap * g[k];
                    self.bcol[q0 + k] = six(rj.cross(&gk), gk);
                }
            }
            Kind::Floating => {
                let t = Vec3::new(self.z[q0], self.z[q0 + 1], self.z[q0 + 2]);
                let r_i = rj + ap * t;
                for k in 0..3 {
                    let e: Vec3 = ap.column(k).into_owned();
                    self.bcol[q0 + k] = six(e, Vec3::zeros());
                }
                let (r, g) = cardan(self.z[q0 + 3], self.z[q0 + 4], self.z[q0 + 5]);
                let a = ap * r;
                self.rot[i] = if bk.pl_identity { a } else { a * bk.rot_pl };
                self.pos[i] = r_i;
                for k in 0..3 {
                    let gk = ap * g[k];
                    self.bcol[q0 + 3 + k] = six(r_i.cross(&gk), gk);
                }
            }
            Kind::Fixed => {
                self.rot[i] = if bk.pl_identity { ap } else { ap * bk.rot_pl };
                self.pos[i] = rj;
            }
        }
    }

    fn fk_all(&mut self) {
        for i in 0..self.bodies.len() {
            self.fk_body(i);
        }
    }

    fn fk_nr(&mut self) {
        for j in 0..self.nr_bodies.len() {
            let i = self.nr_bodies[j];
            self.fk_body(i);
        }
    }

    /// Z_i and P_i (accumulated d_i = b'_i z'_i) of every body, from z' and the b columns.
    fn velocity_pass(&mut self) {
        for i in 0..self.bodies.len() {
            let bk = self.bodies[i];
            let (zp, pp) = match bk.parent {
                Some(p) => (self.vel[p], self.pacc[p]),
                None => (Vec6::zeros(), Vec6::zeros()),
            };
            let sp = top(&zp);
            let wp = bot(&zp);
            let r = self.pos[i];
            let q0 = bk.q0;
            let mut zi = zp;
            let mut d = Vec6::zeros();
            match bk.kind {
                Kind::Revolute => {
                    let b = self.bcol[q0];
                    let qd = self.zd[q0];
                    let u = bot(&b);
                    let rdot = sp + wp.cross(&r);
                    let udot = wp.cross(&u);
                    zi += b * qd;
                    d = six(rdot.cross(&u) + r.cross(&udot), udot) * qd;
                }
                Kind::Prismatic => {
                    let b = self.bcol[q0];
                    let qd = self.zd[q0];
                    zi += b * qd;
                    d = six(wp.cross(&top(&b)) * qd, Vec3::zeros());
                }
                Kind::Spherical | Kind::Floating => {
                    let mut rdot = sp + wp.cross(&r);
                    let mut k0 = q0;
                    if bk.kind == Kind::Floating {
                        let mut dt = Vec3::zeros();
                        for k in 0..3 {
                            let e = top(&self.bcol[q0 + k]);
                            let td = self.zd[q0 + k];
                            dt += wp.cross(&e) * td;
                            rdot += e * td;
                            zi += self.bcol[q0 + k] * td;
                        }
                        d = six(dt, Vec3::zeros());
                        k0 = q0 + 3;
                    }
                    // g'_k = (w_p + sum_{j<k} g_j phi'_j) x g_k: the k-th Cardan axis turns with
                    // the intermediate frame.
                    let mut wacc = wp;
                    for k in k0..k0 + 3 {
                        let b = self.bcol[k];
                        let g = bot(&b);
                        let qd = self.zd[k];
                        let gdot = wacc.cross(&g);
                        d += six(rdot.cross(&g) + r.cross(&gdot), gdot) * qd;
                        wacc += g * qd;
                        zi += b * qd;
                    }
                }
                Kind::Fixed => {}
            }
            self.vel[i] = zi;
            self.pacc[i] = pp + d;
        }
    }

    #[inline]
    fn point_pos(&self, b: Option<usize>, local: &Vec3) -> Vec3 {
        match b {
            Some(i) => self.pos[i] + self.rot[i] * local,
            None => *local,
        }
    }

    /// Velocity and acceleration at z'' = 0 of a global point p of body b.
    #[inline]
    fn point_vel_acc0(&self, b: Option<usize>, p: &Vec3) -> (Vec3, Vec3) {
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

    // ------------------------------------------------------------------ constraints

    fn eval_phi(&mut self) {
        for ci in 0..self.constraints.len() {
            let c = &self.constraints[ci];
            let d = self.point_pos(c.b, &c.pb) - self.point_pos(c.a, &c.pa);
            let row = c.row;
            match c.kind {
                ConKind::Distance(l2) => self.phi[row] = d.norm_squared() - l2,
                ConKind::Point => {
                    self.phi[row] = d.x;
                    self.phi[row + 1] = d.y;
                    self.phi[row + 2] = d.z;
                }
            }
        }
    }

    /// Analytic Phi_z on the structural entries (velocity of each point per unit coordinate
    /// rate: b^s + b^w x p).
    fn eval_phiz(&mut self) {
        for ci in 0..self.constraints.len() {
            let c = &self.constraints[ci];
            let p_a = self.point_pos(c.a, &c.pa);
            let p_b = self.point_pos(c.b, &c.pb);
            let d = p_b - p_a;
            let row = c.row;
            for &(k, sign) in &c.cols {
                let b = &self.bcol[k];
                let p = if sign > 0.0 { &p_b } else { &p_a };
                let v = (top(b) + bot(b).cross(p)) * sign;
                match c.kind {
                    ConKind::Distance(_) => self.phiz[(row, k)] = 2.0 * d.dot(&v),
                    ConKind::Point => {
                        self.phiz[(row, k)] = v.x;
                        self.phiz[(row + 1, k)] = v.y;
                        self.phiz[(row + 2, k)] = v.z;
                    }
                }
            }
        }
    }

    /// Phi'_z z' analytically from the point velocities and accelerations at z'' = 0.
    fn eval_cvec(&mut self) {
        for ci in 0..self.constraints.len() {
            let c = &self.constraints[ci];
            let p_a = self.point_pos(c.a, &c.pa);
            let p_b = self.point_pos(c.b, &c.pb);
            let (va, aa) = self.point_vel_acc0(c.a, &p_a);
            let (vb, ab) = self.point_vel_acc0(c.b, &p_b);
            let row = c.row;
            match c.kind {
                ConKind::Distance(_) => {
                    let dv = vb - va;
                    self.cvec[row] = 2.0 * dv.norm_squared() + 2.0 * (p_b - p_a).dot(&(ab - aa));
                }
                ConKind::Point => {
                    let da = ab - aa;
                    self.cvec[row] = da.x;
                    self.cvec[row + 1] = da.y;
                    self.cvec[row + 2] = da.z;
                }
            }
        }
    }

    /// Chooses dependent coordinates by Gaussian elimination with full pivoting on Phi_z
    /// (the current `phiz`). At build (`initial`), all rows are candidates and rows without a
    /// pivot are redundant; later, the active rows must keep full rank. Allocation-free after
    /// build (the index vectors have capacity n).
    fn choose_partition(&mut self, initial: bool) -> Result<(), CoreError> {
        let n = self.n;
        let m_all = self.m_all;
        self.part_work.copy_from(&self.phiz);
        for r in 0..m_all {
            self.row_used[r] = false;
        }
        for k in 0..n {
            self.col_used[k] = false;
        }
        // Rows that may pivot.
        let mut scale = 0.0_f64;
        for r in 0..m_all {
            for k in 0..n {
                scale = scale.max(self.part_work[(r, k)].abs());
            }
        }
        if !initial {
            // only the active rows take part
            for r in 0..m_all {
                self.row_used[r] = true;
            }
            for j in 0..self.active_rows.len() {
                self.row_used[self.active_rows[j]] = false;
            }
        }
        let tol = 1e-9 * scale.max(1e-300);
        let target = if initial {
            m_all
        } else {
            self.active_rows.len()
        };
        self.dep.clear();
        self.active_rows.clear();
        for _ in 0..target {
            // best pivot, first among non-preferred columns
            let mut best = (0.0_f64, usize::MAX, usize::MAX);
            let mut best_pref = (0.0_f64, usize::MAX, usize::MAX);
            for r in 0..m_all {
                if self.row_used[r] {
                    continue;
                }
                for k in 0..n {
                    if self.col_used[k] {
                        continue;
                    }
                    let v = self.part_work[(r, k)].abs();
                    if self.preferred[k] {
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
            self.row_used[r] = true;
            self.col_used[k] = true;
            self.dep.push(k);
            self.active_rows.push(r);
            let pv = self.part_work[(r, k)];
            for r2 in 0..m_all {
                if self.row_used[r2] {
                    continue;
                }
                let f = self.part_work[(r2, k)] / pv;
                if f != 0.0 {
                    for k2 in 0..n {
                        let x = self.part_work[(r, k2)];
                        self.part_work[(r2, k2)] -= f * x;
                    }
                }
            }
        }
        if !initial && self.dep.len() < target {
            return Err(CoreError::Singular(
                "the constraint Jacobian lost rank: no valid coordinate partition".into(),
            ));
        }
        self.dep.sort_unstable();
        self.active_rows.sort_unstable();
        self.m = self.dep.len();
        self.indep.clear();
        for k in 0..n {
            self.indep_pos[k] = usize::MAX;
            if !self.col_used[k] {
                self.indep_pos[k] = self.indep.len();
                self.indep.push(k);
            }
        }
        self.cset.clear();
        for (j, &k) in self.indep.iter().enumerate() {
            if self.in_loop[k] {
                self.cset.push(j);
            }
        }
        self.nr_bodies.clear();
        for i in 0..self.bodies.len() {
            let bk = &self.bodies[i];
            let mut f = bk.parent.is_some_and(|p| self.body_flag[p]);
            for k in bk.q0..bk.q0 + bk.nq {
                if self.col_used[k] {
                    f = true;
                }
            }
            self.body_flag[i] = f;
            if f {
                self.nr_bodies.push(i);
            }
        }
        self.generation += 1;
        self.lu_valid = false;
        Ok(())
    }

    fn max_active_residual(&self) -> f64 {
        let mut r = 0.0_f64;
        for &row in &self.active_rows {
            let v = self.phi[row].abs();
            if !v.is_finite() {
                return f64::INFINITY;
            }
            r = r.max(v);
        }
        r
    }

    /// Copies Phi_zd (active rows x dependent columns) into `lu` and factors it.
    fn factor_phizd(&mut self) -> (f64, f64) {
        let m = self.m;
        for (a, &r) in self.active_rows.iter().enumerate() {
            for (b, &k) in self.dep.iter().enumerate() {
                self.lu[(a, b)] = self.phiz[(r, k)];
            }
        }
        linalg::lu_factor(&mut self.lu, m, &mut self.piv)
    }

    /// Newton-Raphson on the dependent coordinates after a full forward kinematics. With
    /// `chord`, the steps first reuse the LU of Phi_zd from the previous converged
    /// configuration (its error is O(step), so it contracts by about that factor per
    /// iteration); a fresh Jacobian is taken as soon as the residual stops falling fast.
    fn solve_positions(&mut self, chord: bool) -> Result<usize, CoreError> {
        self.fk_all();
        if self.m_all == 0 {
            return Ok(0);
        }
        let mut use_chord = chord && self.lu_valid;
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
                self.lu_valid = false;
                self.eval_phiz();
                let (mn, _) = self.factor_phizd();
                if mn == 0.0 {
                    break;
                }
            }
            prev = res;
            for (a, &r) in self.active_rows.iter().enumerate() {
                self.tmp_m[a] = self.phi[r];
            }
            linalg::lu_solve(&self.lu, self.m, &self.piv, &mut self.tmp_m);
            for (a, &k) in self.dep.iter().enumerate() {
                self.z[k] -= self.tmp_m[a];
            }
            self.fk_nr();
        }
        Err(CoreError::ConstraintsNotConverged {
            residual: res,
            iterations: self.max_iter,
        })
    }

    /// R_z (dependent rows, coupled columns) = -Phi_zd^-1 Phi_zC with the current LU.
    fn compute_rdc(&mut self) {
        let m = self.m;
        for c in 0..self.cset.len() {
            let k = self.indep[self.cset[c]];
            for (a, &r) in self.active_rows.iter().enumerate() {
                self.tmp_m[a] = -self.phiz[(r, k)];
            }
            linalg::lu_solve(&self.lu, m, &self.piv, &mut self.tmp_m);
            for a in 0..m {
                self.rdc[(a, c)] = self.tmp_m[a];
            }
        }
    }

    // ------------------------------------------------------------------ public API

    /// Number of coordinates `z`.
    pub fn n_coords(&self) -> usize {
        self.n
    }
    /// Number of independent coordinates (degrees of freedom).
    pub fn n_independent(&self) -> usize {
        self.n - self.m
    }
    /// Number of dependent coordinates (= active constraint equations).
    pub fn n_dependent(&self) -> usize {
        self.m
    }
    /// Number of constraint equations, including structurally redundant ones.
    pub fn n_constraint_equations(&self) -> usize {
        self.m_all
    }
    /// Indices into z of the independent coordinates (ascending).
    pub fn independent(&self) -> &[usize] {
        &self.indep
    }
    /// Indices into z of the dependent coordinates (ascending).
    pub fn dependent(&self) -> &[usize] {
        &self.dep
    }
    /// Incremented whenever the coordinate partition is (re)chosen. If it changes during
    /// [`Model::update`], the independent set changed: the integrator must restart from
    /// [`Model::coordinates`] / [`Model::velocities`] restricted to [`Model::independent`].
    pub fn partition_generation(&self) -> u64 {
        self.generation
    }
    /// Index in z of the `k`-th coordinate of `body`'s joint. Panics if out of range.
    pub fn coord_index(&self, body: BodyId, k: usize) -> usize {
        let b = &self.bodies[body.0];
        assert!(
            k < b.nq,
            "coordinate {k} of a joint with {} coordinates",
            b.nq
        );
        b.q0 + k
    }
    /// Number of bodies.
    pub fn body_count(&self) -> usize {
        self.bodies.len()
    }
    /// Name of a body.
    pub fn body_name(&self, b: BodyId) -> &str {
        &self.names[b.0]
    }
    /// Finds a body by name.
    pub fn body_by_name(&self, name: &str) -> Option<BodyId> {
        self.names.iter().position(|x| x == name).map(BodyId)
    }
    /// The body a coordinate belongs to.
    pub fn coord_body(&self, z_index: usize) -> BodyId {
        BodyId(self.coord_body[z_index])
    }
    /// Gravity, m/s^2.
    pub fn gravity(&self) -> Vec3 {
        self.gravity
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
        if let Some(&k) = coords.iter().find(|&&k| k >= self.n) {
            return Err(CoreError::invalid(
                "coords",
                k,
                format!("< {} (coordinates)", self.n),
            ));
        }
        for p in self.preferred.iter_mut() {
            *p = false;
        }
        for &k in coords {
            self.preferred[k] = true;
        }
        if self.m_all > 0 {
            self.eval_phiz();
            self.choose_partition(false)?;
        }
        let zi: Vec<f64> = self.indep.iter().map(|&k| self.z[k]).collect();
        let zid: Vec<f64> = self.indep.iter().map(|&k| self.zd[k]).collect();
        self.update_inner(&zi, &zid, false)
    }

    /// Sets the full state: independent coordinates and rates taken from `z` and `z_dot`, the
    /// dependent entries of `z` used as the Newton-Raphson initial guess (their rates are
    /// recomputed). Same effects as [`Model::update`].
    pub fn set_state(&mut self, z: &[f64], z_dot: &[f64]) -> Result<(), CoreError> {
        if z.len() != self.n || z_dot.len() != self.n {
            return Err(CoreError::invalid(
                "z.len",
                z.len().min(z_dot.len()),
                format!("{} (coordinates)", self.n),
            ));
        }
        if z.iter().chain(z_dot).any(|x| !x.is_finite()) {
            return Err(CoreError::invalid("z", "non-finite", "finite"));
        }
        for &k in &self.dep {
            self.z[k] = z[k];
        }
        let zi: Vec<f64> = self.indep.iter().map(|&k| z[k]).collect();
        let zid: Vec<f64> = self.indep.iter().map(|&k| z_dot[k]).collect();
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

    fn update_inner(&mut self, zi: &[f64], zi_dot: &[f64], predict: bool) -> Result<(), CoreError> {
        let ni = self.n - self.m;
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
        self.accelerations_valid = false;
        self.z_save.copy_from_slice(&self.z);
        if predict && self.m > 0 {
            // z_d += R_dC (z_C,new - z_C,old): leaves an O(dz^2) residual for NR.
            for a in 0..self.m {
                let mut dz = 0.0;
                for c in 0..self.cset.len() {
                    let j = self.cset[c];
                    dz += self.rdc[(a, c)] * (zi[j] - self.z[self.indep[j]]);
                }
                self.z[self.dep[a]] += dz;
            }
        }
        for (j, &k) in self.indep.iter().enumerate() {
            self.z[k] = zi[j];
            self.zd[k] = zi_dot[j];
        }
        if let Err(e) = self.solve_positions(true) {
            // retry from the previous dependent coordinates without the predictor
            for &k in &self.dep {
                self.z[k] = self.z_save[k];
            }
            if self.solve_positions(false).is_err() {
                self.z.copy_from_slice(&self.z_save);
                self.fk_all();
                self.eval_phi();
                return Err(e);
            }
        }
        if self.m > 0 {
            self.eval_phiz();
            self.lu_valid = false;
            let (mn, mx) = self.factor_phizd();
            if mn == 0.0 {
                self.z.copy_from_slice(&self.z_save);
                self.fk_all();
                self.eval_phi();
                return Err(CoreError::Singular(
                    "Phi_zd is singular at the solved configuration".into(),
                ));
            }
            self.lu_valid = true;
            self.compute_rdc();
            for a in 0..self.m {
                let mut v = 0.0;
                for c in 0..self.cset.len() {
                    v += self.rdc[(a, c)] * self.zd[self.indep[self.cset[c]]];
                }
                self.zd[self.dep[a]] = v;
            }
            if mn < 1e-6 * mx {
                // Degenerating partition: the full z, z' are consistent; choose anew here.
                self.choose_partition(false)?;
                let (mn2, _) = self.factor_phizd();
                self.lu_valid = mn2 > 0.0;
                if mn2 == 0.0 {
                    return Err(CoreError::Singular(
                        "Phi_zd singular after re-partition".into(),
                    ));
                }
                self.compute_rdc();
            }
        }
        self.velocity_pass();
        if self.m > 0 {
            self.eval_cvec();
            for (a, &r) in self.active_rows.iter().enumerate() {
                self.tmp_m[a] = -self.cvec[r];
            }
            linalg::lu_solve(&self.lu, self.m, &self.piv, &mut self.tmp_m);
            self.s.copy_from_slice(&self.tmp_m);
        }
        for e in self.ext.iter_mut() {
            *e = Vec6::zeros();
        }
        for q in self.qext.iter_mut() {
            *q = 0.0;
        }
        Ok(())
    }

    /// Full coordinates z (rad or m).
    pub fn coordinates(&self) -> &[f64] {
        &self.z
    }
    /// Full velocities z' (rad/s or m/s).
    pub fn velocities(&self) -> &[f64] {
        &self.zd
    }
    /// Max |Phi| over all constraint equations after [`Model::update`] (m for cut joints,
    /// m^2 for rods).
    pub fn constraint_residual(&self) -> f64 {
        self.phi.iter().fold(0.0_f64, |a, &b| a.max(b.abs()))
    }
    /// Global position of the body frame origin, m.
    pub fn body_position(&self, b: BodyId) -> Vec3 {
        self.pos[b.0]
    }
    /// Global orientation of the body frame.
    pub fn body_rotation(&self, b: BodyId) -> Rot3 {
        Rot3::from_matrix_unchecked(self.rot[b.0])
    }
    /// Global position of a point given in body coordinates, m.
    pub fn point_position(&self, b: BodyId, local: Vec3) -> Vec3 {
        self.pos[b.0] + self.rot[b.0] * local
    }
    /// Global velocity of a point given in body coordinates, m/s.
    pub fn point_velocity(&self, b: BodyId, local: Vec3) -> Vec3 {
        let p = self.point_position(b, local);
        let z = &self.vel[b.0];
        top(z) + bot(z).cross(&p)
    }
    /// Angular velocity of a body, global axes, rad/s.
    pub fn angular_velocity(&self, b: BodyId) -> Vec3 {
        bot(&self.vel[b.0])
    }
    /// `Z_i = [s'_i; w_i]`: velocity of the body point at the global origin (m/s) and angular
    /// velocity (rad/s).
    pub fn body_twist(&self, b: BodyId) -> Vec6 {
        self.vel[b.0]
    }
    /// Joint column `b_k` of coordinate `z_index` (global): the body twist per unit rate.
    pub fn joint_column(&self, z_index: usize) -> Vec6 {
        self.bcol[z_index]
    }
    /// `d_i = b'_i z'_i` of a body's joint (diagnostic; global, m/s^2 and rad/s^2).
    pub fn joint_velocity_product(&self, b: BodyId) -> Vec6 {
        let i = b.0;
        match self.bodies[i].parent {
            Some(p) => self.pacc[i] - self.pacc[p],
            None => self.pacc[i],
        }
    }
    /// Applies a force (global, N) at a global point (m) of body `b`, until the next update.
    pub fn apply_force(&mut self, b: BodyId, point: Vec3, force: Vec3) {
        self.ext[b.0] += six(force, point.cross(&force));
        self.accelerations_valid = false;
    }
    /// Applies a torque (global, N m) to body `b`, until the next update.
    pub fn apply_torque(&mut self, b: BodyId, torque: Vec3) {
        self.ext[b.0] += six(Vec3::zeros(), torque);
        self.accelerations_valid = false;
    }
    /// Applies a generalized force on coordinate `z_index` (N m on a rotation, N on a
    /// translation; e.g. a drive torque on a wheel spin joint), until the next update.
    pub fn apply_joint_force(&mut self, z_index: usize, q: f64) {
        self.qext[z_index] += q;
        self.accelerations_valid = false;
    }

    // ------------------------------------------------------------------ dynamics

    /// Per-body spatial inertia about the origin and its accumulation (M^S) into `ms`.
    fn body_inertia(&self, i: usize) -> (Inertia6, Vec3, Mat3) {
        let bk = &self.bodies[i];
        let a = &self.rot[i];
        let g = self.pos[i] + a * bk.com;
        let jg = a * bk.inertia * a.transpose();
        let m = bk.mass;
        let jo = jg + (Mat3::identity() * g.norm_squared() - g * g.transpose()) * m;
        (Inertia6 { m, h: g * m, j: jo }, g, jg)
    }

    fn element_kinematics(&self, e: &ForceElement) -> (f64, f64, Vec3, Vec3, Vec3) {
        match *e {
            ForceElement::Joint { coord, .. } => (
                self.z[coord],
                self.zd[coord],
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

    /// Forms the upper triangle of `R_z^T M R_z` in `mr` and `R_z^T (rhs - M S_c)` in `fr`,
    /// using that the independent rows of R_z are unit rows and the dependent rows are non-zero
    /// only in the coupled columns `cset`.
    fn form_reduced(&mut self) {
        let n = self.n;
        let m = self.m;
        let ni = n - m;
        let mf = self.mfull.as_slice();
        let mr = self.mr.as_mut_slice();
        if m == 0 {
            for b in 0..n {
                mr[b * ni..b * ni + b + 1].copy_from_slice(&mf[b * n..b * n + b + 1]);
            }
            self.fr.copy_from_slice(&self.rhs);
            return;
        }
        // f = rhs - M S_c (S_c is non-zero on the dependent rows only; M symmetric, so the
        // columns of M serve as its rows)
        self.frhs.copy_from_slice(&self.rhs);
        for r in 0..m {
            let sr = self.s[r];
            let col = &mf[self.dep[r] * n..(self.dep[r] + 1) * n];
            for (f, x) in self.frhs.iter_mut().zip(col) {
                *f -= x * sr;
            }
        }
        // M_ii, upper triangle
        for b in 0..ni {
            let col = &mf[self.indep[b] * n..(self.indep[b] + 1) * n];
            let dst = &mut mr[b * ni..b * ni + b + 1];
            for (d, &k) in dst.iter_mut().zip(&self.indep[..b + 1]) {
                *d = col[k];
            }
            self.fr[b] = self.frhs[self.indep[b]];
        }
        let nc = self.cset.len();
        // Z = M[:, dep] R_dC (n x nc), column by column (contiguous axpys)
        let rdc = self.rdc.as_slice();
        let ldr = self.rdc.nrows();
        let z = self.zwork.as_mut_slice();
        for c in 0..nc {
            let zc = &mut z[c * n..(c + 1) * n];
            zc.fill(0.0);
            for r in 0..m {
                let coef = rdc[r + c * ldr];
                if coef != 0.0 {
                    let col = &mf[self.dep[r] * n..(self.dep[r] + 1) * n];
                    for (x, y) in zc.iter_mut().zip(col) {
                        *x += y * coef;
                    }
                }
            }
        }
        for c in 0..nc {
            let jc = self.cset[c];
            let zc = &z[c * n..(c + 1) * n];
            // upper triangle (p <= q) of Y E_C^T + E_C Y^T, Y = Z[indep, :]:
            // column jc gets Y[p, c] for p <= jc; row jc gets Y[q, c] for q >= jc
            for p in 0..=jc {
                mr[p + jc * ni] += zc[self.indep[p]];
            }
            for q in jc..ni {
                mr[jc + q * ni] += zc[self.indep[q]];
            }
            // W = R_dC^T M_dd R_dC, upper triangle
            for d in 0..nc {
                let jd = self.cset[d];
                if jd < jc {
                    continue;
                }
                let zd = &z[d * n..(d + 1) * n];
                let mut v = 0.0;
                for r in 0..m {
                    v += rdc[r + c * ldr] * zd[self.dep[r]];
                }
                mr[jc + jd * ni] += v;
            }
            let mut v = 0.0;
            for r in 0..m {
                v += rdc[r + c * ldr] * self.frhs[self.dep[r]];
            }
            self.fr[jc] += v;
        }
    }

    /// Gravity + force elements + applied forces; backward pass; reduced equations; Cholesky.
    /// Writes `z''_i` (ordered as [`Model::independent`]). No heap allocation.
    pub fn accelerations(&mut self, zi_ddot: &mut [f64]) -> Result<(), CoreError> {
        let n = self.n;
        let m = self.m;
        let ni = n - m;
        if zi_ddot.len() != ni {
            return Err(CoreError::invalid(
                "zi_ddot.len",
                zi_ddot.len(),
                format!("{ni} (independent coordinates)"),
            ));
        }
        // Body inertias and velocity-dependent forces, Q-bar - M-bar P.
        let grav = self.gravity;
        for i in 0..self.bodies.len() {
            if self.bodies[i].inert {
                self.qs[i] = Vec6::zeros();
                self.ms[i] = Inertia6::zero();
                continue;
            }
            let (i6, g, jg) = self.body_inertia(i);
            let z = self.vel[i];
            let s = top(&z);
            let w = bot(&z);
            let vg = s + w.cross(&g);
            let mass = i6.m;
            let fg = grav * mass;
            let e = self.ext[i];
            let f = fg + top(&e);
            let n_o = g.cross(&fg) + bot(&e);
            let wv = w.cross(&vg);
            let q = six(
                f - wv * mass,
                n_o - g.cross(&wv) * mass - w.cross(&(jg * w)),
            );
            self.qs[i] = q - i6.mul(&self.pacc[i]);
            self.ms[i] = i6;
        }
        // Point force elements act on the bodies' Q.
        for ei in 0..self.elements.len() {
            let el = self.elements[ei];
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
                    self.qs[ib] += six(fb, p_b.cross(&fb));
                }
                if let Some(ia) = a {
                    self.qs[ia] -= six(fb, p_a.cross(&fb));
                }
            }
        }
        // Backward pass: children after parents, so reverse order accumulates leaves first.
        for i in (0..self.bodies.len()).rev() {
            if let Some(p) = self.bodies[i].parent {
                let msi = self.ms[i];
                self.ms[p].add(&msi);
                let qsi = self.qs[i];
                self.qs[p] += qsi;
            }
        }
        for k in 0..n {
            self.rhs[k] = self.bcol[k].dot(&self.qs[self.coord_body[k]]) + self.qext[k];
        }
        for ei in 0..self.elements.len() {
            if let ForceElement::Joint {
                coord,
                k,
                c,
                rest,
                preload,
            } = self.elements[ei]
            {
                self.rhs[coord] += -k * (self.z[coord] - rest) - c * self.zd[coord] + preload;
            }
        }
        assemble_mass_upper(
            &self.bodies,
            &self.mass_pattern,
            &self.bcol,
            &self.ms,
            &mut self.mfull,
        );
        // form_reduced reads whole columns of M for the dependent coordinates: mirror those
        for r in 0..self.m {
            let d = self.dep[r];
            for k in d + 1..n {
                self.mfull[(k, d)] = self.mfull[(d, k)];
            }
        }

        self.form_reduced();
        if !linalg::cholesky_factor(&mut self.mr, ni) {
            return Err(CoreError::Singular(
                "reduced mass matrix is not positive definite (a massless leaf body?)".into(),
            ));
        }
        linalg::cholesky_solve(&self.mr, ni, &mut self.fr);
        for a in 0..ni {
            let x = self.fr[a];
            if !x.is_finite() {
                return Err(CoreError::NonFinite {
                    time: f64::NAN,
                    what: "accelerations".into(),
                });
            }
            zi_ddot[a] = x;
            self.zdd[self.indep[a]] = x;
        }
        for r in 0..m {
            let mut v = self.s[r];
            for c in 0..self.cset.len() {
                v += self.rdc[(r, c)] * self.fr[self.cset[c]];
            }
            self.zdd[self.dep[r]] = v;
        }
        // Z'_i = P_i + sum over the path of b z''.
        for i in 0..self.bodies.len() {
            let bk = self.bodies[i];
            let mut a = match bk.parent {
                Some(p) => self.acc[p] - self.pacc[p],
                None => Vec6::zeros(),
            };
            for k in bk.q0..bk.q0 + bk.nq {
                a += self.bcol[k] * self.zdd[k];
            }
            self.acc[i] = a + self.pacc[i];
        }
        self.accelerations_valid = true;
        Ok(())
    }

    /// z'' of all coordinates after [`Model::accelerations`] (rad/s^2 or m/s^2).
    pub fn full_accelerations(&self) -> &[f64] {
        &self.zdd
    }
    /// Global acceleration of a point given in body coordinates, m/s^2, after
    /// [`Model::accelerations`].
    pub fn point_acceleration(&self, b: BodyId, local: Vec3) -> Vec3 {
        let p = self.point_position(b, local);
        let z = &self.vel[b.0];
        let w = bot(z);
        let v = top(z) + w.cross(&p);
        let a = &self.acc[b.0];
        top(a) + bot(a).cross(&p) + w.cross(&v)
    }
    /// Angular acceleration of a body, global, rad/s^2, after [`Model::accelerations`].
    pub fn angular_acceleration(&self, b: BodyId) -> Vec3 {
        bot(&self.acc[b.0])
    }
    /// Whether the accelerations are those of the current state and applied forces.
    pub fn accelerations_valid(&self) -> bool {
        self.accelerations_valid
    }

    /// Number of force elements.
    pub fn force_element_count(&self) -> usize {
        self.elements.len()
    }
    /// Length of force element `e`: the coordinate value for a joint spring-damper (rad or m),
    /// the distance between the endpoints for a point spring-damper (m).
    pub fn force_element_length(&self, e: usize) -> f64 {
        self.element_kinematics(&self.elements[e]).0
    }
    /// Rate of [`Model::force_element_length`] (rad/s or m/s).
    pub fn force_element_rate(&self, e: usize) -> f64 {
        self.element_kinematics(&self.elements[e]).1
    }
    /// Force of element `e`: the generalized force Q for a joint spring-damper (N m or N),
    /// the tension F for a point spring-damper (N).
    pub fn force_element_force(&self, e: usize) -> f64 {
        let el = self.elements[e];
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

    /// Kinetic energy `sum 1/2 m v_g^2 + 1/2 w^T J_g w`, J.
    pub fn kinetic_energy(&self) -> f64 {
        let mut t = 0.0;
        for i in 0..self.bodies.len() {
            let (_, g, jg) = self.body_inertia(i);
            let z = &self.vel[i];
            let w = bot(z);
            let vg = top(z) + w.cross(&g);
            t += 0.5 * self.bodies[i].mass * vg.norm_squared() + 0.5 * w.dot(&(jg * w));
        }
        t
    }
    /// Potential energy, J: gravity `-sum m gravity . g` plus springs `1/2 k (x - x0)^2 -
    /// preload (x - x0)` (x the element length, x0 its rest/free length). The preload term is
    /// included so that the total energy is conserved with preloaded springs.
    pub fn potential_energy(&self) -> f64 {
        let mut v = 0.0;
        for i in 0..self.bodies.len() {
            let (_, g, _) = self.body_inertia(i);
            v -= self.bodies[i].mass * self.gravity.dot(&g);
        }
        for el in &self.elements {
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
        for i in 0..self.bodies.len() {
            let (_, g, _) = self.body_inertia(i);
            let z = &self.vel[i];
            p += (top(z) + bot(z).cross(&g)) * self.bodies[i].mass;
        }
        p
    }
    /// Angular momentum about the global point `about`, kg m^2/s.
    pub fn angular_momentum(&self, about: Vec3) -> Vec3 {
        let mut h = Vec3::zeros();
        for i in 0..self.bodies.len() {
            let (_, g, jg) = self.body_inertia(i);
            let z = &self.vel[i];
            let w = bot(z);
            let vg = top(z) + w.cross(&g);
            h += (g - about).cross(&vg) * self.bodies[i].mass + jg * w;
        }
        h
    }

    /// The full mass matrix M (n_coords x n_coords) at the current state (allocates).
    pub fn mass_matrix(&self) -> DMatrix<f64> {
        let nb = self.bodies.len();
        let mut ms: Vec<Inertia6> = (0..nb).map(|i| self.body_inertia(i).0).collect();
        for i in (0..nb).rev() {
            if let Some(p) = self.bodies[i].parent {
                let x = ms[i];
                ms[p].add(&x);
            }
        }
        let mut out = DMatrix::zeros(self.n, self.n);
        assemble_mass(&self.bodies, &self.mass_pattern, &self.bcol, &ms, &mut out);
        out
    }

    /// The full second velocity transformation R_z (n_coords x n_independent) at the current
    /// state (allocates): z' = R_z z'_i.
    pub fn velocity_transform(&self) -> DMatrix<f64> {
        let ni = self.n - self.m;
        let mut r = DMatrix::zeros(self.n, ni);
        for (j, &k) in self.indep.iter().enumerate() {
            r[(k, j)] = 1.0;
        }
        for a in 0..self.m {
            for c in 0..self.cset.len() {
                r[(self.dep[a], self.cset[c])] = self.rdc[(a, c)];
            }
        }
        r
    }

    /// R_z^T M R_z at the current state (allocates).
    pub fn reduced_mass_matrix(&self) -> DMatrix<f64> {
        let r = self.velocity_transform();
        r.transpose() * self.mass_matrix() * r
    }

    /// The 6x6 spatial inertia `M^S_i` accumulated over body `b`'s subtree (global, about the
    /// origin) at the current state (diagnostic).
    pub fn accumulated_inertia(&self, b: BodyId) -> Matrix6<f64> {
        let nb = self.bodies.len();
        let mut acc = Inertia6::zero();
        for i in b.0..nb {
            let mut x = Some(i);
            while let Some(j) = x {
                if j == b.0 {
                    acc.add(&self.body_inertia(i).0);
                    break;
                }
                x = self.bodies[j].parent;
            }
        }
        acc.to_matrix()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed-form Cardan matrix equals the product Rx Ry Rz of nalgebra rotations.
    #[test]
    fn cardan_matrix_matches_rotation_product() {
        let (a, b, c) = (0.3, -1.1, 2.2);
        let (r, g) = cardan(a, b, c);
        let rx = Rot3::from_axis_angle(&Vec3::x_axis(), a);
        let ry = Rot3::from_axis_angle(&Vec3::y_axis(), b);
        let rz = Rot3::from_axis_angle(&Vec3::z_axis(), c);
        let p = (rx * ry * rz).into_inner();
        assert!((r - p).abs().max() < 1e-15);
        assert!((g[1] - rx * Vec3::y()).norm() < 1e-15);
        assert!((g[2] - (rx * ry) * Vec3::z()).norm() < 1e-15);
    }

    /// Rodrigues' formula equals nalgebra's axis-angle rotation.
    #[test]
    fn axis_rotation_matches_nalgebra() {
        let n = Vec3::new(1.0, -2.0, 0.5).normalize();
        let r = axis_rotation(&n, 0.7);
        let p = Rot3::from_axis_angle(&nalgebra::Unit::new_normalize(n), 0.7).into_inner();
        assert!((r - p).abs().max() < 1e-15);
    }

    /// The compact spatial inertia times a vector equals the explicit 6x6 product.
    #[test]
    fn inertia6_mul_matches_matrix() {
        let i6 = Inertia6 {
            m: 2.0,
            h: Vec3::new(0.1, -0.4, 0.3),
            j: Mat3::new(1.0, 0.1, 0.0, 0.1, 2.0, 0.2, 0.0, 0.2, 3.0),
        };
        let v = Vec6::new(0.5, -1.0, 2.0, 0.3, 0.1, -0.7);
        assert!((i6.mul(&v) - i6.to_matrix() * v).norm() < 1e-14);
    }
}
