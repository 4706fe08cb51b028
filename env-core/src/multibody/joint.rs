//! Joints and body data: what a body is, how it is joined to its parent, and the joint
//! rotations (Rodrigues, Cardan x-y-z).

use super::{BodyId, Mat3, Rot3, Vec3};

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
pub(super) enum Kind {
    Revolute,
    Prismatic,
    Spherical,
    Floating,
    Fixed,
}

/// Static data of a body used by the kinematics (Copy so the hot loops can read it while
/// writing the state arrays).
#[derive(Clone, Copy, Debug)]
pub(super) struct BodyKin {
    pub(super) parent: Option<usize>,
    pub(super) kind: Kind,
    pub(super) axis: Vec3,
    pub(super) placement: Vec3,
    pub(super) rot_pl: Mat3,
    pub(super) mass: f64,
    pub(super) com: Vec3,
    pub(super) inertia: Mat3,
    pub(super) q0: usize,
    pub(super) nq: usize,
    /// placement_rotation is the identity (skip a 3x3 product).
    pub(super) pl_identity: bool,
    /// Revolute axis along a parent axis: 0 = x, 1 = y, 2 = z (cheaper rotation), 3 = general.
    pub(super) axis_kind: u8,
    /// No mass and no inertia: contributes nothing to M and Q.
    pub(super) inert: bool,
    /// `inertia` is diagonal (body axes are principal axes): `A J` is a column scaling.
    pub(super) inertia_diagonal: bool,
}

/// Rotation by `t` about the unit axis `n`: `c I + s n~ + (1 - c) n n^T`.
#[inline]
pub(super) fn axis_rotation(n: &Vec3, t: f64) -> Mat3 {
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
pub(super) fn cardan(a: f64, b: f64, c: f64) -> (Mat3, [Vec3; 3]) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
