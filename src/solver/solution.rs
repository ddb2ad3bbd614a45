//! What a solve returns: the trajectory, the feedback gains, the per-task costs, why it stopped,
//! and a per-iteration log.

use super::trajectory::Trajectory;
use nalgebra::DMatrix;
use std::time::Duration;

/// Why a solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Every task met its absolute or relative tolerance.
    Converged,
    /// The iteration limit was reached first.
    IterationLimit,
    /// No task could be improved even at the largest regularization.
    NoProgress,
    /// Every forward simulation of the last line search left the state bound or became
    /// non-finite, even at the largest regularization.
    Diverged,
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Status::Converged => "converged",
            Status::IterationLimit => "iteration limit",
            Status::NoProgress => "no progress",
            Status::Diverged => "diverged",
        })
    }
}

/// Wall time of the phases of one iteration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseTimes {
    /// Dynamics Jacobians and task models along the trajectory.
    pub linearize: Duration,
    /// The backward pass.
    pub backward: Duration,
    /// The line search (its rollouts).
    pub line_search: Duration,
}

/// One backward pass and its line search.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationLog {
    /// 1-based index of this backward pass.
    pub iteration: usize,
    /// Whether the new trajectory was accepted (some task improved).
    pub accepted: bool,
    /// Task costs at the start of the iteration.
    pub costs_before: Vec<f64>,
    /// Task costs after the line search (equal to `costs_before` when rejected).
    pub costs: Vec<f64>,
    /// `after_task[k]`: every task's cost once the step sizes of tasks `1..=k` were chosen.
    pub after_task: Vec<Vec<f64>>,
    /// Step size `nu^(k)` chosen for each task (0: its step was not taken).
    pub steps: Vec<f64>,
    /// Levenberg parameter of each task in this pass.
    pub lambda: Vec<f64>,
    /// Pseudoinverse damping of each task in this pass.
    pub mu: Vec<f64>,
    /// Predicted decrease of each task for its full step (from the quadratic model).
    pub predicted: Vec<f64>,
    /// Number of forward simulations of the line search.
    pub rollouts: usize,
    /// Wall time of the iteration (linearization, backward pass, line search).
    pub time: Duration,
    /// Where that time went.
    pub phases: PhaseTimes,
    /// Whether the final-state lock replaced the settled final tasks in this iteration's
    /// backward pass (`Settings::lock_final_state`).
    pub locked: bool,
    /// Whether the final pull (`Settings::final_pull`) stood in for the final tasks in this
    /// iteration: its costs are then the pull's hierarchy's (the target's, idle tasks' zero).
    pub pulled: bool,
    /// In a pulled iteration, the round of the target's descent (`Settings::pull_descent`) it
    /// belongs to: 0 until the first converged pull, then one more per move of the target.
    pub descent_round: usize,
    /// The problem's own tasks' costs after the line search: `costs`, except in a pulled
    /// iteration, where the pulled tasks have their own costs at the new final state (what a
    /// plot of the tasks' convergence needs).
    pub task_costs: Vec<f64>,
    /// The weight of the lowest task's Lagrangian curvature in this iteration's backward pass
    /// (`Settings::lagrangian_curvature`): the trust carried from the iterations before (at most 1,
    /// halved after a short step of the lowest task), halved where it left the task's model indefinite,
    /// 0 for Gauss-Newton.
    pub curvature: f64,
    /// How many times this iteration's backward pass was solved again because its step took
    /// a joint that the one-sided hold freed past its limit (`Task::hold_against`; at most 3).
    pub holds_again: usize,
}

impl IterationLog {
    /// An entry for `tasks` tasks, all zero.
    pub(crate) fn zeros(tasks: usize) -> Self {
        IterationLog {
            iteration: 0,
            accepted: false,
            costs_before: vec![0.0; tasks],
            costs: vec![0.0; tasks],
            after_task: vec![vec![0.0; tasks]; tasks],
            steps: vec![0.0; tasks],
            lambda: vec![0.0; tasks],
            mu: vec![0.0; tasks],
            predicted: vec![0.0; tasks],
            rollouts: 0,
            time: Duration::ZERO,
            phases: PhaseTimes::default(),
            locked: false,
            pulled: false,
            descent_round: 0,
            task_costs: vec![0.0; tasks],
            curvature: 0.0,
            holds_again: 0,
        }
    }
}

/// The result of a solve.
#[derive(Clone, Debug)]
pub struct Solution {
    /// Why the solve stopped.
    pub status: Status,
    /// The optimised states and controls.
    pub trajectory: Trajectory,
    /// Feedback gains `K_i` of the last accepted backward pass: near the trajectory, apply
    /// `u_i = u_bar_i - K_i (x_i - x_bar_i)`.
    pub gains: Vec<DMatrix<f64>>,
    /// Final cost of each task, in priority order.
    pub costs: Vec<f64>,
    /// Task names, in priority order.
    pub task_names: Vec<String>,
    /// Backward passes run (accepted or not).
    pub iterations: usize,
    /// One entry per backward pass.
    pub log: Vec<IterationLog>,
    /// Wall time of the whole solve.
    pub solve_time: Duration,
}

impl Solution {
    /// Mean wall time per backward pass.
    pub fn time_per_iteration(&self) -> Duration {
        self.solve_time / self.iterations.max(1) as u32
    }
}
