//! The outer loop of Algorithm 2, shared by HDDP, weighted iLQR and dense POC: approximate,
//! run a backward pass, line search, update the per-task regularization, test convergence.

use super::backward::{pull, BackwardOutcome, BackwardPass, TaskPass, TaskStats};
use super::final_lock::{any_unmet, FinalLock};
use super::final_pull::{FinalPull, PullState, Round};
use super::lagrangian::Lagrangian;
use super::line_search::{negligible, predicted_decrease, Around, LineSearch};
use super::linearize::Linearization;
use super::parallel::Workers;
use super::settings::Settings;
use super::slack::Slack;
use super::solution::{IterationLog, PhaseTimes, Solution, Status};
use super::trajectory::{rollout, task_costs, Law, Policy, Rollout, Trajectory};
use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
use crate::problem::Problem;
use nalgebra::DVector;
use std::time::Instant;

/// Log entries allocated up front (an iteration beyond them allocates its entry).
const LOG_PREALLOCATED: usize = 1024;

/// Regularization small enough for the predicted decrease to measure stationarity.
const TRUSTED_REGULARIZATION: f64 = 1e-6;

/// How many times a backward pass halves the lowest task's Lagrangian curvature before it
/// falls back to Gauss-Newton (`Settings::lagrangian_curvature`).
const CURVATURE_HALVINGS: usize = 4;

/// The most passes solved again in one iteration to make the one-sided hold agree with the
/// step ([`Solver::hold_consistently`]); the freed set only shrinks over them.
const HOLD_ROUNDS: usize = 3;

/// The lowest task's Lagrangian curvature carries its weight from one iteration to the next as
/// a trust in its model: after an accepted iteration in which the lowest task's step was
/// shorter than this (its model promised far more than the line search found), the next
/// linearization starts from half the weight that iteration used (or fell back to Gauss-Newton
/// from), after a longer step from twice it (up to 1), after one in which the lowest task took
/// no step from the same; from 1 at a solve's start, after a restart of the hierarchy (the pull
/// began, ended or moved its target; the lock was set) and after an iteration without the
/// curvature. (A rejected iteration keeps its linearization, and its weight, for the next pass.)
/// Measured on Table I's 100 trials per test against a weight of 1 at every
/// linearization: the full curvature left the pulled models barely positive on their range,
/// and their steps were cut to 1/256-1/128 for several iterations in a row (nominal Test 2:
/// iterations 9-16, 10-13 rollouts each); with the carried weight Tests 1 and 2 end at efforts
/// 0.3% lower on average (up to 3.3% in a trial, the reaches unchanged), Test 1's first 10
/// trials within 1% of their IPOPT references in 7 instead of 2, and Test 3 converges in 20.2
/// iterations instead of 22.8 (largest 67 instead of 158). A threshold of 0.25 took Tests 1
/// and 2 to 46.6 and 51.2 iterations (largest 133 and 152); 0.05 kept a third of the efforts'
/// gain, a floor of `2^-CURVATURE_HALVINGS` under the halved weight half of Test 2's, and
/// keeping the weight after steps of 0.1-0.5 (doubling it only after longer ones) took Tests 1
/// and 2 to 45.9 and 51.0 iterations.
const CURVATURE_SHORT_STEP: f64 = 0.1;

/// The final pull's target raises its regularization after an accepted step shorter than
/// `TARGET_STEP_RAISE` and keeps it after one shorter than `TARGET_STEP_RELAX` (Crocoddyl's
/// rule, after its `th_stepInc` and `th_stepDec`): a target on the final velocities (the
/// at-rest ending) crept at steps of 1/128 once its regularization had halved to zero, each
/// undamped step putting the whole deceleration on the last controls.
const TARGET_STEP_RAISE: f64 = 0.1;
const TARGET_STEP_RELAX: f64 = 0.5;

/// Tassa et al.'s (2012) multiplicative schedule for one regularization parameter.
#[derive(Clone, Copy, Debug)]
struct Schedule {
    value: f64,
    factor: f64,
    /// The smallest value the schedule may reach.
    floor: f64,
}

impl Schedule {
    fn new(value: f64, floor: f64) -> Self {
        Schedule { value: value.max(floor), factor: 1.0, floor }
    }

    fn increase(&mut self, s: &Settings) {
        self.factor = s.reg_factor.max(self.factor * s.reg_factor);
        self.value = (self.value * self.factor).max(s.reg_min).min(s.reg_max);
    }

    fn decrease(&mut self, s: &Settings) {
        self.factor = (1.0 / s.reg_factor).min(self.factor / s.reg_factor);
        self.value *= self.factor;
        if self.value < s.reg_min {
            self.value = 0.0;
        }
        self.value = self.value.max(self.floor);
    }
}

/// A solver of prioritized optimal control: the outer loop of Algorithm 2 around the backward
/// pass `B` ([`super::Hddp`], [`super::Ilqr`] and [`super::DensePoc`] are its three kinds).
///
/// It owns the problem, the settings and every buffer of a solve, allocated once in
/// [`Solver::new`]: iterations allocate nothing, and a solver can solve again (after
/// [`Solver::problem_mut`] changed the initial controls, say) with the same buffers.
pub struct Solver<D: DiscreteDynamics, B: BackwardPass> {
    problem: Problem<D>,
    settings: Settings,
    pub(crate) backward: B,
    /// The threads of the linearization; its caller's workspace serves the rollouts too.
    workers: Workers<D>,
    nominal: Trajectory,
    costs: Vec<f64>,
    lin: Linearization,
    /// The final pull (`Settings::final_pull`), if the hierarchy has one.
    pull: Option<FinalPull>,
    policy: Policy,
    gains: Vec<nalgebra::DMatrix<f64>>,
    search: LineSearch,
    /// Whether the tasks above the lowest have settled (see `Around::settled`).
    settled: bool,
    /// Whether the hierarchy or its regularization restarted since the last linearization (a
    /// pull began, ended or moved its target; the lock was set): the curvature's carried
    /// weight starts again from 1 (`CURVATURE_SHORT_STEP`).
    curvature_restarts: bool,
    /// The lowest cost of every task in this solve.
    lowest: Vec<f64>,
    /// The predictions of the last solved backward pass.
    stats: Vec<TaskStats>,
    lambda: Vec<Schedule>,
    mu: Vec<Schedule>,
    /// The free hierarchy's regularization while the final pull stands in (restored when the
    /// pull ends).
    free_reg: Vec<(Schedule, Schedule)>,
    reg: Vec<TaskPass>,
    dx: DVector<f64>,
    linearized: bool,
    log: Vec<IterationLog>,
    /// Preallocated log entries, so that an iteration allocates nothing while they last.
    spare: Vec<IterationLog>,
    start: Instant,
}

