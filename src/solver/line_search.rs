//! The lexicographic line search (section IV.B), with restorations.
//!
//! Two ways to choose step sizes ([`LineSearchKind`]):
//!
//! - **Sequential** (the paper's): one step size per task, from the highest priority down;
//!   each task's step is applied around the last accepted trajectory with the pass's gains,
//!   which is the paper's policy with the steps summed (see [`Law`]). Task `k` tries
//!   `nu = 1, beta, beta^2, ...` and keeps the first trial that decreases its own cost by an
//!   Armijo fraction of the predicted decrease while every higher task `j` stays within
//!   [`higher_bound`].
//! - **Joint**: every task at one step size `alpha`, the whole hierarchy's step, whose parts
//!   were computed to be taken together; the trial is judged lexicographically against the
//!   nominal (the first task that changed beyond round-off decides, [`Verdict`]), each task's
//!   prediction being its model's change along the whole step ([`ModelChange`]).
//!
//! The default (`Auto`) is sequential while a task above the lowest still moves, joint once
//! they have all settled (within tolerance, or changing less than `tol_rel`): sequential steps
//! let the top tasks converge fast from far away; near the optimum, the lowest task's step is
//! only consistent with the higher tasks' steps taken with it.
//!
//! **Restoration.** A lower task's step lies in the null space of the higher tasks' models, so
//! it changes them only at second order (the curvature of kinematics and dynamics), but with
//! the large steps of a lower task far from its optimum, that is enough to break a bound of
//! `1e-8 m^2`. Backtracking alone would then shrink the step until the error fits: first-order
//! progress (the Maratos effect of SQP methods). Instead, a trial that breaks a higher task's
//! bound is restored before it is judged, up to `settings.corrections` times: a linearization
//! at the trial and a backward pass in which the higher tasks pull back towards their optimum
//! while the lower ones hold, applied in full around the trial (one more rollout and one more
//! pass: the second-order correction of SQP, by the same machinery as a step).
//!
//! The bound a higher task must keep ([`higher_bound`]) is its cost before the step, or
//! within `tol_abs` of the lowest cost it has had in this solve: a task is a constraint to keep
//! within its tolerance of its optimum, as in the cascade (3) with the paper's tolerance.

use super::backward::{pull, pull_to, BackwardOutcome, BackwardPass, TaskPass, TaskStats};
use super::linearize::Linearization;
use super::parallel::Workers;
use super::settings::{LineSearchKind, Settings};
use super::trajectory::{rollout, task_costs, Law, Policy, Rollout, Trajectory};
use crate::dynamics::DiscreteDynamics;
use crate::error::Result;
use crate::problem::Problem;
use nalgebra::DVector;

/// Buffers and outcome of one line search.
pub(crate) struct LineSearch {
    /// Step size chosen for each task (0: no step).
    pub steps: Vec<f64>,
    /// Task costs of `best`.
    pub costs: Vec<f64>,
    /// `after_task[k]`: every task's cost once tasks `0..=k` chose their steps.
    pub after_task: Vec<Vec<f64>>,
    /// Forward simulations run (trials and restorations), and how many of them diverged.
    pub count: Rollouts,
    /// A trial (also the buffer of [`super::Solver::forward_pass`]).
    pub trial: Trajectory,
    /// The accepted trajectory.
    pub best: Trajectory,
    corrected: Trajectory,
    trial_costs: Vec<f64>,
    corrected_costs: Vec<f64>,
    trial_steps: Vec<f64>,
    /// Step size 1 for every task: a restoration is applied in full.
    full_steps: Vec<f64>,
    restoration: Restoration,
    model: ModelChange,
    dx: DVector<f64>,
}

/// Forward simulations of one line search.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Rollouts {
    pub run: usize,
    pub diverged: usize,
}

/// Predicted decrease of a task for step size `nu` (positive when the model improves).
pub(crate) fn predicted_decrease(stats: &TaskStats, nu: f64) -> f64 {
    -(nu * stats.dv_linear + 0.5 * nu * nu * stats.dv_quadratic)
}

