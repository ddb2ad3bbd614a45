//! The lexicographic line search (section IV.B): one step size per task, chosen from the
//! highest priority down. Task `k` tries `nu = 1, beta, beta^2, ...` and keeps the first step
//! that decreases its own cost by an Armijo fraction of the predicted decrease while leaving
//! every higher task `j` no worse than `max(its cost before this step, its cost at the start of
//! the iteration, tol_abs)` ([`higher_bound`], up to [`COST_ROUNDOFF`]). So a lower task never
//! leaves a higher one worse than it was when the iteration began (it may give back part of the
//! gain the higher task made within the iteration: without that margin, the second-order error
//! a lower step causes would block every lower step), never adds to a loss that steps of tasks
//! above it caused, and only uses the margin of a higher task already below its tolerance.

use super::backward::TaskStats;
use super::settings::Settings;
use super::trajectory::{rollout, task_costs, Policy, Rollout, Trajectory};
use crate::dynamics::DiscreteDynamics;
use crate::error::Result;
use crate::problem::Problem;
use nalgebra::DVector;

/// Buffers and outcome of one line search.
pub(crate) struct LineSearch {
    pub steps: Vec<f64>,
    pub costs: Vec<f64>,
    pub after_task: Vec<Vec<f64>>,
    pub rollouts: usize,
    /// How many of them diverged.
    pub diverged: usize,
    pub trial: Trajectory,
    pub best: Trajectory,
    trial_costs: Vec<f64>,
    dx: DVector<f64>,
}

/// Predicted decrease of a task for step size `nu` (positive when the model improves).
pub(crate) fn predicted_decrease(stats: &TaskStats, nu: f64) -> f64 {
    -(nu * stats.dv_linear + 0.5 * nu * nu * stats.dv_quadratic)
}

impl LineSearch {
    pub(crate) fn new(tasks: usize, nx: usize, nu: usize, horizon: usize) -> Self {
        LineSearch {
            steps: vec![0.0; tasks],
            costs: vec![0.0; tasks],
            after_task: vec![vec![0.0; tasks]; tasks],
            rollouts: 0,
            diverged: 0,
            trial: Trajectory::zeros(nx, nu, horizon),
            best: Trajectory::zeros(nx, nu, horizon),
            trial_costs: vec![0.0; tasks],
            dx: DVector::zeros(nx),
        }
    }

    /// Chooses the step sizes around `nominal` (costs `nominal_costs`). On return `best` holds
    /// the accepted trajectory and `costs` its task costs (the nominal ones if no step was taken).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn run<D: DiscreteDynamics>(
        &mut self,
        problem: &mut Problem<D>,
        ws: &mut D::Workspace,
        nominal: &Trajectory,
        nominal_costs: &[f64],
        policy: &Policy,
        stats: &[TaskStats],
        settings: &Settings,
    ) -> Result<()> {
        let tasks = nominal_costs.len();
        self.steps.fill(0.0);
        self.costs.copy_from_slice(nominal_costs);
        self.rollouts = 0;
        self.diverged = 0;
        let mut have_best = false;
        for k in 0..tasks {
            let full = predicted_decrease(&stats[k], 1.0);
            if full > negligible(self.costs[k]) {
                let mut nu = 1.0;
                while nu >= settings.step_min {
                    self.steps[k] = nu;
                    self.rollouts += 1;
                    let outcome = rollout(
                        problem,
                        ws,
                        nominal,
                        Some((policy, &self.steps)),
                        settings.state_bound,
                        &mut self.dx,
                        &mut self.trial,
                    )?;
                    if let Rollout::Diverged(_) = outcome {
                        self.diverged += 1;
                    }
                    if outcome == Rollout::Finite {
                        task_costs(&mut problem.tasks, &self.trial, &mut self.trial_costs)?;
                        let own = self.trial_costs[k]
                            <= self.costs[k] - settings.armijo * predicted_decrease(&stats[k], nu)
                            && self.trial_costs[k] < self.costs[k];
                        let higher = (0..k).all(|j| {
                            self.trial_costs[j] <= higher_bound(self.costs[j], nominal_costs[j], settings.tol_abs)
                        });
                        if own && higher {
                            self.costs.copy_from_slice(&self.trial_costs);
                            std::mem::swap(&mut self.trial, &mut self.best);
                            have_best = true;
                            break;
                        }
                    }
                    nu *= settings.step_beta;
                }
                if nu < settings.step_min {
                    self.steps[k] = 0.0;
                }
            }
            self.after_task[k].copy_from_slice(&self.costs);
        }
        // `best` is the rollout of the last accepted step, which includes every step size chosen.
        if !have_best {
            self.best.copy_from(nominal);
        }
        Ok(())
    }
}

/// Relative change of a cost that round-off in its evaluation can explain. A rollout's states
/// can be orders of magnitude larger than a task's residual, which then loses digits to
/// cancellation; 1e-9 covers that with room, and is far below any change the tolerances see.
pub const COST_ROUNDOFF: f64 = 1e-9;

/// The most a higher task may cost after a lower task's step: no more than before that step,
/// than at the start of the iteration, or than its absolute tolerance (up to round-off).
pub fn higher_bound(before: f64, nominal: f64, tol_abs: f64) -> f64 {
    before.max(nominal).max(tol_abs) * (1.0 + COST_ROUNDOFF)
}

/// A predicted decrease below this is round-off, not progress.
pub(crate) fn negligible(cost: f64) -> f64 {
    1e-14 * cost.abs().max(f64::MIN_POSITIVE)
}
