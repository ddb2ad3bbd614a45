//! Problem approximation (phase 1 of an iteration): dynamics Jacobians and the quadratic
//! model of every task along the nominal trajectory.

use super::final_lock::FinalLock;
use super::lagrangian::Lagrangian;
use super::parallel::{Disjoint, Workers};
use super::slack::Slack;
use super::trajectory::Trajectory;
use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
use crate::problem::Problem;
use crate::tasks::Quadratic;
use nalgebra::{DMatrix, DVector};

/// Per step, the lower and the upper bounds of the control variation.
pub(crate) type StepBoxes = (Vec<DVector<f64>>, Vec<DVector<f64>>);

/// `fx_i`, `fu_i` and the task models `[k][i]` (running, `None` when a task has no running
/// cost) and `[k]` (final).
pub(crate) struct Linearization {
    pub fx: Vec<DMatrix<f64>>,
    pub fu: Vec<DMatrix<f64>>,
    pub running: Vec<Option<Vec<Quadratic>>>,
    pub final_: Vec<Quadratic>,
    /// With control bounds, the box of each step's control variation: `[lower - u_i,
    /// upper - u_i]` around the nominal controls.
    pub du_box: Option<StepBoxes>,
    /// Tolerance slack (`Settings::use_slack`): the target shifts of satisfied tasks.
    pub(crate) slack: Option<Slack>,
    /// Final-state lock (`Settings::lock_final_state`): replaces the settled final tasks' models.
    pub(crate) lock: Option<FinalLock>,
    /// The lowest task's Lagrangian curvature (`Settings::lagrangian_curvature`).
    pub(crate) lagrangian: Option<Lagrangian>,
    /// `Some(dt)` when `fx`, `fu` have the semi-implicit Euler structure
    /// ([`DiscreteDynamics::semi_implicit_euler_dt`], `Settings::euler_structure`): the
    /// backward passes then multiply by their velocity rows only.
    pub(crate) euler_dt: Option<f64>,
}

impl Linearization {
    pub(crate) fn new<D: DiscreteDynamics>(problem: &Problem<D>, euler_structure: bool) -> Self {
        let (nx, nu, n) = (problem.dynamics.nx(), problem.dynamics.nu(), problem.horizon);
        let euler_dt = problem.dynamics.semi_implicit_euler_dt().filter(|_| euler_structure && nx % 2 == 0);
        Linearization {
            fx: vec![DMatrix::zeros(nx, nx); n],
            fu: vec![DMatrix::zeros(nx, nu); n],
            running: problem
                .tasks
                .iter()
                .map(|t| t.timing().running().then(|| vec![Quadratic::zeros(nx, nu); n]))
                .collect(),
            final_: vec![Quadratic::zeros(nx, nu); problem.tasks.len()],
            slack: None,
            lock: None,
            lagrangian: None,
            euler_dt,
            du_box: problem.bounds.as_ref().map(|_| (vec![DVector::zeros(nu); n], vec![DVector::zeros(nu); n])),
        }
    }

    /// Evaluates every derivative at `traj`, the dynamics' on `workers`' threads (the tasks'
    /// on the caller meanwhile); a non-finite derivative is an error naming its source and
    /// step (it would otherwise pass for a missing curvature). The dynamics' first error by
    /// step is returned, whatever the threads, else the tasks' first.
    pub(crate) fn compute<D: DiscreteDynamics>(
        &mut self,
        problem: &mut Problem<D>,
        workers: &Workers<D>,
        traj: &Trajectory,
    ) -> Result<()> {
        let n = problem.horizon;
        if let (Some(bounds), Some((lo, hi))) = (&problem.bounds, &mut self.du_box) {
            for (i, u) in traj.controls.iter().enumerate() {
                lo[i].copy_from(&bounds.lower);
                lo[i] -= u;
                hi[i].copy_from(&bounds.upper);
                hi[i] -= u;
            }
        }
        let (fx, fu) = (Disjoint::new(&mut self.fx), Disjoint::new(&mut self.fu));
        let (tasks, dynamics) = (&mut problem.tasks, &problem.dynamics);
        let (running, final_) = (&mut self.running, &mut self.final_);
        // The tasks' derivatives on the caller, while the other threads start on the dynamics'.
        let mut task_models = || -> Result<()> {
            for (k, task) in tasks.iter_mut().enumerate() {
                if let Some(models) = &mut running[k] {
                    for (i, q) in models.iter_mut().enumerate() {
                        q.clear();
                        task.add_running_derivatives(
                            i,
                            traj.states[i].as_slice(),
                            traj.controls[i].as_slice(),
                            1.0,
                            q,
                        )?;
                        if !quadratic_finite(q) {
                            return Err(not_finite(
                                &format!("the running-cost derivatives of task {} ('{}')", k + 1, task.name()),
                                i,
                            ));
                        }
                    }
                }
                let q = &mut final_[k];
                q.clear();
                if task.timing().final_() {
                    task.add_final_derivatives(traj.states[n].as_slice(), 1.0, q)?;
                    if !quadratic_finite(q) {
                        return Err(not_finite(
                            &format!("the final-cost derivatives of task {} ('{}')", k + 1, task.name()),
                            n,
                        ));
                    }
                }
            }
            Ok(())
        };
        workers.for_each_step_after(&mut task_models, n, &|_, slot, i| {
            // SAFETY: `for_each_step_after` hands out each step once.
            let (fx, fu) = unsafe { (fx.get(i), fu.get(i)) };
            let (x, u) = (traj.states[i].as_slice(), traj.controls[i].as_slice());
            dynamics.derivatives(&mut slot.ws, x, u, &mut slot.x_next, fx, fu)?;
            if finite(fx) && finite(fu) {
                Ok(())
            } else {
                Err(not_finite("the dynamics Jacobians", i))
            }
        })?;
        if let Some(slack) = &mut self.slack {
            slack.apply(&mut problem.tasks, traj.states[problem.horizon].as_slice(), &mut self.final_)?;
        }
        if let Some(lock) = &self.lock {
            lock.apply(traj.states[problem.horizon].as_slice(), &mut self.final_);
        }
        // The multipliers first: without a constraint (no final residual above, or singular
        // normal equations) the lowest task keeps Gauss-Newton, and the second derivatives
        // are not needed.
        if let Some(lag) = self.lagrangian.as_mut().filter(|l| l.active) {
            let low = problem.tasks.len() - 1;
            let x_n = traj.states[problem.horizon].as_slice();
            let running = self.running[low].as_deref();
            lag.active = lag.multipliers(&mut problem.tasks, x_n, &self.fx, &self.fu, running, &self.final_[low])?;
            if lag.active {
                lag.differentiate(workers, &problem.dynamics, traj, &self.fx, &self.fu)?;
            }
        }
        Ok(())
    }

    /// Whether task `k` steps with its whole gradient (pull 1) in this linearization: its
    /// target shifts onto its tolerance, or its model is the final-state lock's.
    pub(crate) fn full_pull(&self, k: usize) -> bool {
        self.slack.as_ref().is_some_and(|s| s.shift[k]) || self.lock.as_ref().is_some_and(|l| l.leads(k))
    }

    /// Whether task `k` is locked by the final-state lock (its regularization is off).
    pub(crate) fn locked(&self, k: usize) -> bool {
        self.lock.as_ref().is_some_and(|l| l.holds(k))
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