impl<D: DiscreteDynamics, B: BackwardPass> Solver<D, B> {
    /// A solver for `problem`, every buffer allocated here once. Fails if the settings are
    /// invalid or the backward pass cannot take the problem (iLQR takes one task, dense POC a
    /// bounded memory).
    pub fn new(problem: Problem<D>, settings: Settings) -> Result<Self> {
        settings.validate()?;
        let backward = B::for_problem(&problem)?;
        let (nx, nu, horizon, tasks) =
            (problem.dynamics.nx(), problem.dynamics.nu(), problem.horizon, problem.tasks.len());
        let policy = Policy::zeros(tasks, nx, nu, horizon);
        Ok(Solver {
            backward,
            workers: Workers::new(&problem.dynamics, settings.threads, problem.horizon)?,
            nominal: Trajectory::zeros(nx, nu, horizon),
            costs: vec![0.0; tasks],
            lin: Linearization::new(&problem, settings.euler_structure),
            pull: None,
            gains: policy.gains.clone(),
            policy,
            search: LineSearch::new(&problem, settings.euler_structure),
            settled: false,
            curvature_restarts: true,
            lowest: vec![f64::INFINITY; tasks],
            stats: vec![TaskStats::default(); tasks],
            lambda: vec![Schedule::new(settings.lambda_init, settings.lambda_min); tasks],
            mu: vec![Schedule::new(settings.mu_init, 0.0); tasks],
            free_reg: vec![
                (
                    Schedule::new(settings.lambda_init, settings.lambda_min),
                    Schedule::new(settings.mu_init, 0.0)
                );
                tasks
            ],
            reg: vec![TaskPass::default(); tasks],
            dx: DVector::zeros(nx),
            linearized: false,
            log: Vec::with_capacity(settings.max_iterations.min(LOG_PREALLOCATED)),
            spare: (0..settings.max_iterations.min(LOG_PREALLOCATED)).map(|_| IterationLog::zeros(tasks)).collect(),
            start: Instant::now(),
            problem,
            settings,
        }
        .with_slack()
        .with_curvature()
        .with_lock())
    }

    /// Gives the solver the final pull and both linearizations the final-state lock when the
    /// settings ask for them and the hierarchy has final-only tasks right above the lowest.
    fn with_lock(mut self) -> Self {
        let (nx, nu) = (self.problem.dynamics.nx(), self.problem.dynamics.nu());
        if self.settings.final_pull {
            self.pull = FinalPull::new(&self.problem.tasks, nx, nu, self.problem.horizon);
            // The multipliers' buffers for the pulled hierarchy too: a pull allocates nothing.
            if let (Some(pull), Some(lag)) = (&mut self.pull, &mut self.lin.lagrangian) {
                pull.with_target_in(&mut self.problem.tasks, |tasks| {
                    lag.fit(tasks);
                });
            }
        }
        if self.settings.lock_final_state {
            let lock = FinalLock::new(&self.problem.tasks, nx, nu);
            self.search.restoration_lin().lock = lock.clone();
            self.lin.lock = lock;
        }
        self
    }

    /// Sets the final-state lock at the nominal's final state, in both linearizations, and
    /// restarts the regularization undamped: with Levenberg damping the lock's feedback no
    /// longer cancels the final state's deviation within the last step, so its model keeps rank
    /// at the earlier steps and takes the controls the lowest task needs (measured: the effort
    /// of Test 2 stalls at 1e3 from lambda = 1, and falls to 2 from lambda = 0).
    fn set_lock(&mut self) -> Result<()> {
        let Some(lock) = &mut self.lin.lock else {
            return Ok(());
        };
        lock.activate(&mut self.problem.tasks, &self.nominal.states[self.problem.horizon])?;
        if let Some(follower) = &mut self.search.restoration_lin().lock {
            follower.follow(lock);
        }
        let settings = &self.settings;
        self.lambda.iter_mut().for_each(|s| *s = Schedule::new(0.0, settings.lambda_min));
        self.mu.iter_mut().for_each(|s| *s = Schedule::new(settings.mu_init, 0.0));
        self.linearized = false;
        self.curvature_restarts = true;
        // The one-sided hold's pushes belonged to the trajectory and the hierarchy before (the
        // pull swaps both): held both ways until the next pass.
        for task in &mut self.problem.tasks {
            task.clear_push(self.problem.horizon);
        }
        Ok(())
    }

    /// Restarts the regularization and the per-task bookkeeping when a solve begins or the
    /// hierarchy changed (the final pull began or ended): the tasks' lowest costs are the
    /// nominal's, the regularization starts from its initial values (when a pull ends, the
    /// caller then gives the free hierarchy its own back), and the next iteration linearizes.
    fn restart(&mut self) {
        let settings = &self.settings;
        self.lowest.copy_from_slice(&self.costs);
        // The pull's hierarchy is compatible: no floor (with one, the damped target keeps rank
        // at every step and leaves the lowest task no direction: measured, the effort of Test 1
        // did not move in 50 pulled iterations with lambda_min = 1e-2).
        let pulling = self.pulling();
        let released = pulling || (self.settled && settings.release_floor);
        let floor = if released { 0.0 } else { settings.lambda_min };
        self.lambda.iter_mut().for_each(|s| *s = Schedule::new(settings.lambda_init, floor));
        self.mu.iter_mut().for_each(|s| *s = Schedule::new(settings.mu_init, 0.0));
        self.linearized = false;
        self.curvature_restarts = true;
        // The one-sided hold's pushes belonged to the trajectory and the hierarchy before (the
        // pull swaps both): held both ways until the next pass.
        for task in &mut self.problem.tasks {
            task.clear_push(self.problem.horizon);
        }
        // The tasks may have changed (the pull swaps them): the multipliers' buffers follow.
        if let Some(lag) = &mut self.lin.lagrangian {
            lag.fit(&self.problem.tasks);
        }
    }

