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
//! [the semi-recursive note](../../docs/semirecursive.md) (all vectors global, `a~` the skew matrix of `a`).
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
//!   (like slice indexing); everything built from user data returns [`CoreError`](crate::CoreError).
//!
//! Layout: `joint` (body and joint data, joint rotations), `spatial` (6-vector algebra),
//! `builder` (checked assembly), `kinematics`, `constraints` (Newton-Raphson, partition,
//! `R_z`), `dynamics` (forces, mass matrix, reduced equations), `diagnostics` (energies,
//! momenta, brute-force matrices), `workspace` (preallocated scratch), `linalg` (dense
//! factorisations on preallocated storage).

mod builder;
mod constraints;
mod diagnostics;
mod dynamics;
mod joint;
mod kinematics;
mod linalg;
mod spatial;
mod workspace;

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3, Vector6};

pub use builder::ModelBuilder;
pub use joint::{BodyDef, Joint};

use constraints::Constraint;
use dynamics::{ForceElement, MassPattern};
use joint::BodyKin;
use spatial::bot;
use workspace::Workspace;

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

/// An assembled multibody model and its current state. See the module documentation.
///
/// The data fall in four groups: what the builder fixed (`Topology`), the state and what
/// the kinematics derive from it (`State`), the coordinate partition and the velocity
/// transformation it implies (`Partition`), and scratch space (`Workspace`).
#[derive(Clone, Debug)]
pub struct Model {
    topo: Topology,
    state: State,
    part: Partition,
    ws: Workspace,
    /// Newton-Raphson tolerance on max |Phi| (m or m^2).
    tol: f64,
    /// Newton-Raphson iteration limit.
    max_iter: usize,
}

/// What [`ModelBuilder::build`] fixed: bodies, force elements, constraints and patterns.
#[derive(Clone, Debug)]
struct Topology {
    gravity: Vec3,
    names: Vec<String>,
    bodies: Vec<BodyKin>,
    /// Number of coordinates.
    n: usize,
    coord_body: Vec<usize>,
    mass_pattern: MassPattern,
    elements: Vec<ForceElement>,
    constraints: Vec<Constraint>,
    /// All constraint equations.
    m_all: usize,
    /// Coordinates some constraint depends on.
    in_loop: Vec<bool>,
}

/// The state `z`, `z'`, `z''` and what the kinematics derive from it (global frames).
#[derive(Clone, Debug)]
struct State {
    z: Vec<f64>,
    zd: Vec<f64>,
    zdd: Vec<f64>,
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
    /// External generalized forces per coordinate.
    qext: Vec<f64>,
    /// Constraint residuals Phi.
    phi: Vec<f64>,
    accelerations_valid: bool,
}

impl State {
    fn new(z0: &[f64], nb: usize, m_all: usize) -> Self {
        let n = z0.len();
        State {
            z: z0.to_vec(),
            zd: vec![0.0; n],
            zdd: vec![0.0; n],
            rot: vec![Mat3::identity(); nb],
            pos: vec![Vec3::zeros(); nb],
            vel: vec![Vec6::zeros(); nb],
            pacc: vec![Vec6::zeros(); nb],
            acc: vec![Vec6::zeros(); nb],
            bcol: vec![Vec6::zeros(); n],
            ext: vec![Vec6::zeros(); nb],
            qext: vec![0.0; n],
            phi: vec![0.0; m_all],
            accelerations_valid: false,
        }
    }
}

/// Size of the loop blocks of Phi_zd factored by the fixed-size kernel: one front corner of
/// the vehicle (three rods closing the loop, three knuckle angles). Other sizes take the
/// slice kernel.
const LOOP_BLOCK: usize = 3;