/// The borrowed state one line search works on.
pub(crate) struct Around<'a, B> {
    pub backward: &'a mut B,
    pub lin: &'a Linearization,
    pub nominal: &'a Trajectory,
    pub nominal_costs: &'a [f64],
    /// The lowest cost each task has had in this solve: its optimum so far.
    pub lowest: &'a [f64],
    pub policy: &'a Policy,
    pub reg: &'a [TaskPass],
    /// Whether every task above the lowest is within its tolerance or has stopped improving
    /// (the joint search's phase under [`LineSearchKind::Auto`]).
    pub settled: bool,
}

/// A linearization and a policy at a trial trajectory, for its restoration.
struct Restoration {
    lin: Linearization,
    policy: Policy,
    reg: Vec<TaskPass>,
}

/// Rolls `law` out around `reference` into `out`, and its task costs into `costs`; `false`
/// (counted as diverged) if the rollout diverged.
#[allow(clippy::too_many_arguments)]
fn simulate<D: DiscreteDynamics>(
    problem: &mut Problem<D>,
    ws: &mut D::Workspace,
    reference: &Trajectory,
    law: Law<'_>,
    settings: &Settings,
    dx: &mut DVector<f64>,
    out: &mut Trajectory,
    costs: &mut [f64],
    count: &mut Rollouts,
) -> Result<bool> {
    count.run += 1;
    if rollout(problem, ws, reference, Some(law), settings.state_bound, dx, out)? != Rollout::Finite {
        count.diverged += 1;
        return Ok(false);
    }
    task_costs(&mut problem.tasks, out, costs)?;
    Ok(true)
}

impl LineSearch {
    /// The linear rollout of the whole policy on `lin` (every step size 1, from `dx_0 = 0`):
    /// the deviations the step takes, per step, in the linear model.
    pub(crate) fn linear_step(&mut self, lin: &Linearization, policy: &Policy) -> &Trajectory {
        self.model.rollout(lin, policy);
        &self.model.dz
    }

    pub(crate) fn new<D: DiscreteDynamics>(problem: &Problem<D>, euler_structure: bool) -> Self {
        let (tasks, nx, nu, horizon) =
            (problem.tasks.len(), problem.dynamics.nx(), problem.dynamics.nu(), problem.horizon);
        LineSearch {
            steps: vec![0.0; tasks],
            costs: vec![0.0; tasks],
            after_task: vec![vec![0.0; tasks]; tasks],
            count: Rollouts::default(),
            trial: Trajectory::zeros(nx, nu, horizon),
            best: Trajectory::zeros(nx, nu, horizon),
            corrected: Trajectory::zeros(nx, nu, horizon),
            trial_costs: vec![0.0; tasks],
            corrected_costs: vec![0.0; tasks],
            trial_steps: vec![0.0; tasks],
            full_steps: vec![1.0; tasks],
            restoration: Restoration {
                lin: Linearization::new(problem, euler_structure),
                policy: Policy::zeros(tasks, nx, nu, horizon),
                reg: vec![TaskPass::default(); tasks],
            },
            model: ModelChange::new(tasks, nx, nu, horizon),
            dx: DVector::zeros(nx),
        }
    }

    /// The linearization of the restorations.
    pub(crate) fn restoration_lin(&mut self) -> &mut Linearization {
        &mut self.restoration.lin
    }

    /// Chooses the step sizes. On return `best` holds the accepted trajectory and `costs` its
    /// task costs (the nominal ones if no step was taken).
    pub(crate) fn run<D: DiscreteDynamics, B: BackwardPass>(
        &mut self,
        problem: &mut Problem<D>,
        workers: &mut Workers<D>,
        at: Around<'_, B>,
        stats: &[TaskStats],
        settings: &Settings,
    ) -> Result<()> {
        self.steps.fill(0.0);
        self.costs.copy_from_slice(at.nominal_costs);
        self.best.copy_from(at.nominal);
        self.count = Rollouts::default();
        let joint = match settings.line_search {
            LineSearchKind::Joint => true,
            LineSearchKind::Sequential => false,
            LineSearchKind::Auto => at.settled,
        };
        if joint {
            self.joint(problem, workers, at, stats, settings)
        } else {
            self.sequential(problem, workers, at, stats, settings)
        }
    }

