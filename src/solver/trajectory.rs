//! Trajectories, the policy of a backward pass, rollouts (the forward pass) and task costs.

use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
use crate::problem::Problem;
use crate::tasks::Task;
use nalgebra::{DMatrix, DVector};

/// States `x_0..x_N` and controls `u_0..u_{N-1}`.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// `N + 1` states.
    pub states: Vec<DVector<f64>>,
    /// `N` controls.
    pub controls: Vec<DVector<f64>>,
}

impl Trajectory {
    pub(crate) fn zeros(nx: usize, nu: usize, horizon: usize) -> Self {
        Trajectory { states: vec![DVector::zeros(nx); horizon + 1], controls: vec![DVector::zeros(nu); horizon] }
    }

    /// Copies `other` (of the same dimensions) without allocating.
    pub(crate) fn copy_from(&mut self, other: &Trajectory) {
        for (a, b) in self.states.iter_mut().zip(&other.states) {
            a.copy_from(b);
        }
        for (a, b) in self.controls.iter_mut().zip(&other.controls) {
            a.copy_from(b);
        }
    }
}

/// The control law of one backward pass (eq. 8 and section IV.B): at step `i`,
/// `u_i = u_bar_i + sum_k nu_k * feedforward[k][i] - gains[i] * (x_i - x_bar_i)`.
#[derive(Clone, Debug)]
pub(crate) struct Policy {
    /// `delta u_hat_i^(k)`: task k's feed-forward contribution, `[k][i]`.
    pub feedforward: Vec<Vec<DVector<f64>>>,
    /// `K_i` of the whole hierarchy.
    pub gains: Vec<DMatrix<f64>>,
}

impl Policy {
    pub(crate) fn zeros(tasks: usize, nx: usize, nu: usize, horizon: usize) -> Self {
        Policy {
            feedforward: vec![vec![DVector::zeros(nu); horizon]; tasks],
            gains: vec![DMatrix::zeros(nu, nx); horizon],
        }
    }
}

/// Why a rollout was abandoned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Rollout {
    /// Every state finite and within bounds.
    Finite,
    /// A state left the bound or became non-finite at this step: the step is rejected.
    Diverged(usize),
}

/// A closed-loop control law around a reference trajectory `(x_ref, u_ref)`:
/// `u_i = u_ref_i + sum_k steps[k] feedforward[k][i] - gains[i] (x_i - x_ref_i)`.
///
/// With the reference at the nominal trajectory, this is the policy of a backward pass with
/// the line search's step sizes (section IV.B). Applied around a trajectory the law itself
/// produced, it adds further feed-forward terms with the same gains: the control is then the
/// same function of the state as one law with the steps summed, so a line search may choose
/// its steps one task at a time, each around the last accepted trajectory.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Law<'a> {
    pub feedforward: &'a [Vec<DVector<f64>>],
    pub steps: &'a [f64],
    pub gains: &'a [DMatrix<f64>],
}

impl<'a> Law<'a> {
    /// The whole policy with one step size per task.
    pub(crate) fn policy(policy: &'a Policy, steps: &'a [f64]) -> Self {
        Law { feedforward: &policy.feedforward, steps, gains: &policy.gains }
    }
}

/// Integrates `law` around `reference` into `out` (feedback on the deviation from the
/// reference states). Without a law, applies `out.controls` open loop.
pub(crate) fn rollout<D: DiscreteDynamics>(
    problem: &Problem<D>,
    ws: &mut D::Workspace,
    reference: &Trajectory,
    law: Option<Law<'_>>,
    state_bound: f64,
    dx: &mut DVector<f64>,
    out: &mut Trajectory,
) -> Result<Rollout> {
    out.states[0].copy_from(&problem.x0);
    for i in 0..problem.horizon {
        if let Some(law) = law {
            dx.copy_from(&out.states[i]);
            *dx -= &reference.states[i];
            let u = &mut out.controls[i];
            u.copy_from(&reference.controls[i]);
            for (ff, &nu) in law.feedforward.iter().zip(law.steps) {
                if nu != 0.0 {
                    u.axpy(nu, &ff[i], 1.0);
                }
            }
            u.gemv(-1.0, &law.gains[i], dx, 1.0);
        }
        if let Some(bounds) = &problem.bounds {
            bounds.clamp(&mut out.controls[i]);
        }
        let (head, tail) = out.states.split_at_mut(i + 1);
        match problem.dynamics.step(ws, head[i].as_slice(), out.controls[i].as_slice(), tail[0].as_mut_slice()) {
            Ok(()) => {}
            Err(Error::NonFinite { .. }) => return Ok(Rollout::Diverged(i)),
            Err(e) => return Err(e),
        }
        if tail[0].iter().any(|v| !(v.abs() <= state_bound)) {
            return Ok(Rollout::Diverged(i + 1));
        }
    }
    Ok(Rollout::Finite)
}

/// `G^(k)(X, U)` of every task (eq. 2) into `out`; non-finite costs are reported as infinite.
pub(crate) fn task_costs(tasks: &mut [Box<dyn Task>], traj: &Trajectory, out: &mut [f64]) -> Result<()> {
    for (task, cost) in tasks.iter_mut().zip(out.iter_mut()) {
        *cost = task_cost(task.as_mut(), traj)?;
    }
    Ok(())
}

fn task_cost(task: &mut dyn Task, traj: &Trajectory) -> Result<f64> {
    let timing = task.timing();
    let mut total = 0.0;
    if timing.running() {
        for (i, (x, u)) in traj.states.iter().zip(&traj.controls).enumerate() {
            total += task.running_cost(i, x.as_slice(), u.as_slice())?;
        }
    }
    if timing.final_() {
        total += task.final_cost(traj.states[traj.controls.len()].as_slice())?;
    }
    Ok(if total.is_finite() { total } else { f64::INFINITY })
}