    /// Moves the final pull on after an iteration whose verdict is `status` (see
    /// `Settings::final_pull`): begins it after the first iteration if the block's static
    /// optimum conflicts (`Settings::pull_early`), or once the tasks above the lowest have
    /// settled (or stopped) with a pulled task outside its tolerance, and ends it when its
    /// hierarchy stops: the pulled tasks' own models and costs come back, and a pull that ended
    /// lexicographically worse than where it began is undone; a converged pull first moves its
    /// target along the block's static optima while that lowers the lowest task
    /// (`Settings::pull_descent`, [`FinalPull::descent_round`]) and ends with the best of its
    /// rounds. `None` (the decision is the
    /// lock's) unless the pull decided; then the verdict for the whole solve: a kept pull that
    /// converged ends it, one that ended otherwise or was undone leaves the free iterations to
    /// go on (up to the iteration limit).
    fn switch_pull(&mut self, status: Option<Status>) -> Result<Option<Option<Status>>> {
        let tol = self.settings.tol_abs;
        let Some(pull) = &mut self.pull else {
            return Ok(None);
        };
        let (done, limit) = (self.log.len(), self.settings.max_iterations);
        let stopped = matches!(status, Some(Status::NoProgress | Status::Diverged));
        let ready = pull.state == PullState::Ready && pull.worth_it(&self.costs, tol) && done < limit;
        // After the first iteration, the pull begins at once if the block's static optimum
        // conflicts and no task above the block constrains the final state the static optimum
        // ignores (docs/hddp-derivation.md 6.7); solved only when it can decide.
        let begin = ready
            && (stopped
                || (status.is_none()
                    && (self.settled
                        || (self.settings.pull_early
                            && done == 1
                            && pull.on_top()
                            && pull.conflicting(
                                &mut self.problem.tasks,
                                &self.nominal.states[self.problem.horizon],
                                tol,
                            )?))));
        // A converged pull moves its target downhill for the lowest task along the block's
        // static optima, and pulls again (6.7), until that stops paying; only with no task
        // above the block whose cost the static optima would ignore (one without a final
        // constraint, `Task::final_constraint`).
        if pull.pulling()
            && !pull.descent_over
            && matches!(status, Some(Status::Converged))
            && self.settings.pull_descent
            && done < limit
            && pull.on_top()
            && pull.shiftable(&self.problem)
        {
            let costate = self.lin.lagrangian.as_ref().filter(|l| l.active).map(|l| &l.final_costate);
            let tasks = &mut self.problem.tasks;
            let round = pull.descent_round(tasks, &mut self.nominal, &mut self.costs, &mut self.gains, costate, tol)?;
            let repaired = round == Round::Repaired;
            let mut moved = round == Round::Moved;
            while moved && !pull.shift(&mut self.problem, self.workers.caller_ws(), &mut self.nominal, tol)? {
                moved = pull.shorter_move(&mut self.problem.tasks, tol)?;
            }
            if moved || repaired {
                if self.settings.verbose && repaired {
                    eprintln!(
                        "target's descent, round {}: the pull ended lower with a task of the block just above its level; the target is its final posture corrected back onto the levels",
                        pull.rounds
                    );
                } else if self.settings.verbose {
                    let (length, predicted) = pull.last_move();
                    eprintln!(
                        "target's descent, round {}: best effort so far {:.6e}; the target moved by {length:.3} (state norm) along the static optima, predicted decrease {predicted:.3e}",
                        pull.rounds,
                        pull.best_cost()
                    );
                }
                task_costs(&mut self.problem.tasks, &self.nominal, &mut self.costs)?;
                self.settled = false;
                self.restart();
                // As from the interpolated start: the target is met exactly (after a move, as
                // far as the state box allows) or to within its tolerance (after a repair, from
                // the pull's own nominal).
                self.lambda.iter_mut().for_each(|l| l.value = 0.0);
                return Ok(Some(None));
            }
            pull.end_descent();
            if self.settings.verbose && pull.rounds > 0 {
                eprintln!(
                    "target's descent over after {} moves: the best pull's effort {:.6e}",
                    pull.rounds - 1,
                    pull.best_cost()
                );
            }
        }
        match pull.state {
            PullState::Ready if begin => {
                pull.begin(&mut self.problem.tasks, &self.nominal, &self.costs, &self.gains, self.settled, tol)?;
                task_costs(&mut self.problem.tasks, &self.nominal, &mut self.costs)?;
                // From a smooth motion to the target's posture, where one exists, if the nominal
                // ends far from it (6.7).
                let far = pull.target_task().is_some_and(|t| self.costs[t] > PULL_FAR);
                let interpolated = far
                    && self.settings.pull_interpolated
                    && pull.interpolate(&self.problem, self.workers.caller_ws(), &mut self.nominal)?;
                if interpolated {
                    task_costs(&mut self.problem.tasks, &self.nominal, &mut self.costs)?;
                }
                for (saved, (l, m)) in self.free_reg.iter_mut().zip(self.lambda.iter().zip(&self.mu)) {
                    *saved = (*l, *m);
                }
                // A new hierarchy: its tasks have not settled (the line search is sequential
                // until they have, so the lowest task's step is sized apart from the target's).
                self.settled = false;
                self.restart();
                if interpolated {
                    // The target is met exactly: no step of it needs a trust region, and one
                    // (lambda_init) would keep its value functions from the deadbeat form that
                    // leaves the lowest task its directions; nothing accepted, it only rose.
                    self.lambda.iter_mut().for_each(|l| l.value = 0.0);
                }
                Ok(Some(None))
            }
            PullState::Pulling if status.is_some() => {
                // Stopped during a round of the target's descent: the best round, if better.
                let best_back = pull.keep_best(&mut self.nominal, &mut self.costs, &mut self.gains, tol)?;
                pull.end(&mut self.problem.tasks);
                task_costs(&mut self.problem.tasks, &self.nominal, &mut self.costs)?;
                let kept = pull.kept(&mut self.nominal, &mut self.costs, &mut self.gains, tol);
                // Kept, the reaches are at their static optimum; undone, where they were. The
                // free hierarchy goes on with its regularization as the pull found it.
                self.settled = kept || pull.settled_before();
                self.restart();
                self.restore_free_reg();
                // A round that made no progress, the best round back: a converged pull, the
                // solve has converged with it (at the iteration limit it says so).
                Ok(Some(match status {
                    Some(Status::Converged) if kept => status,
                    Some(Status::NoProgress) if kept && best_back => Some(Status::Converged),
                    _ if done >= limit => Some(Status::IterationLimit),
                    _ => None,
                }))
            }
            PullState::Pulling => Ok(Some(status)),
            _ => Ok(None),
        }
    }

