//! Frame reaching: `phi(x) = w |h(q) - target|^2`, the paper's reaching task (section V.C).
//!
//! Derivatives are Gauss-Newton: `phi_x = 2 w J^T r`, `phi_xx = 2 w J^T J` with `r = h - target`
//! and `J = dh/dq` from any [`FrameKinematics`]. The Hessian is positive semidefinite and of
//! rank 3 at most, which keeps the null spaces of a task hierarchy exact; the exact Hessian adds
//! `2 w sum_a r_a d2h_a/dq2`.

use super::{check_weight, Quadratic, Timing};
use crate::dynamics::FrameKinematics;
use crate::error::{check_vector, Result};
use nalgebra::{DMatrix, DVector, Matrix3xX, Vector3};

/// Squared distance (m^2) of a frame origin to a target point in the world.
pub struct FrameReach {
    name: String,
    nq: usize,
    timing: Timing,
    weight: f64,
    target: Vector3<f64>,
    kinematics: Box<dyn FrameKinematics>,
    jacobian: Matrix3xX<f64>,
}

impl FrameReach {
    /// Reaching `target` (m, world) with the frame of `kinematics`: a robot's
    /// ([`crate::robots::Robot::frame`]) or the native model's ([`crate::dynamics::ModelFrame`]).
    pub fn new(
        kinematics: impl FrameKinematics + 'static,
        target: [f64; 3],
        timing: Timing,
        weight: f64,
    ) -> Result<Self> {
        check_weight("reach weight", weight)?;
        check_vector("target", &target, 3)?;
        let nq = kinematics.nq();
        Ok(FrameReach {
            name: format!("reach {}", kinematics.frame_name()),
            nq,
            timing,
            weight,
            target: Vector3::from(target),
            kinematics: Box::new(kinematics),
            jacobian: Matrix3xX::zeros(nq),
        })
    }

    /// The target point (m, world frame).
    pub fn target(&self) -> [f64; 3] {
        self.target.into()
    }

    /// The frame's world position at `q`.
    pub fn position(&mut self, q: &[f64]) -> Result<Vector3<f64>> {
        check_vector("q", q, self.nq)?;
        self.kinematics.position(q)
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        check_vector("x", x, 2 * self.nq)?;
        let r = self.position(&x[..self.nq])? - self.target;
        Ok(self.weight * r.norm_squared())
    }

    fn add(&mut self, _step: Option<usize>, x: &[f64], scale: f64, out: &mut Quadratic) -> Result<()> {
        check_vector("x", x, 2 * self.nq)?;
        let n = self.nq;
        let s = 2.0 * scale * self.weight;
        let r = self.kinematics.position_jacobian(&x[..n], &mut self.jacobian)? - self.target;
        // Only the q block is non-zero.
        out.x.rows_mut(0, n).gemv_tr(s, &self.jacobian, &r, 1.0);
        out.xx.view_mut((0, 0), (n, n)).gemm_tr(s, &self.jacobian, &self.jacobian, 1.0);
        Ok(())
    }
}

impl FrameReach {
    fn residual_len(&self) -> usize {
        3
    }

    /// `r = sqrt(w) (h(q) - target)`, so that the cost is `|r|^2`, and `dr/dx` (zero in `v`).
    fn residual(&mut self, x: &[f64], r: &mut DVector<f64>, jx: &mut DMatrix<f64>) -> Result<()> {
        check_vector("x", x, 2 * self.nq)?;
        let n = self.nq;
        let s = self.weight.sqrt();
        let p = self.kinematics.position_jacobian(&x[..n], &mut self.jacobian)? - self.target;
        for a in 0..3 {
            r[a] = s * p[a];
        }
        jx.fill(0.0);
        for c in 0..n {
            for a in 0..3 {
                jx[(a, c)] = s * self.jacobian[(a, c)];
            }
        }
        Ok(())
    }
}

super::state_task!(FrameReach, residual);
