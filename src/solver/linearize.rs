//! Problem approximation (phase 1 of an iteration): dynamics Jacobians and the quadratic
//! model of every task along the nominal trajectory.

use super::trajectory::Trajectory;
use crate::dynamics::DiscreteDynamics;
use crate::error::Result;
use crate::problem::Problem;
use crate::tasks::Quadratic;
use nalgebra::{DMatrix, DVector};

/// `fx_i`, `fu_i` and the task models `[k][i]` (running, `None` when a task has no running
/// cost) and `[k]` (final).
pub(crate) struct Linearization {
    pub fx: Vec<DMatrix<f64>>,
    pub fu: Vec<DMatrix<f64>>,
    pub running: Vec<Option<Vec<Quadratic>>>,
    pub final_: Vec<Quadratic>,
    x_next: DVector<f64>,
}

impl Linearization {
    pub(crate) fn new<D: DiscreteDynamics>(problem: &Problem<D>) -> Self {
        let (nx, nu, n) = (problem.dynamics.nx(), problem.dynamics.nu(), problem.horizon);
        Linearization {
            fx: vec![DMatrix::zeros(nx, nx); n],
            fu: vec![DMatrix::zeros(nx, nu); n],
            running: problem
                .tasks
                .iter()
                .map(|t| t.timing().running().then(|| vec![Quadratic::zeros(nx, nu); n]))
                .collect(),
            final_: vec![Quadratic::zeros(nx, nu); problem.tasks.len()],
            x_next: DVector::zeros(nx),
        }
    }

    /// Evaluates every derivative at `traj`.
    pub(crate) fn compute<D: DiscreteDynamics>(&mut self, problem: &mut Problem<D>, ws: &mut D::Workspace, traj: &Trajectory) -> Result<()> {
        for i in 0..problem.horizon {
            let (x, u) = (traj.states[i].as_slice(), traj.controls[i].as_slice());
            problem.dynamics.derivatives(ws, x, u, self.x_next.as_mut_slice(), &mut self.fx[i], &mut self.fu[i])?;
        }
        for (k, task) in problem.tasks.iter_mut().enumerate() {
            if let Some(models) = &mut self.running[k] {
                for (i, q) in models.iter_mut().enumerate() {
                    q.clear();
                    task.add_running_derivatives(i, traj.states[i].as_slice(), traj.controls[i].as_slice(), 1.0, q)?;
                }
            }
            let q = &mut self.final_[k];
            q.clear();
            if task.timing().final_() {
                task.add_final_derivatives(traj.states[problem.horizon].as_slice(), 1.0, q)?;
            }
        }
        Ok(())
    }
}
