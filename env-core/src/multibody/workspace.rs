//! Preallocated scratch space of a [`Model`] (kept apart from its state, as rapier keeps its
//! multibody workspace): sized at build so that update and accelerations do not allocate.

use super::spatial::Inertia6;
use super::{Vec3, Vec6};
use nalgebra::DMatrix;

/// Scratch arrays of the position solve, the partition and the dynamics.
#[derive(Clone, Debug)]
pub(super) struct Workspace {
    /// z before an update (restored if Newton-Raphson fails).
    pub(super) z_save: Vec<f64>,
    /// M^S per body (accumulated over the subtree by the backward pass).
    pub(super) ms: Vec<Inertia6>,
    /// Q^S - M^S P per body (accumulated likewise).
    pub(super) qs: Vec<Vec6>,
    /// Phi_z (all rows x all coordinates; structural entries written).
    pub(super) phiz: DMatrix<f64>,
    /// The two points (global) of each constraint at the last `eval_phi`.
    pub(super) con_ends: Vec<(Vec3, Vec3)>,
    /// Phi'_z z'.
    pub(super) cvec: Vec<f64>,
    pub(super) body_flag: Vec<bool>,
    /// Bodies some constraint point depends on (partition time).
    pub(super) body_need: Vec<bool>,
    pub(super) part_work: DMatrix<f64>,
    pub(super) row_used: Vec<bool>,
    pub(super) col_used: Vec<bool>,
    pub(super) tmp_m: Vec<f64>,
    /// One entry per coupled coordinate (`Partition::cset`, at most n).
    pub(super) tmp_c: Vec<f64>,
    /// Loop group label per constraint (partition time).
    pub(super) con_group: Vec<usize>,
    /// Twist accelerations of `z''_d = S_c` per body (zero outside the loop bodies).
    pub(super) sacc: Vec<Vec6>,
    /// b^T (Q^S - M^S P) plus the joint forces, per coordinate.
    pub(super) rhs: Vec<f64>,
    /// The column buffer of [`super::dynamics::ReducedProgram`] (the b columns, then the
    /// loop bodies' equivalent columns).
    pub(super) ecol: Vec<Vec6>,
    /// R_z^T M R_z (upper triangle), then its Cholesky factor.
    pub(super) mr: DMatrix<f64>,
    /// The coupling rows W of the reduced matrix's factor to its last six columns.
    pub(super) root_w: Vec<[f64; super::linalg::ROOT]>,
    /// R_z^T (rhs - M S_c), then z''_i.
    pub(super) fr: Vec<f64>,
}

impl Workspace {
    /// Sized for `n` coordinates, `nb` bodies and `m_all` constraint equations; the blocks that
    /// depend on the partition are sized by the builder once it is chosen.
    pub(super) fn new(n: usize, nb: usize, m_all: usize) -> Self {
        Workspace {
            z_save: vec![0.0; n],
            ms: vec![Inertia6::zero(); nb],
            qs: vec![Vec6::zeros(); nb],
            phiz: DMatrix::zeros(m_all, n),
            // (each constraint has at least one equation)
            con_ends: vec![(Vec3::zeros(), Vec3::zeros()); m_all],
            cvec: vec![0.0; m_all],
            body_flag: vec![false; nb],
            body_need: vec![false; nb],
            part_work: DMatrix::zeros(m_all, n),
            row_used: vec![false; m_all],
            col_used: vec![false; n],
            tmp_m: Vec::new(),
            tmp_c: vec![0.0; n],
            con_group: vec![0; m_all],
            sacc: vec![Vec6::zeros(); nb],
            rhs: vec![0.0; n],
            ecol: Vec::new(),
            mr: DMatrix::zeros(0, 0),
            root_w: Vec::new(),
            fr: Vec::new(),
        }
    }
}
