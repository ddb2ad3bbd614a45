//! Frame reaching: `phi(x) = w |h(q) - target|^2`, the paper's reaching task (section V.C).
//!
//! Derivatives are Gauss-Newton: `phi_x = 2 w J^T r`, `phi_xx = 2 w J^T J` with `r = h - target`
//! and `J = dh/dq`. The Hessian is positive semidefinite and of rank 3 at most, which keeps the
//! null spaces of a task hierarchy exact; the exact Hessian adds `2 w sum_a r_a d2h_a/dq2`.

use super::{check_weight, Quadratic, Timing};
use crate::dynamics;
use crate::error::{check_vector, Result};
use crate::generated::{FrameFunctions, FrameWorkspace, GeneratedRobot};
use crate::model::{Data, FrameId, Model};
use nalgebra::{DMatrix, Vector3};

/// Where the frame position and its Jacobian come from.
pub enum ReachKinematics {
    /// The generated `<robot>_<frame>_position` and `_reach` functions.
    Generated {
        /// The frame's functions.
        functions: FrameFunctions,
        /// Their workspace.
        workspace: FrameWorkspace,
        /// Scratch for the generated gradient and Hessian (nx, nx x nx).
        scratch: (Vec<f64>, DMatrix<f64>),
    },
    /// The native model's kinematics.
    Native {
        /// The model.
        model: Box<Model>,
        /// Its workspace.
        data: Box<Data>,
        /// The frame.
        frame: FrameId,
    },
}

/// Squared distance (m^2) of a frame origin to a target point in the world.
pub struct FrameReach {
    name: String,
    nv: usize,
    timing: Timing,
    weight: f64,
    target: [f64; 3],
    kinematics: ReachKinematics,
}

impl FrameReach {
    /// Reaching `target` with frame `frame` of a generated robot.
    pub fn generated(robot: GeneratedRobot, frame: &str, target: [f64; 3], timing: Timing, weight: f64) -> Result<Self> {
        let functions = robot.frame(frame)?;
        let nx = robot.nx();
        let kinematics = ReachKinematics::Generated {
            functions,
            workspace: functions.workspace()?,
            scratch: (vec![0.0; nx], DMatrix::zeros(nx, nx)),
        };
        Self::new(frame, robot.nv(), target, timing, weight, kinematics)
    }

    /// Reaching `target` with frame `frame` of a native model.
    pub fn native(model: &Model, frame: &str, target: [f64; 3], timing: Timing, weight: f64) -> Result<Self> {
        let id = model.frame_id(frame)?;
        let kinematics = ReachKinematics::Native { model: Box::new(model.clone()), data: Box::new(model.create_data()), frame: id };
        Self::new(frame, model.nv(), target, timing, weight, kinematics)
    }

    fn new(frame: &str, nv: usize, target: [f64; 3], timing: Timing, weight: f64, kinematics: ReachKinematics) -> Result<Self> {
        check_weight("reach weight", weight)?;
        check_vector("target", &target, 3)?;
        Ok(FrameReach { name: format!("reach {frame}"), nv, timing, weight, target, kinematics })
    }

    /// The target point (m, world frame).
    pub fn target(&self) -> [f64; 3] {
        self.target
    }

    /// The frame's world position at `q`.
    pub fn position(&mut self, q: &[f64]) -> Result<Vector3<f64>> {
        check_vector("q", q, self.nv)?;
        match &mut self.kinematics {
            ReachKinematics::Generated { functions, workspace, .. } => {
                let mut h = [0.0; 3];
                functions.position(workspace, q, &mut h)?;
                Ok(Vector3::from(h))
            }
            ReachKinematics::Native { model, data, frame } => Ok(dynamics::frame_placement(model, data, q, *frame)?.translation),
        }
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        check_vector("x", x, 2 * self.nv)?;
        let r = self.position(&x[..self.nv])? - Vector3::from(self.target);
        Ok(self.weight * r.norm_squared())
    }

    fn add(&mut self, x: &[f64], scale: f64, out: &mut Quadratic) -> Result<()> {
        check_vector("x", x, 2 * self.nv)?;
        let n = self.nv;
        let s = scale * self.weight;
        match &mut self.kinematics {
            ReachKinematics::Generated { functions, workspace, scratch: (grad, hess) } => {
                functions.reach(workspace, x, &self.target, grad, hess.as_mut_slice())?;
                // Only the q block is non-zero.
                for c in 0..n {
                    out.x[c] += s * grad[c];
                    for r in 0..n {
                        out.xx[(r, c)] += s * hess[(r, c)];
                    }
                }
            }
            ReachKinematics::Native { model, data, frame } => {
                // One kinematics pass: the Jacobian's, whose joint placements give the position.
                dynamics::frame_jacobian(model, data, &x[..n], *frame)?;
                let r = dynamics::world_placement(model, data, *frame).translation - Vector3::from(self.target);
                let j = data.jacobian.rows(0, 3);
                let mut lx = out.x.rows_mut(0, n);
                lx.gemv_tr(2.0 * s, &j, &r, 1.0);
                let mut lxx = out.xx.view_mut((0, 0), (n, n));
                lxx.gemm_tr(2.0 * s, &j, &j, 1.0);
            }
        }
        Ok(())
    }
}

super::state_task!(FrameReach);
