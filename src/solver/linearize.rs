//! Problem approximation (phase 1 of an iteration): dynamics Jacobians and the quadratic
//! model of every task along the nominal trajectory.

use super::final_lock::FinalLock;
use super::lagrangian::{Differences, Lagrangian};
use super::parallel::{lock, Slot, Workers};
use super::slack::Slack;
use super::trajectory::Trajectory;
use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
use crate::problem::Problem;
use crate::tasks::Quadratic;
use nalgebra::{DMatrix, DVector};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The Jacobian buffers, shared by the threads of a linearization, each step written by the
/// one thread that claimed it.
struct Jacobians {
    fx: *mut DMatrix<f64>,
    fu: *mut DMatrix<f64>,
}

// SAFETY: the threads write disjoint elements (one claim per step, see `compute`).
unsafe impl Sync for Jacobians {}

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
    /// The lowest task's Lagrangian curvature (`Settings::lagrangian_curvature`), and the
    /// scratch of its differences, one per thread (empty without it).
    pub(crate) lagrangian: Option<Lagrangian>,
    pub(crate) differences: Vec<Mutex<Differences>>,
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
            slack: None,
            lock: None,
            lagrangian: None,
            differences: Vec::new(),
            du_box: problem.bounds.as_ref().map(|_| (vec![DVector::zeros(nu); n], vec![DVector::zeros(nu); n])),
        }
    }

    /// Evaluates every derivative at `traj`, the dynamics' on `workers`' threads; a
    /// non-finite derivative is an error naming its source and step (it would otherwise pass
    /// for a missing curvature). The first error by step is returned, whatever the threads.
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
        for slot in &workers.slots {
            lock(slot).error = None;
        }
        // Steps are claimed one at a time from `next`, each exactly once.
        let next = AtomicUsize::new(0);
        let jacobians = &Jacobians { fx: self.fx.as_mut_ptr(), fu: self.fu.as_mut_ptr() };
        let dynamics = &problem.dynamics;
        workers.run(&|t| {
            let mut slot = lock(&workers.slots[t]);
            let Slot { ws, x_next, error } = &mut *slot;
            loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    return;
                }
                // SAFETY: `i < n` indexes `fx` and `fu` (both of length n, borrowed mutably by
                // `compute` for the whole fork-join), and the counter hands out each `i` once.
                let (fx, fu) = unsafe { (&mut *jacobians.fx.add(i), &mut *jacobians.fu.add(i)) };
                let (x, u) = (traj.states[i].as_slice(), traj.controls[i].as_slice());
                let outcome = dynamics.derivatives(ws, x, u, x_next, fx, fu).and_then(|()| {
                    if finite(fx) && finite(fu) {
                        Ok(())
                    } else {
                        Err(not_finite("the dynamics Jacobians", i))
                    }
                });
                // A thread's steps increase, so its first error is its earliest; the others
                // go on, so every earlier step is linearized by someone.
                if let Err(e) = outcome {
                    *error = Some((i, e));
                    return;
                }
            }
        });
        first_error(workers)?;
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
                differentiate_on(workers, &problem.dynamics, traj, lag.second_mut(), &self.differences)?;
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

/// The error of the earliest step that failed on any of `workers`' threads, whatever the
/// threads (each thread's steps increase, so its first error is its earliest).
fn first_error<D: DiscreteDynamics>(workers: &Workers<D>) -> Result<()> {
    let mut first: Option<(usize, Error)> = None;
    for slot in &workers.slots {
        if let Some((i, e)) = lock(slot).error.take() {
            if first.as_ref().is_none_or(|(j, _)| i < *j) {
                first = Some((i, e));
            }
        }
    }
    first.map_or(Ok(()), |(_, e)| Err(e))
}

/// The second derivatives of every step on `workers`' threads, each step claimed once and
/// written by the thread that claimed it, each thread with its own scratch.
fn differentiate_on<D: DiscreteDynamics>(
    workers: &Workers<D>,
    dynamics: &D,
    traj: &Trajectory,
    second: &mut [Vec<DMatrix<f64>>],
    scratch: &[Mutex<Differences>],
) -> Result<()> {
    for slot in &workers.slots {
        lock(slot).error = None;
    }
    let n = second.len();
    let next = AtomicUsize::new(0);
    let second = &Steps(second.as_mut_ptr());
    workers.run(&|t| {
        let mut slot = lock(&workers.slots[t]);
        let mut differences = lock(&scratch[t]);
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                return;
            }
            // SAFETY: `i < n` indexes `second` (borrowed mutably for the whole fork-join), and
            // the counter hands out each `i` once.
            let out = unsafe { &mut *second.0.add(i) };
            if let Err(e) = differences.step(dynamics, &mut slot.ws, &traj.states[i], &traj.controls[i], out) {
                slot.error = Some((i, e));
                return;
            }
        }
    });
    first_error(workers)
}

/// The second derivatives' per-step buffers, shared by the threads of a linearization.
struct Steps(*mut Vec<DMatrix<f64>>);

// SAFETY: the threads write disjoint steps (one claim per step, see `differentiate_on`).
unsafe impl Sync for Steps {}

fn not_finite(what: &str, step: usize) -> Error {
    Error::Numerical {
        what: "linearization".into(),
        message: format!(
            "{what} at step {step} are not finite (NaN or infinite); check the model and the task's derivatives there"
        ),
    }
}