    /// The joint search: every task at one step size `alpha`, the trial judged
    /// lexicographically against the nominal ([`verdict`]); a trial on which a task got worse
    /// is restored first ([`Self::restore`]).
    fn joint<D: DiscreteDynamics, B: BackwardPass>(
        &mut self,
        problem: &mut Problem<D>,
        workers: &mut Workers<D>,
        mut at: Around<'_, B>,
        stats: &[TaskStats],
        settings: &Settings,
    ) -> Result<()> {
        let tasks = at.nominal_costs.len();
        self.model.compute(at.lin, at.policy);
        let mut alpha = 1.0;
        while alpha >= settings.step_min {
            self.trial_steps.fill(alpha);
            let law = Law::policy(at.policy, &self.trial_steps);
            let (dx, trial, costs, count) = (&mut self.dx, &mut self.trial, &mut self.trial_costs, &mut self.count);
            if !simulate(problem, workers.caller_ws(), at.nominal, law, settings, dx, trial, costs, count)? {
                alpha *= settings.step_beta;
                continue;
            }
            let judge = |costs: &[f64], model: &ModelChange| {
                verdict(costs, at.nominal_costs, at.lowest, model, alpha, settings)
            };
            let mut judged = judge(&self.trial_costs, &self.model);
            // Every task above the lowest is restored (the lowest holds); a lone task has
            // none above it, so its trial is only backtracked, as in plain iLQR. A trial that
            // only the lowest task can decide is not restored once the lowest has missed its
            // sufficient decrease ([`hopeless`]), as the sequential search does not restore a
            // trial whose own task has.
            let hopeless = hopeless(&self.trial_costs, at.nominal_costs, &self.model, alpha, settings);
            let mut restored = false;
            for _ in 0..settings.corrections {
                if judged != Verdict::Worse || tasks < 2 || hopeless {
                    break;
                }
                if !self.restore(problem, workers, &mut at, tasks - 2, settings.restore_level, true, settings)? {
                    break;
                }
                restored = true;
                judged = judge(&self.trial_costs, &self.model);
            }
            // The restoration overshot: the higher tasks are back within their bounds but the
            // lowest task lost more than the step gained. The same trial (which the restoration
            // left in `corrected`) is restored again, aiming the tasks near their tolerance at
            // the retry level (`Settings::retry_level`), from the linearization the first
            // restoration made there (so only after exactly one).
            let overshot = restored
                && judged == Verdict::Worse
                && settings.retry_level > 0.0
                && settings.corrections == 1
                && (0..tasks - 1)
                    .all(|k| !above_bound(self.trial_costs[k], at.nominal_costs[k], at.lowest[k], settings));
            if overshot {
                std::mem::swap(&mut self.trial, &mut self.corrected);
                std::mem::swap(&mut self.trial_costs, &mut self.corrected_costs);
                if self.restore(problem, workers, &mut at, tasks - 2, settings.retry_level, false, settings)? {
                    judged = judge(&self.trial_costs, &self.model);
                }
            }
            if judged == Verdict::Better {
                std::mem::swap(&mut self.trial, &mut self.best);
                self.costs.copy_from_slice(&self.trial_costs);
                // A task with nothing to do (as in the sequential search) took no step.
                for k in 0..tasks {
                    let active = predicted_decrease(&stats[k], 1.0) > negligible(at.nominal_costs[k]);
                    self.steps[k] = if active { alpha } else { 0.0 };
                }
                self.after_task.iter_mut().for_each(|row| row.copy_from_slice(&self.costs));
                return Ok(());
            }
            alpha *= settings.step_beta;
        }
        self.after_task.iter_mut().for_each(|row| row.copy_from_slice(at.nominal_costs));
        Ok(())
    }

