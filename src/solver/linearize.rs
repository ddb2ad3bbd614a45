//! Problem approximation (phase 1 of an iteration): dynamics Jacobians and the quadratic
//! model of every task along the nominal trajectory.

use super::final_lock::FinalLock;
use super::lagrangian::Lagrangian;
use super::parallel::{Disjoint, Steps, Workers};
use super::slack::Slack;
use super::trajectory::Trajectory;
use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
use crate::problem::Problem;
use crate::tasks::{Quadratic, Task};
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
    /// and the lowest task's multipliers on the caller meanwhile, the multipliers' sweep behind
    /// the threads' steps), then the Lagrangian curvature on the threads; a non-finite
    /// derivative is an error naming its source and step (it would otherwise pass for a
    /// missing curvature). The dynamics' first error by step is returned, whatever the
    /// threads, else the tasks' first.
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
        let (slack, lock) = (&mut self.slack, &self.lock);
        let mut lagrangian = self.lagrangian.as_mut().filter(|l| l.active);
        let x_n = traj.states[n].as_slice();
        // On the caller, while the other threads start on the dynamics' derivatives (from the
        // last step): the tasks' derivatives, then the lowest task's multipliers, whose sweep
        // runs backwards behind the threads (and helps them when it catches up).
        let mut first = |steps: &mut Steps<'_, D::Workspace>| -> Result<()> {
            task_models(tasks, running, final_, traj)?;
            if let Some(slack) = slack {
                slack.apply(tasks, x_n, final_)?;
            }
            if let Some(lock) = lock {
                lock.apply(x_n, final_);
            }
            // Without a constraint (no final residual above, or singular normal equations)
            // the lowest task keeps Gauss-Newton, and the second derivatives are not needed.
            if let Some(lag) = lagrangian.as_deref_mut() {
                let low = tasks.len() - 1;
                // SAFETY: step i's Jacobians are read only once `wait_for(i)` says it is done.
                let mut jacobians = |i| steps.wait_for(i).then(|| unsafe { (fx.done(i), fu.done(i)) });
                lag.active = lag.multipliers(tasks, x_n, n, &mut jacobians, running[low].as_deref(), &final_[low])?;
            }
            Ok(())
        };
        workers.for_each_step_after(&mut first, n, &|_, slot, i| {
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
        if let Some(lag) = self.lagrangian.as_mut().filter(|l| l.active) {
            lag.differentiate(workers, &problem.dynamics, traj, &self.fx, &self.fu)?;
        }
        Ok(())
    }

    /// Task `k`'s running models again along `traj` (the one-sided hold changed,
    /// [`crate::tasks::Task::hold_against`]); the dynamics', the other tasks' and the final
    /// models (which the slack and the lock may have adjusted) stay.
    pub(crate) fn recompute_running<D: DiscreteDynamics>(
        &mut self,
        problem: &mut Problem<D>,
        k: usize,
        traj: &Trajectory,
    ) -> Result<()> {
        let Some(models) = self.running[k].as_deref_mut() else { return Ok(()) };
        running_models(k, problem.tasks[k].as_mut(), models, traj)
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

/// Every task's running and final models along `traj`, into `running` and `final_`.
fn task_models(
    tasks: &mut [Box<dyn Task>],
    running: &mut [Option<Vec<Quadratic>>],
    final_: &mut [Quadratic],
    traj: &Trajectory,
) -> Result<()> {
    for (k, task) in tasks.iter_mut().enumerate() {
        task_model(k, task.as_mut(), running[k].as_deref_mut(), &mut final_[k], traj)?;
    }
    Ok(())
}

/// Task `k`'s running models (if it has them) and final model along `traj`.
fn task_model(
    k: usize,
    task: &mut dyn Task,
    running: Option<&mut [Quadratic]>,
    q: &mut Quadratic,
    traj: &Trajectory,
) -> Result<()> {
    if let Some(models) = running {
        running_models(k, task, models, traj)?;
    }
    q.clear();
    if task.timing().final_() {
        let n = traj.controls.len();
        task.add_final_derivatives(traj.states[n].as_slice(), 1.0, q)?;
        if !quadratic_finite(q) {
            return Err(not_finite(&format!("the final-cost derivatives of task {} ('{}')", k + 1, task.name()), n));
        }
    }
    Ok(())
}

/// Task `k`'s running models along `traj`.
fn running_models(k: usize, task: &mut dyn Task, models: &mut [Quadratic], traj: &Trajectory) -> Result<()> {
    for (i, q) in models.iter_mut().enumerate() {
        q.clear();
        task.add_running_derivatives(i, traj.states[i].as_slice(), traj.controls[i].as_slice(), 1.0, q)?;
        if !quadratic_finite(q) {
            return Err(not_finite(&format!("the running-cost derivatives of task {} ('{}')", k + 1, task.name()), i));
        }
    }
    Ok(())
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