    /// Whether to set the final-state lock after an iteration whose verdict is `status` (see
    /// `Settings::lock_final_state`): once the free phase has used all but `lock_iterations`
    /// of the iterations and the higher tasks have settled, or when it stops without progress,
    /// and only if a locked task is outside its tolerance. The locked phase then ends the
    /// solve. Returns the verdict for the whole solve.
    fn switch_lock(&mut self, status: Option<Status>) -> Result<Option<Status>> {
        let tol = self.settings.tol_abs;
        let Some((active, worth_it)) = self.lin.lock.as_ref().map(|l| (l.active, l.worth_it(&self.costs, tol))) else {
            return Ok(status);
        };
        let (done, limit) = (self.log.len(), self.settings.max_iterations);
        let lock_now = !active
            && worth_it
            && done < limit
            && match status {
                None => self.settled && done >= limit.saturating_sub(self.settings.lock_iterations),
                Some(Status::NoProgress | Status::Diverged) => true,
                Some(_) => false,
            };
        if lock_now {
            self.set_lock()?;
            return Ok(None);
        }
        Ok(status)
    }

    /// Gives both linearizations (the iteration's and the restorations') the buffers of the
    /// target shifts when the settings use the tolerance slack.
    fn with_slack(mut self) -> Self {
        if self.settings.use_slack {
            let nx = self.problem.dynamics.nx();
            for lin in [&mut self.lin, self.search.restoration_lin()] {
                lin.slack = Some(Slack::new(&self.problem.tasks, nx, self.settings.tol_abs));
            }
        }
        self
    }

    /// Gives the iteration's linearization the buffers of the lowest task's Lagrangian
    /// curvature when the settings ask for it and the pass uses it (HDDP's; the restorations'
    /// linearization keeps Gauss-Newton: the lowest task holds there).
    fn with_curvature(mut self) -> Self {
        if self.settings.lagrangian_curvature && <B as super::backward::sealed::Pass>::LAGRANGIAN {
            let (nx, nu, n) = (self.problem.dynamics.nx(), self.problem.dynamics.nu(), self.problem.horizon);
            let mut lag = Lagrangian::new(nx, nu, n, self.workers.slots.len());
            lag.fit(&self.problem.tasks);
            self.lin.lagrangian = Some(lag);
        }
        self
    }

    /// Whether the final pull stands in for its tasks now.
    fn pulling(&self) -> bool {
        self.pull.as_ref().is_some_and(|p| p.pulling())
    }

    /// Whether the pulled hierarchy has stalled: over the last [`PULL_STALL_WINDOW`]
    /// iterations of one round, every task changed by less than `tol_rel` of its cost per
    /// iteration on average (or stayed within `tol_abs`) while some task's regularization
    /// was above the trusted level. Its steps are then accepted but tiny, with the target's
    /// regularization near its largest, and the paper's criteria, which trust only undamped
    /// models, never see it converge (an undamped slow pull converges by them); the pull ends
    /// as one that made no progress: a best round of the target's descent, if one converged,
    /// comes back and ends the solve, else the free hierarchy goes on. Measured on the physical
    /// Test 3: 240 pulled iterations took the effort from 1.937 to 1.930; the free iterations
    /// after them to 0.250.
    fn pull_stalled(&self) -> bool {
        let n = self.log.len();
        if !self.pulling() || n <= PULL_STALL_WINDOW {
            return false;
        }
        let window = &self.log[n - PULL_STALL_WINDOW - 1..];
        let (first, last) = (&window[0], &window[PULL_STALL_WINDOW]);
        let (tol_abs, tol_rel) = (self.settings.tol_abs, self.settings.tol_rel);
        let span = PULL_STALL_WINDOW as f64 * tol_rel;
        let damped = |e: &IterationLog| e.lambda.iter().any(|&l| l > TRUSTED_REGULARIZATION);
        window.iter().all(|e| e.pulled && e.descent_round == last.descent_round && damped(e))
            && first
                .costs
                .iter()
                .zip(&last.costs)
                .all(|(&a, &b)| (a < tol_abs && b < tol_abs) || (a - b).abs() <= span * b)
    }

    /// Whether the next linearization gives the lowest task its Lagrangian curvature: when
    /// every task above it is within `tol_abs` (the constraints it steps along are met: the
    /// final pull's target, linear in the state, or met reaches, whose own curvature
    /// `nu . d2r/dx_N2` the model then has too), the lowest task is near its optimum or the
    /// pull stands in ([`CURVATURE_NEAR`]), it has a running cost (a final-only one is
    /// propagated by its factor, which the curvature would not fit), and the final-state lock
    /// is not standing in for the tasks above (its constraints are not their residuals).
    fn mark_curvature(&mut self) {
        let tol = self.settings.tol_abs;
        let locked = self.lin.lock.as_ref().is_some_and(|l| l.active);
        let running = self.problem.tasks.last().is_some_and(|t| t.timing().running());
        let low = self.costs.len() - 1;
        let near = self.pulling() || self.log.last().is_some_and(|e| e.predicted[low] <= CURVATURE_NEAR * e.costs[low]);
        let restarted = std::mem::take(&mut self.curvature_restarts);
        if let Some(lag) = &mut self.lin.lagrangian {
            let higher = 0..low;
            lag.active = near && running && !locked && !higher.is_empty() && !any_unmet(&self.costs, &higher, tol);
            // The last weight the passes tried: the one used, or the one they fell back from.
            let fallback = std::mem::take(&mut lag.fallback_weight);
            let last = self.log.last().filter(|e| e.accepted && !restarted);
            let tried = last.map_or(0.0, |e| if e.curvature > 0.0 { e.curvature } else { fallback });
            lag.weight = match last {
                Some(e) if tried > 0.0 => {
                    let step = e.steps[low];
                    if step == 0.0 {
                        tried // the lowest task had nothing to gain: no evidence either way
                    } else if step < CURVATURE_SHORT_STEP {
                        0.5 * tried
                    } else {
                        (2.0 * tried).min(1.0)
                    }
                }
                _ => 1.0,
            };
        }
    }

    /// Which tasks shift their target onto their tolerance at the next linearization: once the
    /// higher tasks have settled, a satisfied final least-squares task above an unsatisfied one.
    fn mark_shifts(&mut self) {
        let pulling = self.pulling();
        let (settled, tol, costs) = (self.settled && !pulling, self.settings.tol_abs, &self.costs);
        for lin in [&mut self.lin, self.search.restoration_lin()] {
            if let Some(slack) = &mut lin.slack {
                for j in 0..costs.len() {
                    let below = slack.next_below(j);
                    slack.shift[j] =
                        settled && slack.is_square(j) && costs[j] < tol && below.is_some_and(|k| costs[k] >= tol);
                }
            }
        }
    }

    /// Solves from the problem's initial controls.
    pub fn solve(&mut self) -> Result<Solution> {
        self.solve_interruptible(&mut || true)
    }