    /// Restores tasks `0..=j` on the trial: a new linearization there (unless `relinearize` is
    /// false: the restorations' linearization is already at this trial) and a backward pass in
    /// which those tasks pull towards their optimum (with the pull of [`pull`] if within
    /// their tolerance, or towards `level` of it with `level > 0`, as `Settings::restore_level`)
    /// and the tasks below hold (pull 0: they keep their model where the restoration leaves
    /// it), applied in full around the trial. `false` if it failed; on success the trial as it
    /// was, with its costs, is left in `corrected` (`corrected_costs`).
    #[allow(clippy::too_many_arguments)]
    fn restore<D: DiscreteDynamics, B: BackwardPass>(
        &mut self,
        problem: &mut Problem<D>,
        workers: &mut Workers<D>,
        at: &mut Around<'_, B>,
        j: usize,
        level: f64,
        relinearize: bool,
        settings: &Settings,
    ) -> Result<bool> {
        let r = &mut self.restoration;
        if relinearize && r.lin.compute(problem, workers, &self.trial).is_err() {
            return Ok(false);
        }
        for (k, pass) in r.reg.iter_mut().enumerate() {
            let (c, tol) = (self.trial_costs[k], settings.tol_abs);
            let own = match k <= j {
                true if r.lin.full_pull(k) => 1.0,
                // A task near its tolerance, to `restore_level` of the tolerance or of its
                // lowest cost so far, if higher (`Settings::restore_level`).
                true if level > 0.0 && c < NEAR_TOLERANCE * tol => pull_to(c, level * tol.max(at.lowest[k])),
                true => pull(c, settings),
                false => 0.0,
            };
            *pass = TaskPass { pull: own, ..at.reg[k] };
        }
        if at.backward.run(&r.lin, &r.reg, settings, &mut r.policy)? != BackwardOutcome::Solved {
            return Ok(false);
        }
        let law = Law::policy(&r.policy, &self.full_steps);
        let (dx, out, costs, count) = (&mut self.dx, &mut self.corrected, &mut self.corrected_costs, &mut self.count);
        if !simulate(problem, workers.caller_ws(), &self.trial, law, settings, dx, out, costs, count)? {
            return Ok(false);
        }
        std::mem::swap(&mut self.trial, &mut self.corrected);
        std::mem::swap(&mut self.trial_costs, &mut self.corrected_costs);
        Ok(true)
    }

    /// The paper's sequential search: one task after the other, each around the last
    /// accepted trajectory, a trial that breaks a higher bound restored first.
    fn sequential<D: DiscreteDynamics, B: BackwardPass>(
        &mut self,
        problem: &mut Problem<D>,
        workers: &mut Workers<D>,
        mut at: Around<'_, B>,
        stats: &[TaskStats],
        settings: &Settings,
    ) -> Result<()> {
        let tasks = at.nominal_costs.len();
        for k in 0..tasks {
            let full = predicted_decrease(&stats[k], 1.0);
            if full > negligible(self.costs[k]) {
                let mut nu = 1.0;
                while nu >= settings.step_min {
                    if self.trial_step(problem, workers, &mut at, k, nu, &stats[k], settings)? {
                        self.steps[k] = nu;
                        break;
                    }
                    nu *= settings.step_beta;
                }
            }
            self.after_task[k].copy_from_slice(&self.costs);
        }
        Ok(())
    }

    /// One trial of task `k` at step size `nu` around `best`, restored if it needs to be;
    /// `true` (and `best`, `costs` updated) if accepted.
    #[allow(clippy::too_many_arguments)]
    fn trial_step<D: DiscreteDynamics, B: BackwardPass>(
        &mut self,
        problem: &mut Problem<D>,
        workers: &mut Workers<D>,
        at: &mut Around<'_, B>,
        k: usize,
        nu: f64,
        stats: &TaskStats,
        settings: &Settings,
    ) -> Result<bool> {
        let law = Law { feedforward: &at.policy.feedforward[k..=k], steps: &[nu], gains: &at.policy.gains };
        let (dx, trial, costs, count) = (&mut self.dx, &mut self.trial, &mut self.trial_costs, &mut self.count);
        if !simulate(problem, workers.caller_ws(), &self.best, law, settings, dx, trial, costs, count)? {
            return Ok(false);
        }
        let own = |costs: &[f64], before: &[f64]| {
            costs[k] <= before[k] - settings.armijo * predicted_decrease(stats, nu) && costs[k] < before[k]
        };
        let higher = |costs: &[f64], before: &[f64]| {
            (0..k).all(|j| costs[j] <= higher_bound(before[j], at.nominal_costs[j], at.lowest[j], settings.tol_abs))
        };
        if !own(&self.trial_costs, &self.costs) {
            return Ok(false);
        }
        for _ in 0..settings.corrections {
            if higher(&self.trial_costs, &self.costs) {
                break;
            }
            if !self.restore(problem, workers, at, k - 1, settings.restore_level, true, settings)?
                || !own(&self.trial_costs, &self.costs)
            {
                return Ok(false);
            }
        }
        if !higher(&self.trial_costs, &self.costs) {
            return Ok(false);
        }
        std::mem::swap(&mut self.trial, &mut self.best);
        self.costs.copy_from_slice(&self.trial_costs);
        Ok(true)
    }
}