/// The coordinate partition (dependent / independent) and the second velocity transformation
/// it gives: the LU of Phi_zd, the coupled block of R_z and the dependent part of S_c.
#[derive(Clone, Debug)]
struct Partition {
    /// Active (independent) constraint equations = dependent coordinates.
    m: usize,
    preferred: Vec<bool>,
    dep: Vec<usize>,
    indep: Vec<usize>,
    active_rows: Vec<usize>,
    indep_pos: Vec<usize>,
    /// Positions in `indep` of the independent coordinates some constraint depends on.
    cset: Vec<usize>,
    /// Bodies whose position depends on a dependent coordinate (those S_c accelerates; the
    /// position solve uses its split into `nr_con` and `nr_rest`).
    nr_bodies: Vec<usize>,
    /// Those of `nr_bodies` some constraint point depends on (re-run at every NR iteration).
    nr_con: Vec<usize>,
    /// The other `nr_bodies` (run once, after the NR iterations).
    nr_rest: Vec<usize>,
    /// All bodies but `nr_rest` (run before the NR iterations).
    fk_first: Vec<usize>,
    generation: u64,
    lu: DMatrix<f64>,
    piv: Vec<usize>,
    /// Factors of the blocks of size [`LOOP_BLOCK`], one entry per block index (in place of
    /// their part of `lu` and `piv`), for [`linalg::lu_factor3`].
    lu3: Vec<[[f64; LOOP_BLOCK]; LOOP_BLOCK]>,
    piv3: Vec<[usize; LOOP_BLOCK]>,
    /// `lu` holds the factors of Phi_zd at the last converged configuration (chord NR).
    lu_valid: bool,
    /// Dependent rows of R_z restricted to the columns `cset` (m x |cset|).
    rdc: DMatrix<f64>,
    /// Dependent part of S_c.
    s: Vec<f64>,
    /// Envelope of the reduced mass matrix in the leaves-first order (the independent
    /// coordinates reversed): `env_first[i]` is the first row of column `i` that can be
    /// structurally non-zero. With the chassis' columns last the factor has no fill outside it.
    env_first: Vec<usize>,
    /// Position of each coordinate in `dep` (`usize::MAX` for an independent one).
    dep_pos: Vec<usize>,
    /// `rdc_nz[a + c * m]`: whether R_dC's entry (a, c) can be non-zero. Phi_zd is
    /// block-diagonal by loop group (active constraints joined through a shared dependent
    /// coordinate), so its inverse is too, and dependent `a` sees only the coupled columns
    /// that its group's constraints contain.
    rdc_nz: Vec<bool>,
    /// Diagonal blocks `(first, size)` of Phi_zd in the active-row and dependent orders, one
    /// per loop group when each group's rows and coordinates are contiguous there (one
    /// front corner each in a vehicle), else the single block `(0, m)`: `lu` holds the blocks'
    /// factors only.
    blocks: Vec<(usize, usize)>,
    /// The reduced mass matrix by the tree, [`dynamics::ReducedProgram`].
    prog: dynamics::ReducedProgram,
}

impl Partition {
    /// Empty partition with index capacities for allocation-free re-partitioning; the LU,
    /// `rdc` and `s` are sized once the partition is chosen.
    fn new(n: usize, nb: usize, m_all: usize, preferred: Vec<bool>) -> Self {
        Partition {
            m: 0,
            preferred,
            dep: Vec::with_capacity(n),
            indep: Vec::with_capacity(n),
            active_rows: Vec::with_capacity(m_all),
            indep_pos: vec![usize::MAX; n],
            cset: Vec::with_capacity(n),
            nr_bodies: Vec::with_capacity(nb),
            nr_con: Vec::with_capacity(nb),
            nr_rest: Vec::with_capacity(nb),
            fk_first: Vec::with_capacity(nb),
            generation: 0,
            lu: DMatrix::zeros(0, 0),
            piv: Vec::new(),
            // at most one block per constraint equation
            lu3: vec![[[0.0; LOOP_BLOCK]; LOOP_BLOCK]; m_all.max(1)],
            piv3: vec![[0; LOOP_BLOCK]; m_all.max(1)],
            lu_valid: false,
            rdc: DMatrix::zeros(0, 0),
            s: Vec::new(),
            env_first: Vec::with_capacity(n),
            dep_pos: vec![usize::MAX; n],
            rdc_nz: Vec::with_capacity(n * n),
            blocks: Vec::with_capacity(m_all.max(1)),
            prog: dynamics::ReducedProgram::default(),
        }
    }
}

impl Partition {
    /// Solves `Phi_zd x = b` in place with the block factors in `lu` / `lu3` (`b` in the
    /// active-row order, `x` in the dependent order).
    fn phizd_solve(&self, b: &mut [f64]) {
        for (bi, &(o, k)) in self.blocks.iter().enumerate() {
            self.block_solve(bi, &mut b[o..o + k]);
        }
    }

    /// `x[dep[a]] = (R_dC y)_a`, or `+=` with `add`, for every dependent `a` (`y` in the
    /// `cset` order), each sum taken over the coupled columns in order.
    fn rdc_apply(&self, y: &[f64], x: &mut [f64], add: bool) {
        let m = self.m;
        let rdc = self.rdc.as_slice();
        for (a, &k) in self.dep.iter().enumerate() {
            let mut s = 0.0;
            for (c, &yc) in y.iter().enumerate() {
                s += rdc[a + c * m] * yc;
            }
            x[k] = if add { x[k] + s } else { s };
        }
    }

    /// Solves block `bi` of Phi_zd in place (`x` of the block's size).
    #[inline]
    fn block_solve(&self, bi: usize, x: &mut [f64]) {
        let (o, k) = self.blocks[bi];
        match <&mut [f64; LOOP_BLOCK]>::try_from(&mut *x) {
            Ok(x3) => linalg::lu_solve3(&self.lu3[bi], &self.piv3[bi], x3),
            Err(_) => linalg::lu_solve(&self.lu, o, k, &self.piv[o..o + k], x),
        }
    }
}