    /// As [`Self::solve`], asking `proceed` before every iteration whether to go on: a
    /// `false` ends the solve with [`Error::Interrupted`] (how a Python session's Ctrl-C
    /// reaches a long solve).
    pub fn solve_interruptible(&mut self, proceed: &mut dyn FnMut() -> bool) -> Result<Solution> {
        self.reset()?;
        let status = loop {
            if !proceed() {
                self.abandon_pull();
                return Err(Error::Interrupted { iterations: self.log.len() });
            }
            if let Some(status) = self.iterate()? {
                break status;
            }
        };
        Ok(Solution {
            status,
            trajectory: self.nominal.clone(),
            gains: self.gains.clone(),
            costs: self.costs.clone(),
            task_names: self.problem.task_names(),
            iterations: self.log.len(),
            log: self.log.clone(),
            solve_time: self.start.elapsed(),
        })
    }

    /// Starts a step-by-step solve: rolls out the problem's initial controls, resets the
    /// regularization and the log.
    pub fn reset(&mut self) -> Result<()> {
        self.start = Instant::now();
        self.spare.append(&mut self.log);
        self.settled = false;
        for lock in [&mut self.lin.lock, &mut self.search.restoration_lin().lock].into_iter().flatten() {
            lock.active = false;
        }
        self.abandon_pull();
        if let Some(pull) = &mut self.pull {
            pull.state = PullState::Ready;
        }
        self.restart();
        let (problem, settings) = (&mut self.problem, &self.settings);
        let initial = &mut self.search.best;
        for (u, u0) in initial.controls.iter_mut().zip(&problem.initial_controls) {
            u.copy_from(u0);
        }
        self.nominal.copy_from(initial);
        if let Rollout::Diverged(step) = rollout(
            problem,
            self.workers.caller_ws(),
            initial,
            None,
            settings.state_bound,
            &mut self.dx,
            &mut self.nominal,
        )? {
            return Err(Error::Numerical {
                what: "initial rollout".into(),
                message: format!(
                    "the initial controls drive the state beyond {:e} (or to a non-finite value) at step {step} of {}: the open-loop guess is unstable over this horizon; shorten the horizon or start from a trajectory that stays bounded",
                    settings.state_bound, problem.horizon
                ),
            });
        }
        task_costs(&mut problem.tasks, &self.nominal, &mut self.costs)?;
        self.lowest.copy_from_slice(&self.costs);
        if let Some(k) = self.costs.iter().position(|c| !c.is_finite()) {
            return Err(Error::Numerical {
                what: "initial costs".into(),
                message: format!(
                    "task {} ('{}') is not finite on the initial trajectory",
                    k + 1,
                    problem.tasks[k].name()
                ),
            });
        }
        Ok(())
    }

    /// The log of the iterations since the last [`Self::reset`].
    pub fn log(&self) -> &[IterationLog] {
        &self.log
    }

    /// The nominal trajectory and its task costs (after [`Self::reset`] or an iteration).
    pub fn current(&self) -> (&Trajectory, &[f64]) {
        (&self.nominal, &self.costs)
    }

    /// Phase 1 alone: dynamics Jacobians and task models along the nominal trajectory.
    pub fn linearize(&mut self) -> Result<()> {
        self.mark_shifts();
        self.mark_curvature();
        if let Some(lock) = self.lin.lock.as_mut().filter(|l| l.active) {
            lock.hold_at(&self.nominal.states[self.problem.horizon]);
            if let Some(follower) = &mut self.search.restoration_lin().lock {
                follower.follow(lock);
            }
        }
        self.lin.compute(&mut self.problem, &self.workers, &self.nominal)?;
        self.linearized = true;
        Ok(())
    }

    /// Phase 2 alone, on the last linearization, with the current regularization.
    pub fn backward_pass(&mut self) -> Result<BackwardOutcome> {
        self.pass(false)
    }

    /// [`Self::backward_pass`]; with `holding`, the tasks within their tolerance that would
    /// pull back to their hold level hold instead (pull 0, [`Self::converged_holding`]).
    fn pass(&mut self, holding: bool) -> Result<BackwardOutcome> {
        for k in 0..self.reg.len() {
            let pull = match self.lin.full_pull(k) {
                true => 1.0,
                false => match pull(self.costs[k], &self.settings) {
                    s if holding && s < 1.0 => 0.0,
                    s => s,
                },
            };
            self.reg[k] = match self.lin.locked(k) {
                true => TaskPass { lambda: 0.0, mu: 0.0, pull },
                false => TaskPass { lambda: self.lambda[k].value, mu: self.mu[k].value, pull },
            };
        }
        let mut outcome = self.backward.run(&self.lin, &self.reg, &self.settings, &mut self.policy)?;
        // The lowest task's Lagrangian curvature may leave its model indefinite away from the
        // optimum: halve it, and after CURVATURE_HALVINGS halvings, Gauss-Newton, instead of
        // raising every task's regularization (derivation 6.8).
        let lowest = self.reg.len() - 1;
        let mut halvings = 0;
        while matches!(outcome, BackwardOutcome::NotPositive { task, .. } if task == lowest) {
            let Some(lag) = self.lin.lagrangian.as_mut().filter(|l| l.active) else { break };
            halvings += 1;
            lag.weight *= 0.5;
            lag.active = halvings <= CURVATURE_HALVINGS;
            if !lag.active {
                lag.fallback_weight = lag.weight;
            }
            outcome = self.backward.run(&self.lin, &self.reg, &self.settings, &mut self.policy)?;
        }
        Ok(outcome)
    }

    /// One forward simulation of the last policy with step sizes `steps` (one per task);
    /// returns the task costs (infinite if the rollout diverged).
    pub fn forward_pass(&mut self, steps: &[f64]) -> Result<&[f64]> {
        if steps.len() != self.problem.tasks.len() {
            return Err(Error::Dimension {
                what: "steps".into(),
                expected: self.problem.tasks.len(),
                got: steps.len(),
            });
        }
        let out = &mut self.search.trial;
        match rollout(
            &self.problem,
            self.workers.caller_ws(),
            &self.nominal,
            Some(Law::policy(&self.policy, steps)),
            self.settings.state_bound,
            &mut self.dx,
            out,
        )? {
            Rollout::Finite => task_costs(&mut self.problem.tasks, out, &mut self.search.costs)?,
            Rollout::Diverged(_) => self.search.costs.fill(f64::INFINITY),
        }
        Ok(&self.search.costs)
    }

    /// The problem.
    pub fn problem(&self) -> &Problem<D> {
        &self.problem
    }