/// How a joint trial compares with the nominal, in priority order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Verdict {
    /// The first task that decided (in priority order, the first to rise beyond its bound or
    /// to decrease significantly) decreased, by an Armijo fraction of its prediction.
    Better,
    /// The first task that decided rose beyond its bound ([`higher_bound`]).
    Worse,
    /// No task decided.
    Unchanged,
}

/// The lexicographic verdict on a joint trial at step size `alpha` with costs `trial`.
fn verdict(
    trial: &[f64],
    nominal: &[f64],
    lowest: &[f64],
    model: &ModelChange,
    alpha: f64,
    settings: &Settings,
) -> Verdict {
    for k in 0..trial.len() {
        let (c, t) = (nominal[k], trial[k]);
        if above_bound(t, c, lowest[k], settings) {
            return Verdict::Worse;
        }
        let predicted = model.decrease(k, alpha);
        if predicted > negligible(c) && t <= c - settings.armijo * predicted && significant(c, t, settings.tol_abs) {
            return Verdict::Better;
        }
    }
    Verdict::Unchanged
}

/// Whether a joint trial is not worth restoring: every task above the lowest is within
/// `tol_abs` at the nominal, so none of them can decide the verdict ([`significant`]), and the
/// lowest task has already missed its Armijo decrease. A restoration holds the lowest task's
/// model (pull 0), so it changes that task only at second order and would rescue the trial
/// only by chance: on the pulled tails of Table I's slow trials (Test 1's trial 62, Test 2's
/// trial 25) it did in 10 of about 2,000 restorations, each of which costs a linearization, a
/// backward pass and a rollout.
fn hopeless(trial: &[f64], nominal: &[f64], model: &ModelChange, alpha: f64, settings: &Settings) -> bool {
    let low = trial.len() - 1;
    nominal[..low].iter().all(|&c| c <= settings.tol_abs)
        && trial[low] > nominal[low] - settings.armijo * model.decrease(low, alpha)
}

/// The change of every task's model along the whole policy's step in the linear model: for
/// step size `alpha`, `alpha linear[k] + alpha^2 quadratic[k] / 2` (the deviations of a linear
/// rollout from `dx_0 = 0` scale with `alpha`).
struct ModelChange {
    linear: Vec<f64>,
    quadratic: Vec<f64>,
    dz: Trajectory,
    dx: DVector<f64>,
    next: DVector<f64>,
    tmp_x: DVector<f64>,
    tmp_u: DVector<f64>,
}

impl ModelChange {
    fn new(tasks: usize, nx: usize, nu: usize, horizon: usize) -> Self {
        ModelChange {
            linear: vec![0.0; tasks],
            quadratic: vec![0.0; tasks],
            dz: Trajectory::zeros(nx, nu, horizon),
            dx: DVector::zeros(nx),
            next: DVector::zeros(nx),
            tmp_x: DVector::zeros(nx),
            tmp_u: DVector::zeros(nu),
        }
    }

    /// Predicted decrease of task `k` at step size `alpha` (positive when the model improves).
    fn decrease(&self, k: usize, alpha: f64) -> f64 {
        -(alpha * self.linear[k] + 0.5 * alpha * alpha * self.quadratic[k])
    }