impl Model {
    /// Number of coordinates `z`.
    pub fn n_coords(&self) -> usize {
        self.topo.n
    }
    /// Number of independent coordinates (degrees of freedom).
    pub fn n_independent(&self) -> usize {
        self.topo.n - self.part.m
    }
    /// Number of dependent coordinates (= active constraint equations).
    pub fn n_dependent(&self) -> usize {
        self.part.m
    }
    /// Number of constraint equations, including structurally redundant ones.
    pub fn n_constraint_equations(&self) -> usize {
        self.topo.m_all
    }
    /// Indices into z of the independent coordinates (ascending).
    pub fn independent(&self) -> &[usize] {
        &self.part.indep
    }
    /// Indices into z of the dependent coordinates (ascending).
    pub fn dependent(&self) -> &[usize] {
        &self.part.dep
    }
    /// Incremented whenever the coordinate partition is (re)chosen. If it changes during
    /// [`Model::update`], the independent set changed: the integrator must restart from
    /// [`Model::coordinates`] / [`Model::velocities`] restricted to [`Model::independent`].
    pub fn partition_generation(&self) -> u64 {
        self.part.generation
    }
    /// Index in z of the `k`-th coordinate of `body`'s joint. Panics if out of range.
    pub fn coord_index(&self, body: BodyId, k: usize) -> usize {
        let b = &self.topo.bodies[body.0];
        assert!(
            k < b.nq,
            "coordinate {k} of a joint with {} coordinates",
            b.nq
        );
        b.q0 + k
    }
    /// Number of bodies.
    pub fn body_count(&self) -> usize {
        self.topo.bodies.len()
    }
    /// Name of a body.
    pub fn body_name(&self, b: BodyId) -> &str {
        &self.topo.names[b.0]
    }
    /// Finds a body by name.
    pub fn body_by_name(&self, name: &str) -> Option<BodyId> {
        self.topo.names.iter().position(|x| x == name).map(BodyId)
    }
    /// The body a coordinate belongs to.
    pub fn coord_body(&self, z_index: usize) -> BodyId {
        BodyId(self.topo.coord_body[z_index])
    }
    /// Gravity, m/s^2.
    pub fn gravity(&self) -> Vec3 {
        self.topo.gravity
    }

    /// Full coordinates z (rad or m).
    pub fn coordinates(&self) -> &[f64] {
        &self.state.z
    }
    /// Full velocities z' (rad/s or m/s).
    pub fn velocities(&self) -> &[f64] {
        &self.state.zd
    }
    /// Max |Phi| over all constraint equations after [`Model::update`] (m for cut joints,
    /// m^2 for rods).
    pub fn constraint_residual(&self) -> f64 {
        self.state.phi.iter().fold(0.0_f64, |a, &b| a.max(b.abs()))
    }
    /// Global position of the body frame origin, m.
    pub fn body_position(&self, b: BodyId) -> Vec3 {
        self.state.pos[b.0]
    }
    /// Global orientation of the body frame.
    pub fn body_rotation(&self, b: BodyId) -> Rot3 {
        Rot3::from_matrix_unchecked(self.state.rot[b.0])
    }
    /// Global position of a point given in body coordinates, m.
    pub fn point_position(&self, b: BodyId, local: Vec3) -> Vec3 {
        self.state.pos[b.0] + self.state.rot[b.0] * local
    }
    /// Global velocity of a point given in body coordinates, m/s.
    pub fn point_velocity(&self, b: BodyId, local: Vec3) -> Vec3 {
        self.global_point_velocity(b, self.point_position(b, local))
    }
    /// Global velocity (m/s) of the point of body `b` now at the global position `p` (m).
    #[inline]
    pub fn global_point_velocity(&self, b: BodyId, p: Vec3) -> Vec3 {
        self.point_vel(Some(b.0), &p)
    }
    /// Angular velocity of a body, global axes, rad/s.
    pub fn angular_velocity(&self, b: BodyId) -> Vec3 {
        bot(&self.state.vel[b.0])
    }
    /// `Z_i = [s'_i; w_i]`: velocity of the body point at the global origin (m/s) and angular
    /// velocity (rad/s).
    pub fn body_twist(&self, b: BodyId) -> Vec6 {
        self.state.vel[b.0]
    }
    /// Joint column `b_k` of coordinate `z_index` (global): the body twist per unit rate.
    pub fn joint_column(&self, z_index: usize) -> Vec6 {
        self.state.bcol[z_index]
    }
    /// `d_i = b'_i z'_i` of a body's joint (diagnostic; global, m/s^2 and rad/s^2).
    pub fn joint_velocity_product(&self, b: BodyId) -> Vec6 {
        let i = b.0;
        match self.topo.bodies[i].parent {
            Some(p) => self.state.pacc[i] - self.state.pacc[p],
            None => self.state.pacc[i],
        }
    }
}