    /// The problem, to change its initial controls or inspect its tasks between solves.
    pub fn problem_mut(&mut self) -> &mut Problem<D> {
        &mut self.problem
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The problem back (with its own tasks, if a solve stopped during the final pull).
    pub fn into_problem(mut self) -> Problem<D> {
        self.abandon_pull();
        self.problem
    }

    /// Ends a final pull that a solve left running (an error, an interruption): the problem's
    /// own tasks come back with their regularization, the nominal's costs are theirs again,
    /// and the next iteration linearizes them.
    fn abandon_pull(&mut self) {
        if let Some(pull) = self.pull.as_mut().filter(|p| p.pulling()) {
            pull.end(&mut self.problem.tasks);
            if task_costs(&mut self.problem.tasks, &self.nominal, &mut self.costs).is_err() {
                self.costs.fill(f64::INFINITY);
            }
            self.restore_free_reg();
            self.linearized = false;
        }
    }

    /// The free hierarchy's regularization as it was when the pull began (restarted from
    /// `lambda_init`, a solve with nothing left to improve had to regain trust in its model and
    /// ended "no progress": measured on an unreachable linear task), without the floor once the
    /// tasks have settled under `release_floor`.
    fn restore_free_reg(&mut self) {
        let released = self.settled && self.settings.release_floor;
        for ((l, m), saved) in self.lambda.iter_mut().zip(self.mu.iter_mut()).zip(&self.free_reg) {
            (*l, *m) = *saved;
            if released {
                l.floor = 0.0;
            }
        }
    }

    fn raise_all(&mut self) -> bool {
        let settings = &self.settings;
        self.lambda.iter_mut().chain(self.mu.iter_mut()).for_each(|s| s.increase(settings));
        self.lambda.iter().all(|s| s.value >= settings.reg_max)
    }

    /// One iteration of Algorithm 2 (after [`Self::reset`]); `Some(status)` when the solve
    /// should stop. On an error the problem has its own tasks (a final pull is abandoned).
    pub fn iterate(&mut self) -> Result<Option<Status>> {
        let result = self.iteration();
        if result.is_err() {
            self.abandon_pull();
        }
        result
    }

    /// The body of [`Self::iterate`].
    fn iteration(&mut self) -> Result<Option<Status>> {
        let tasks = self.costs.len();
        let t0 = Instant::now();
        let mut times = PhaseTimes::default();
        if !self.linearized {
            self.linearize()?;
            times.linearize = t0.elapsed();
        }
        let t1 = Instant::now();
        let mut outcome = self.backward_pass()?;
        let mut holds_again = 0;
        if outcome == BackwardOutcome::Solved {
            (outcome, holds_again) = self.hold_consistently()?;
            // A pass that failed on a round recorded the pushes of its last steps only.
            if outcome == BackwardOutcome::Solved {
                self.give_pushes();
            }
        }
        times.backward = t1.elapsed();
        let mut entry = self.spare.pop().unwrap_or_else(|| IterationLog::zeros(tasks));
        entry.iteration = self.log.len() + 1;
        entry.accepted = false;
        entry.costs_before.copy_from_slice(&self.costs);
        entry.costs.copy_from_slice(&self.costs);
        for row in &mut entry.after_task {
            row.copy_from_slice(&self.costs);
        }
        entry.steps.fill(0.0);
        for (k, r) in self.reg.iter().enumerate() {
            entry.lambda[k] = r.lambda;
            entry.mu[k] = r.mu;
        }
        entry.predicted.fill(0.0);
        entry.rollouts = 0;
        entry.phases = times;
        entry.holds_again = holds_again;
        let mut status = match outcome {
            BackwardOutcome::NotPositive { .. } => self.raise_all().then_some(Status::NoProgress),
            BackwardOutcome::Solved => self.after_backward(&mut entry)?,
        };
        if status == Some(Status::Converged) && entry.rollouts == 0 && !self.converged_with_its_pushes()? {
            status = None;
        }
        if let Some((t, _)) = self.backward.pushes().filter(|_| self.linearized && outcome == BackwardOutcome::Solved) {
            // Rejected: the next pass reuses this linearization, whose joint-limit models then
            // follow the pushes just given.
            self.lin.recompute_running(&mut self.problem, t, &self.nominal)?;
        }
        entry.time = t0.elapsed();
        entry.locked = self.lin.lock.as_ref().is_some_and(|l| l.active);
        entry.pulled = self.pulling();
        entry.descent_round = self.pull.as_ref().filter(|p| p.pulling()).map_or(0, |p| p.rounds);
        entry.task_costs.copy_from_slice(&entry.costs);
        if let Some(pull) = self.pull.as_mut().filter(|p| p.pulling()) {
            pull.own_costs(self.nominal.states[self.problem.horizon].as_slice(), &mut entry.task_costs)?;
        }
        entry.curvature = self.lin.lagrangian.as_ref().filter(|l| l.active).map_or(0.0, |l| l.weight);
        report(&self.settings, &entry);
        self.log.push(entry);
        let status = status
            .or(self.pull_stalled().then_some(Status::NoProgress))
            .or((self.log.len() >= self.settings.max_iterations).then_some(Status::IterationLimit));
        match self.switch_pull(status)? {
            Some(verdict) => Ok(verdict),
            None => self.switch_lock(status),
        }
    }

    /// After an iteration whose every trial was rejected while some tasks within their
    /// tolerance pulled back to their hold level: whether the hierarchy has converged with
    /// those tasks holding (pull 0), judged by a backward pass on the same linearization. A
    /// hold's pull can make every trial worse: its decrease lies within the tolerance, which
    /// the verdict does not count, and the tasks below pay for it; raising the regularization
    /// keeps that direction. Measured on the nominal Test 3 with the Euler-structured
    /// Q-functions: the second reach at 4.6e-9 pulled to 2.5e-9, the effort rose by 1e-5 at
    /// every step size, and the solve ended "no progress" at the effort's optimum; so ended 4
    /// of Table I's 100 Test 3 trials with the dense ones. The check only decides the status:
    /// when it fails, the solve goes on exactly as without it.
    fn converged_holding(&mut self) -> bool {
        let tasks = self.reg.len();
        if !self.reg.iter().any(|r| r.pull > 0.0 && r.pull < 1.0) {
            return false;
        }
        // The pass below may halve the lowest task's curvature; the solve keeps its own.
        let curvature = self.lin.lagrangian.as_ref().map(|l| (l.weight, l.active, l.fallback_weight));
        let outcome = self.pass(true);
        if let (Some(lag), Some((weight, active, fallback))) = (self.lin.lagrangian.as_mut(), curvature) {
            (lag.weight, lag.active, lag.fallback_weight) = (weight, active, fallback);
        }
        // A pass that fails here decides nothing: the solve goes on as without the check.
        if !matches!(outcome, Ok(BackwardOutcome::Solved)) {
            return false;
        }
        let stats = self.backward.stats();
        let predicted = |k: usize| predicted_decrease(&stats[k], 1.0);
        (0..tasks).all(|k| satisfied(&self.settings, &self.reg[k], self.costs[k], 0.0, predicted(k)))
    }

    /// With a one-sided task (joint limits): holds again each coordinate it freed that the
    /// pass's linear step takes past its bound ([`crate::tasks::Task::hold_against`]), and
    /// solves the pass again on the task's new models, until the freed set agrees with the
    /// step or after [`HOLD_ROUNDS`] rounds. A freed coordinate has no curvature in the band,
    /// and the tasks below may take it anywhere: measured on the physical Test 2, a step took
    /// joint 6 0.57 rad past its lower bound per unit step, the hinge's cost grew with the
    /// step's square, and every step size was rejected. Returns the last pass's outcome and
    /// how many passes were solved again.
    fn hold_consistently(&mut self) -> Result<(BackwardOutcome, usize)> {
        let Some((t, _)) = self.backward.pushes() else { return Ok((BackwardOutcome::Solved, 0)) };
        for round in 0..HOLD_ROUNDS {
            let dz = self.search.linear_step(&self.lin, &self.policy);
            let task = &mut self.problem.tasks[t];
            let mut held = false;
            for (i, (x, dx)) in self.nominal.states.iter().zip(&dz.states).take(self.problem.horizon).enumerate() {
                held |= task.hold_against(Some(i), x.as_slice(), dx.as_slice());
            }
            if !held {
                return Ok((BackwardOutcome::Solved, round));
            }
            self.lin.recompute_running(&mut self.problem, t, &self.nominal)?;
            let outcome = self.backward_pass()?;
            if outcome != BackwardOutcome::Solved {
                return Ok((outcome, round + 1));
            }
        }
        Ok((BackwardOutcome::Solved, HOLD_ROUNDS))
    }

    /// Whether a pass that predicts no progress for any task (the solve converges without a
    /// trial) still does with the one-sided hold's pushes it recorded: it held each band
    /// coordinate by the pushes of the pass before, and a coordinate that entered the band
    /// since, or that the tasks below now push inward, would be free. Its models follow the new
    /// pushes and the pass is solved again; the verdict stands unless that pass predicts a
    /// decrease beyond the relative tolerance (the iteration then ends without a step, and the
    /// next one searches along it). Measured on the physical Tests 1 and 2: one verdict each
    /// overturned (iterations 79 and 56), Test 2's effort then 1.017 times its reference's
    /// instead of 1.020. Without a one-sided task, or when the pass fails, the verdict stands.
    fn converged_with_its_pushes(&mut self) -> Result<bool> {
        let Some((t, _)) = self.backward.pushes() else { return Ok(true) };
        self.lin.recompute_running(&mut self.problem, t, &self.nominal)?;
        let (outcome, _) = match self.backward_pass()? {
            BackwardOutcome::Solved => self.hold_consistently()?,
            failed => (failed, 0),
        };
        if outcome != BackwardOutcome::Solved {
            return Ok(true);
        }
        self.give_pushes();
        let stats = self.backward.stats();
        Ok((0..self.costs.len())
            .all(|k| satisfied(&self.settings, &self.reg[k], self.costs[k], 0.0, predicted_decrease(&stats[k], 1.0))))
    }

    /// Gives the one-sided task (joint limits) the pushes of the pass just solved, for its next
    /// models ([`crate::tasks::Task::set_push`]); before the line search, whose restoration
    /// passes would overwrite them.
    fn give_pushes(&mut self) {
        let Some((t, pushes)) = self.backward.pushes() else { return };
        let (last, task) = (pushes.len() - 1, &mut self.problem.tasks[t]);
        for (i, push) in pushes.iter().enumerate() {
            task.set_push((i < last).then_some(i), push.as_slice());
        }
    }

    /// Line search and acceptance after a solved backward pass.
    fn after_backward(&mut self, entry: &mut IterationLog) -> Result<Option<Status>> {
        let settings = &self.settings;
        let tasks = self.costs.len();
        self.stats.copy_from_slice(self.backward.stats());
        for k in 0..tasks {
            entry.predicted[k] = predicted_decrease(&self.stats[k], 1.0);
        }
        // A task is done when below its absolute tolerance, or when neither the last change nor
        // the model's prediction (trusted only with negligible regularization, which would
        // otherwise shrink it) reaches the relative tolerance.
        let predicted = &entry.predicted;
        let (reg, costs) = (&self.reg, &self.costs);
        let satisfied = |k: usize, change: f64| satisfied(settings, &reg[k], costs[k], change, predicted[k]);
        if (0..tasks).all(|k| satisfied(k, 0.0)) {
            return Ok(Some(Status::Converged));
        }
        let t = Instant::now();
        let around = Around {
            settled: self.settled,
            lowest: &self.lowest,
            reg: &self.reg,
            backward: &mut self.backward,
            lin: &self.lin,
            nominal: &self.nominal,
            nominal_costs: &self.costs,
            policy: &self.policy,
        };
        self.search.run(&mut self.problem, &mut self.workers, around, &self.stats, settings)?;
        entry.phases.line_search = t.elapsed();
        entry.rollouts = self.search.count.run;
        entry.steps.copy_from_slice(&self.search.steps);
        for (row, src) in entry.after_task.iter_mut().zip(&self.search.after_task) {
            row.copy_from_slice(src);
        }
        if self.search.steps.iter().all(|&s| s == 0.0) {
            if self.converged_holding() {
                return Ok(Some(Status::Converged));
            }
            // Every trial diverged: the regularization could not tame the rollouts.
            let count = self.search.count;
            let why = if count.run > 0 && count.diverged == count.run { Status::Diverged } else { Status::NoProgress };
            return Ok(self.raise_all().then_some(why));
        }
        let converged = (0..tasks).all(|k| {
            satisfied(k, (self.costs[k] - self.search.costs[k]).abs()) || self.search.costs[k] < settings.tol_abs
        });
        // Tasks that improved, or had nothing to improve, relax their regularization; tasks
        // whose predicted progress the line search could not realise tighten it. The final
        // pull's target goes by its step size: a short step raises it, a middling one keeps it.
        let settings = &self.settings;
        let target = self.pull.as_ref().and_then(|p| p.target_task());
        for k in 0..tasks {
            let step = self.search.steps[k];
            if target == Some(k) && step > 0.0 && step < TARGET_STEP_RAISE {
                self.lambda[k].increase(settings);
                self.mu[k].increase(settings);
            } else if target == Some(k) && step > 0.0 && step < TARGET_STEP_RELAX {
            } else if self.search.steps[k] > 0.0 || entry.predicted[k] <= negligible(self.costs[k]) {
                self.lambda[k].decrease(settings);
                self.mu[k].decrease(settings);
            } else {
                self.lambda[k].increase(settings);
                self.mu[k].increase(settings);
            }
        }
        let tol = (settings.tol_abs, settings.tol_rel);
        self.settled |= (0..tasks.saturating_sub(1)).all(|k| {
            let (before, after) = (self.costs[k], self.search.costs[k]);
            after < tol.0 || (before - after).abs() <= tol.1 * before
        });
        if self.settled && settings.release_floor {
            // The floor was for the approach; near the optimum the tasks step undamped.
            for l in &mut self.lambda {
                l.floor = 0.0;
            }
        }
        std::mem::swap(&mut self.nominal, &mut self.search.best);
        self.costs.copy_from_slice(&self.search.costs);
        for (low, c) in self.lowest.iter_mut().zip(&self.costs) {
            *low = low.min(*c);
        }
        for (g, p) in self.gains.iter_mut().zip(&self.policy.gains) {
            g.copy_from(p);
        }
        self.linearized = false;
        entry.accepted = true;
        entry.costs.copy_from_slice(&self.costs);
        Ok(converged.then_some(Status::Converged))
    }
}

/// Whether a task of cost `cost`, solved with `reg`, is done: below its absolute tolerance, or
/// neither the last change (`change`) nor the model's prediction (`predicted`, trusted only
/// with negligible regularization, which would otherwise shrink it) reaches the relative
/// tolerance, either way: a model that predicts an increase of its own cost (the forced
/// moves of clamps onto the control bounds can do that) says the pass failed, not that the
/// task is done.
fn satisfied(settings: &Settings, reg: &TaskPass, cost: f64, change: f64, predicted: f64) -> bool {
    let undamped = reg.lambda <= TRUSTED_REGULARIZATION && reg.mu <= TRUSTED_REGULARIZATION;
    cost < settings.tol_abs
        || (undamped && change <= settings.tol_rel * cost && predicted.abs() <= settings.tol_rel * cost)
}

/// Outside the final pull, the lowest task gets its Lagrangian curvature only while its last
/// model predicted it could shed at most this fraction of its cost: far from its optimum the
/// curvature, weighted by a large task's adjoint, is mostly indefinite dynamics' curvature.
/// Measured on the at-rest Test 3 (Table I's first 10 trials), whose effort reaches 500-1000
/// while the tasks above are met: without this gate the curvature cut its steps to 1/128, and
/// 6 of the 10 trials ended at efforts 100 to 2,000 times those of Gauss-Newton; with it, the
/// same costs on 9 and a better one on the tenth, and on the paper's Test 3 96 of 100 trials
/// converged instead of 65.
const CURVATURE_NEAR: f64 = 0.9;

/// The final pull's target cost above which the pull begins from the interpolated start
/// (`Settings::pull_interpolated`): the nominal's final posture about 1e-2 rad from the target
/// (the cost is `1e4 |q_N - q*|^2`). Nearer, the nominal is kept: warm-started at the IPOPT
/// references, the target is met within 1e-4 of its tolerance there, and the interpolated
/// motion would replace a lexicographic optimum (effort 0.684 on Test 1) by a worse start
/// (0.895 after the pull).
const PULL_FAR: f64 = 1.0;

/// Iterations over which a pulled hierarchy's progress is judged ([`Solver::pull_stalled`]).
const PULL_STALL_WINDOW: usize = 20;

/// Rows of the verbose table between two repetitions of its header.
const HEADER_EVERY: usize = 40;

fn report(settings: &Settings, e: &IterationLog) {
    if !settings.verbose {
        return;
    }
    let tasks = e.costs.len();
    if (e.iteration - 1).is_multiple_of(HEADER_EVERY) {
        let columns = |name: &str, width: usize| {
            (1..=tasks).map(|k| format!("{:>width$}", format!("{name} {k}"))).collect::<Vec<_>>().join(" ")
        };
        eprintln!(
            "{:>4} acc | {} | {} | {} | {} | {:>8} {:>9}",
            "iter",
            columns("cost", 10),
            columns("lambda", 10),
            columns("mu", 10),
            columns("step", 7),
            "rollouts",
            "time [ms]"
        );
    }
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:>10.3e}")).collect::<Vec<_>>().join(" ");
    eprintln!(
        "{:4} {:>3} | {} | {} | {} | {} | {:>8} {:>9.2}",
        e.iteration,
        match (e.accepted, e.locked || e.pulled) {
            (true, false) => "+",
            (false, false) => "-",
            (true, true) if e.pulled => "P+",
            (false, true) if e.pulled => "P-",
            (true, true) => "L+",
            (false, true) => "L-",
        },
        list(&e.costs),
        list(&e.lambda),
        list(&e.mu),
        e.steps.iter().map(|s| format!("{s:>7.4}")).collect::<Vec<_>>().join(" "),
        e.rollouts,
        e.time.as_secs_f64() * 1e3
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The relative branch of the stopping rule (`docs/hddp-derivation.md` 7) holds for a
    /// prediction within `tol_rel` of the cost on either side, and not for a predicted
    /// increase: the bounded Test 3 without the final pull and with `release_clamps` had been
    /// "converged" with its second reach 8 cm short, its model predicting an increase 10^6
    /// times its cost.
    #[test]
    fn a_task_whose_model_predicts_an_increase_is_not_done() {
        let settings = Settings::default();
        let (cost, tol_rel) = (6.8e-3, settings.tol_rel);
        let undamped = TaskPass::default();
        assert!(satisfied(&settings, &undamped, cost, 0.0, 0.5 * tol_rel * cost));
        assert!(satisfied(&settings, &undamped, cost, 0.0, -0.5 * tol_rel * cost));
        assert!(!satisfied(&settings, &undamped, cost, 0.0, -2.0 * tol_rel * cost));
        assert!(!satisfied(&settings, &undamped, cost, 0.0, 2.0 * tol_rel * cost));
        // Below the absolute tolerance a task is done whatever its model says.
        assert!(satisfied(&settings, &undamped, 0.5 * settings.tol_abs, 0.0, -1.0));
        // A damped model is not trusted to say the task is done.
        let damped = TaskPass { lambda: 1.0, ..undamped };
        assert!(!satisfied(&settings, &damped, cost, 0.0, 0.0));
    }
}