    /// The linear rollout of the whole policy (every step size 1) and each task's model along it.
    fn compute(&mut self, lin: &Linearization, policy: &Policy) {
        self.rollout(lin, policy);
        let dz = &self.dz;
        let n = dz.controls.len();
        for k in 0..self.linear.len() {
            let (mut l, mut q) = (0.0, 0.0);
            if let Some(running) = &lin.running[k] {
                for (i, m) in running.iter().enumerate() {
                    let (x, u) = (&dz.states[i], &dz.controls[i]);
                    l += m.x.dot(x) + m.u.dot(u);
                    self.tmp_x.gemv(1.0, &m.xx, x, 0.0);
                    self.tmp_u.gemv(1.0, &m.uu, u, 0.0);
                    self.tmp_u.gemv(2.0, &m.ux, x, 1.0);
                    q += x.dot(&self.tmp_x) + u.dot(&self.tmp_u);
                }
            }
            let m = &lin.final_[k];
            l += m.x.dot(&dz.states[n]);
            self.tmp_x.gemv(1.0, &m.xx, &dz.states[n], 0.0);
            q += dz.states[n].dot(&self.tmp_x);
            self.linear[k] = l;
            self.quadratic[k] = q;
        }
    }

    /// The linear rollout of the whole policy (every step size 1, from `dx_0 = 0`) into `dz`.
    fn rollout(&mut self, lin: &Linearization, policy: &Policy) {
        let dz = &mut self.dz;
        self.dx.fill(0.0);
        dz.states[0].fill(0.0);
        for i in 0..dz.controls.len() {
            let u = &mut dz.controls[i];
            u.fill(0.0);
            for ff in &policy.feedforward {
                *u += &ff[i];
            }
            u.gemv(-1.0, &policy.gains[i], &self.dx, 1.0);
            self.next.gemv(1.0, &lin.fx[i], &self.dx, 0.0);
            self.next.gemv(1.0, &lin.fu[i], u, 1.0);
            std::mem::swap(&mut self.dx, &mut self.next);
            dz.states[i + 1].copy_from(&self.dx);
        }
    }
}

/// With `Settings::restore_level`, a restoration aims a task at its level when the task's cost
/// is below this multiple of `tol_abs` (met, or about to be); a task further away is restored
/// with its whole pull, as without the level.
const NEAR_TOLERANCE: f64 = 1e3;

/// Relative change of a cost that round-off in its evaluation can explain. A rollout's states
/// can be orders of magnitude larger than a task's residual, which then loses digits to
/// cancellation; 1e-9 covers that with room, and is far below any change the tolerances see.
pub const COST_ROUNDOFF: f64 = 1e-9;

/// The most a higher task may cost after a lower task's step: no more than before that step
/// or at the start of the iteration (up to round-off), or than the lowest cost it has had in
/// this solve plus its absolute tolerance: a task is a constraint to keep within `tol_abs` of
/// its optimum, as in the cascade (3) with the paper's tolerance (for a task that reaches
/// zero, `tol_abs` itself).
pub fn higher_bound(before: f64, nominal: f64, lowest: f64, tol_abs: f64) -> f64 {
    let slack = if lowest < tol_abs { tol_abs } else { lowest + tol_abs };
    (before.max(nominal) * (1.0 + COST_ROUNDOFF)).max(slack)
}

/// Whether a joint trial's cost `trial` of a task breaks that task's bound ([`higher_bound`]
/// around its nominal cost `nominal`): the task then decides the trial's verdict, worse.
fn above_bound(trial: f64, nominal: f64, lowest: f64, settings: &Settings) -> bool {
    trial > higher_bound(nominal, nominal, lowest, settings.tol_abs)
}

/// Whether a task's decrease from `before` to `after` is progress the tasks below may pay for:
/// more than `tol_abs`, the resolution at which the hierarchy compares a task's costs (a task
/// may rise by as much, [`higher_bound`]). A task within its tolerance therefore never makes
/// progress: it is a constraint to keep, and its changes within the tolerance are free.
fn significant(before: f64, after: f64, tol_abs: f64) -> bool {
    after < before && before - after > tol_abs
}

/// A predicted decrease below this is round-off, not progress.
pub(crate) fn negligible(cost: f64) -> f64 {
    1e-14 * cost.abs().max(f64::MIN_POSITIVE)
}
