//! The preallocated workspace of the dynamics algorithms.

use super::Model;
use crate::spatial::{Force, Inertia, Motion, Se3};
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};

/// Workspace for one [`Model`]: every buffer the algorithms write, sized once.
///
/// Results live here too (`tau`, `ddq`, `mass_matrix`, placements), and the algorithms return
/// references into it. One `Data` serves one thread; create one per thread.
#[derive(Clone, Debug)]
pub struct Data {
    /// Placement of each joint frame in its parent joint frame, `liMi(q)`.
    pub parent_placements: Vec<Se3>,
    /// Placement of each joint frame in the world, `oMi(q)`.
    pub placements: Vec<Se3>,
    /// Placement of each frame in the world, `oMf(q)`.
    pub frame_placements: Vec<Se3>,
    /// Spatial velocity of each joint frame, in that frame.
    pub velocities: Vec<Motion>,
    /// Spatial acceleration of each joint frame (gravity included as a base acceleration).
    pub accelerations: Vec<Motion>,
    /// Spatial force transmitted by each joint, in its frame.
    pub forces: Vec<Force>,
    /// Composite rigid-body inertia of each subtree, in its root joint frame.
    pub composite: Vec<Inertia>,
    /// Velocity-product acceleration `v x (S qdot)` of each joint (ABA).
    pub bias_accelerations: Vec<Motion>,
    /// Articulated-body inertia of each subtree (ABA).
    pub articulated: Vec<Matrix6<f64>>,
    /// Articulated bias force of each subtree (ABA).
    pub articulated_bias: Vec<Vector6<f64>>,
    /// `U = IA S` of each joint (ABA).
    pub u_columns: Vec<Vector6<f64>>,
    /// `D = S^T U` of each joint (ABA).
    pub d_inverse: Vec<f64>,
    /// `u = tau - S^T pA` of each joint (ABA).
    pub u_scalars: Vec<f64>,
    /// Joint torques from RNEA.
    pub tau: DVector<f64>,
    /// Joint accelerations from ABA.
    pub ddq: DVector<f64>,
    /// Joint-space mass matrix from CRBA (full, symmetric).
    pub mass_matrix: DMatrix<f64>,
    /// Frame Jacobian (6 x nv) from [`crate::dynamics::frame_jacobian`].
    pub jacobian: DMatrix<f64>,
    pub(crate) nv: usize,
    pub(crate) nframes: usize,
}

impl Data {
    /// A workspace sized for `model`.
    pub fn new(model: &Model) -> Data {
        let n = model.nv();
        let nf = model.frames().len();
        Data {
            parent_placements: vec![Se3::identity(); n],
            placements: vec![Se3::identity(); n],
            frame_placements: vec![Se3::identity(); nf],
            velocities: vec![Motion::zero(); n],
            accelerations: vec![Motion::zero(); n],
            forces: vec![Force::zero(); n],
            composite: vec![Inertia::zero(); n],
            bias_accelerations: vec![Motion::zero(); n],
            articulated: vec![Matrix6::zeros(); n],
            articulated_bias: vec![Vector6::zeros(); n],
            u_columns: vec![Vector6::zeros(); n],
            d_inverse: vec![0.0; n],
            u_scalars: vec![0.0; n],
            tau: DVector::zeros(n),
            ddq: DVector::zeros(n),
            mass_matrix: DMatrix::zeros(n, n),
            jacobian: DMatrix::zeros(6, n),
            nv: n,
            nframes: nf,
        }
    }

    /// Whether this workspace was sized for `model`.
    pub fn fits(&self, model: &Model) -> bool {
        self.nv == model.nv() && self.nframes == model.frames().len()
    }
}
