//! Problem approximation (phase 1 of an iteration): dynamics Jacobians and the quadratic
//! model of every task along the nominal trajectory.

use super::trajectory::Trajectory;
use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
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

    /// Evaluates every derivative at `traj`; a non-finite derivative is an error naming its
    /// source and step (it would otherwise pass for a missing curvature).
    pub(crate) fn compute<D: DiscreteDynamics>(
        &mut self,
        problem: &mut Problem<D>,
        ws: &mut D::Workspace,
        traj: &Trajectory,
    ) -> Result<()> {
        for i in 0..problem.horizon {
            let (x, u) = (traj.states[i].as_slice(), traj.controls[i].as_slice());
            problem.dynamics.derivatives(ws, x, u, self.x_next.as_mut_slice(), &mut self.fx[i], &mut self.fu[i])?;
            if !finite(&self.fx[i]) || !finite(&self.fu[i]) {
                return Err(not_finite("the dynamics Jacobians", i));
            }
        }
        for (k, task) in problem.tasks.iter_mut().enumerate() {
            if let Some(models) = &mut self.running[k] {
                for (i, q) in models.iter_mut().enumerate() {
                    q.clear();
                    task.add_running_derivatives(i, traj.states[i].as_slice(), traj.controls[i].as_slice(), 1.0, q)?;
                    if !quadratic_finite(q) {
                        return Err(not_finite(
                            &format!("the running-cost derivatives of task {} ('{}')", k + 1, task.name()),
                            i,
                        ));
                    }
                }
            }
            let q = &mut self.final_[k];
            q.clear();
            if task.timing().final_() {
                task.add_final_derivatives(traj.states[problem.horizon].as_slice(), 1.0, q)?;
                if !quadratic_finite(q) {
                    return Err(not_finite(
                        &format!("the final-cost derivatives of task {} ('{}')", k + 1, task.name()),
                        problem.horizon,
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Whether every entry is finite: a vectorised sum first (finite for almost every input), the
/// entry-wise test only when the sum overflowed or met a NaN.
fn finite<R: nalgebra::Dim, C: nalgebra::Dim, S: nalgebra::RawStorage<f64, R, C>>(
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> bool {
    m.iter().sum::<f64>().is_finite() || m.iter().all(|v| v.is_finite())
}

fn quadratic_finite(q: &Quadratic) -> bool {
    finite(&q.x) && finite(&q.u) && finite(&q.xx) && finite(&q.uu) && finite(&q.ux)
}

fn not_finite(what: &str, step: usize) -> Error {
    Error::Numerical {
        what: "linearization".into(),
        message: format!(
            "{what} at step {step} are not finite (NaN or infinite); check the model and the task's derivatives there"
        ),
    }
}
