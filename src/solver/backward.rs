//! The interface between the outer loop (Algorithm 2) and a backward pass: what a pass is
//! given (the linearization and each task's regularization), what it writes (the policy) and
//! what it reports (per-task predictions, and one typed outcome).
//!
//! The trait is sealed: the three passes of this crate ([`super::Hierarchical`],
//! [`super::Riccati`], [`super::DenseCascade`]) are the ones a [`super::Solver`] runs.

use super::linearize::Linearization;
use super::settings::Settings;
use super::trajectory::Policy;
use crate::dynamics::DiscreteDynamics;
use crate::error::Result;
use crate::problem::Problem;
use nalgebra::DVector;

/// How a backward pass ended, when it did not fail outright.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackwardOutcome {
    /// A policy was written.
    Solved,
    /// The curvature of `task` (0-based, in priority order) was not positive on the directions
    /// it must use, at time step `step`: the model is not convex there. The outer loop raises
    /// the regularization and runs the pass again.
    NotPositive {
        /// The task, 0-based.
        task: usize,
        /// The time step.
        step: usize,
    },
}

/// A backward pass a [`super::Solver`] can run: HDDP's hierarchical pass, iLQR's Riccati
/// recursion or the dense POC cascade. Sealed; see the module docs.
pub trait BackwardPass: sealed::Pass {}

impl<T: sealed::Pass> BackwardPass for T {}

pub(crate) mod sealed {
    use super::*;

    /// The methods of [`super::BackwardPass`], out of reach of other crates: their arguments
    /// are crate-private types, which no other crate can build, so it can neither implement
    /// the trait nor call these methods (hence `private_interfaces` is allowed).
    #[allow(private_interfaces)]
    pub trait Pass: Sized {
        /// Whether the pass adds the lowest task's Lagrangian curvature
        /// (`Settings::lagrangian_curvature`; HDDP's pass only).
        const LAGRANGIAN: bool = false;

        /// The pass's buffers for `problem`, or an error if the pass cannot solve it.
        fn for_problem<D: DiscreteDynamics>(problem: &Problem<D>) -> Result<Self>;

        /// Writes the policy of the current linearization.
        fn run(
            &mut self,
            lin: &Linearization,
            reg: &[TaskPass],
            settings: &Settings,
            policy: &mut Policy,
        ) -> Result<BackwardOutcome>;

        /// Per-task predictions of the last solved pass.
        fn stats(&self) -> &[TaskStats];

        /// The one-sided task's index and, per step `0..N` then at `x_N`, the direction its
        /// tasks below push the state in the last pass ([`crate::tasks::Task::set_push`]);
        /// `None`: the pass does not say (HDDP's pass alone does).
        fn pushes(&self) -> Option<(usize, &[DVector<f64>])> {
            None
        }
    }
}

/// What one pass does for one task: its Levenberg `lambda` and damping `mu` (section IV.A),
/// and the `pull` of its own gradient, in `[0, 1]`: 1 for a task still to be solved; less for
/// a task already within its absolute tolerance, which is a constraint to keep rather than an
/// objective to chase. With pull `s` the task's step is `-H^-1 P^T (s Q_u + Q_uu a)`: it still
/// keeps its model where the tasks above it leave it (the `Q_uu a` part), but moves its own
/// cost only part of the way (0: not at all). Its feedback and null space are unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct TaskPass {
    pub lambda: f64,
    pub mu: f64,
    pub pull: f64,
}

impl Default for TaskPass {
    fn default() -> Self {
        TaskPass { lambda: 0.0, mu: 0.0, pull: 1.0 }
    }
}

/// Default of `Settings::hold_level`: the fraction of the absolute tolerance that a task
/// within its tolerance is brought back to: below it the task holds (pull 0); above it, its
/// pull takes its Gauss-Newton model there, `(1 - s)^2 c = level tol`.
pub(crate) const HOLD_LEVEL: f64 = 0.25;

/// The pull of a task of cost `cost` (see [`TaskPass`]): 1 unless `settings.hold_satisfied`
/// and the task is within `settings.tol_abs`; then 0 below `settings.hold_level` of the
/// tolerance, and the pull to that level above it.
pub(crate) fn pull(cost: f64, settings: &Settings) -> f64 {
    let tol = settings.tol_abs;
    if !settings.hold_satisfied || !(cost < tol) {
        1.0
    } else {
        pull_to(cost, settings.hold_level * tol)
    }
}

/// The pull that takes a Gauss-Newton model of cost `cost` to `aim` (0 if already there):
/// `(1 - s)^2 cost = aim`.
pub(crate) fn pull_to(cost: f64, aim: f64) -> f64 {
    if cost <= aim {
        0.0
    } else {
        1.0 - (aim / cost).sqrt()
    }
}

/// Per-task outcome of one backward pass.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct TaskStats {
    /// Predicted change of the task's cost along its own full step: linear part.
    pub dv_linear: f64,
    /// ... and quadratic part (the change for step size `nu` is `nu dv_linear + nu^2 dv_quadratic / 2`).
    pub dv_quadratic: f64,
    /// Largest rank the task used over the horizon.
    pub max_rank: usize,
}
