//! The outer loop of Algorithm 2, shared by HDDP, weighted iLQR and dense POC: approximate,
//! run a backward pass, line search, update the per-task regularization, test convergence.

use super::backward::{TaskRegularization, TaskStats};
use super::line_search::{negligible, predicted_decrease, LineSearch};
use super::linearize::Linearization;
use super::settings::Settings;
use super::solution::{IterationLog, Solution, Status};
use super::trajectory::{rollout, task_costs, Policy, Rollout, Trajectory};
use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
use crate::problem::Problem;
use nalgebra::DVector;
use std::time::Instant;

/// Regularization small enough for the predicted decrease to measure stationarity.
const TRUSTED_REGULARIZATION: f64 = 1e-6;

/// A backward pass: from the approximation to a policy and per-task predictions.
pub(crate) trait BackwardPass {
    /// Writes the policy; `Ok(false)` when some curvature was not positive definite, so that
    /// the caller raises the regularization and tries again.
    fn run(&mut self, lin: &Linearization, reg: &[TaskRegularization], settings: &Settings, policy: &mut Policy) -> Result<bool>;

    /// Per-task predictions of the last successful run.
    fn stats(&self) -> &[TaskStats];
}

/// Tassa et al.'s (2012) multiplicative schedule for one regularization parameter.
#[derive(Clone, Copy, Debug)]
struct Schedule {
    value: f64,
    factor: f64,
}

impl Schedule {
    fn new(value: f64) -> Self {
        Schedule { value, factor: 1.0 }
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
    }
}

/// Runs the solve loop on `problem` with backward pass `backward`.
pub(crate) fn solve<D: DiscreteDynamics, B: BackwardPass>(problem: &mut Problem<D>, settings: &Settings, backward: &mut B) -> Result<Solution> {
    settings.validate()?;
    let start = Instant::now();
    let (nx, nu, horizon, tasks) = (problem.dynamics.nx(), problem.dynamics.nu(), problem.horizon, problem.tasks.len());
    let mut ws = problem.dynamics.workspace()?;
    let mut nominal = Trajectory::zeros(nx, nu, horizon);
    for (u, u0) in nominal.controls.iter_mut().zip(&problem.initial_controls) {
        u.copy_from(u0);
    }
    let mut dx = DVector::zeros(nx);
    let initial = nominal.clone();
    if rollout(problem, &mut ws, &initial, None, settings.state_bound, &mut dx, &mut nominal)? == Rollout::Diverged {
        return Err(Error::Numerical {
            what: "initial rollout".into(),
            message: format!("the initial controls drive the state beyond {:e}; start from gravity compensation or smaller torques", settings.state_bound),
        });
    }
    let mut costs = vec![0.0; tasks];
    task_costs(&mut problem.tasks, &nominal, &mut costs)?;
    if let Some(k) = costs.iter().position(|c| !c.is_finite()) {
        return Err(Error::Numerical { what: "initial costs".into(), message: format!("task {} ('{}') is not finite on the initial trajectory", k + 1, problem.tasks[k].name()) });
    }
    let mut lin = Linearization::new(problem);
    let mut policy = Policy::zeros(tasks, nx, nu, horizon);
    let mut gains = policy.gains.clone();
    let mut search = LineSearch::new(tasks, nx, nu, horizon);
    let mut lambda = vec![Schedule::new(settings.lambda_init); tasks];
    let mut mu = vec![Schedule::new(settings.mu_init); tasks];
    let mut reg = vec![TaskRegularization::default(); tasks];
    let mut log = Vec::new();
    let mut linearized = false;
    let mut status = Status::IterationLimit;
    for iteration in 1..=settings.max_iterations {
        let t0 = Instant::now();
        if !linearized {
            lin.compute(problem, &mut ws, &nominal)?;
            linearized = true;
        }
        for k in 0..tasks {
            reg[k] = TaskRegularization { lambda: lambda[k].value, mu: mu[k].value };
        }
        let mut entry = IterationLog {
            iteration,
            accepted: false,
            costs_before: costs.clone(),
            costs: costs.clone(),
            after_task: vec![costs.clone(); tasks],
            steps: vec![0.0; tasks],
            lambda: reg.iter().map(|r| r.lambda).collect(),
            mu: reg.iter().map(|r| r.mu).collect(),
            predicted: vec![0.0; tasks],
            rollouts: 0,
            time: Default::default(),
        };
        let raise_all = |lambda: &mut [Schedule], mu: &mut [Schedule]| {
            lambda.iter_mut().chain(mu.iter_mut()).for_each(|s| s.increase(settings));
            lambda.iter().all(|s| s.value >= settings.reg_max)
        };
        if !backward.run(&lin, &reg, settings, &mut policy)? {
            let exhausted = raise_all(&mut lambda, &mut mu);
            entry.time = t0.elapsed();
            report(settings, &entry);
            log.push(entry);
            if exhausted {
                status = Status::NoProgress;
                break;
            }
            continue;
        }
        let stats = backward.stats();
        for k in 0..tasks {
            entry.predicted[k] = predicted_decrease(&stats[k], 1.0);
        }
        // A task is done when below its absolute tolerance, or when neither the last change nor
        // the model's prediction (trusted only with negligible regularization, which would
        // otherwise shrink it) reaches the relative tolerance.
        let satisfied = |k: usize, change: f64| {
            let undamped = reg[k].lambda <= TRUSTED_REGULARIZATION && reg[k].mu <= TRUSTED_REGULARIZATION;
            costs[k] < settings.tol_abs
                || (undamped && change <= settings.tol_rel * costs[k] && entry.predicted[k] <= settings.tol_rel * costs[k])
        };
        if (0..tasks).all(|k| satisfied(k, 0.0)) {
            entry.time = t0.elapsed();
            report(settings, &entry);
            log.push(entry);
            status = Status::Converged;
            break;
        }
        search.run(problem, &mut ws, &nominal, &costs, &policy, stats, settings)?;
        entry.rollouts = search.rollouts;
        entry.steps.copy_from_slice(&search.steps);
        for (row, src) in entry.after_task.iter_mut().zip(&search.after_task) {
            row.copy_from_slice(src);
        }
        if search.steps.iter().all(|&s| s == 0.0) {
            let exhausted = raise_all(&mut lambda, &mut mu);
            entry.time = t0.elapsed();
            report(settings, &entry);
            log.push(entry);
            if exhausted {
                status = Status::NoProgress;
                break;
            }
            continue;
        }
        for k in 0..tasks {
            if search.steps[k] > 0.0 {
                lambda[k].decrease(settings);
                mu[k].decrease(settings);
            } else if entry.predicted[k] > negligible(costs[k]) {
                lambda[k].increase(settings);
                mu[k].increase(settings);
            }
        }
        let converged = (0..tasks).all(|k| satisfied(k, (costs[k] - search.costs[k]).abs()) || search.costs[k] < settings.tol_abs);
        std::mem::swap(&mut nominal, &mut search.best);
        costs.copy_from_slice(&search.costs);
        for (g, p) in gains.iter_mut().zip(&policy.gains) {
            g.copy_from(p);
        }
        linearized = false;
        entry.accepted = true;
        entry.costs.copy_from_slice(&costs);
        entry.time = t0.elapsed();
        report(settings, &entry);
        log.push(entry);
        if converged {
            status = Status::Converged;
            break;
        }
    }
    Ok(Solution {
        status,
        trajectory: nominal,
        gains,
        costs,
        task_names: problem.task_names(),
        iterations: log.len(),
        log,
        solve_time: start.elapsed(),
    })
}

fn report(settings: &Settings, e: &IterationLog) {
    if !settings.verbose {
        return;
    }
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:9.3e}")).collect::<Vec<_>>().join(" ");
    eprintln!(
        "{:4} {} costs [{}] lambda [{}] mu [{}] steps [{}] rollouts {:2} {:7.2} ms",
        e.iteration,
        if e.accepted { "+" } else { "-" },
        list(&e.costs),
        list(&e.lambda),
        list(&e.mu),
        e.steps.iter().map(|s| format!("{s:.3}")).collect::<Vec<_>>().join(" "),
        e.rollouts,
        e.time.as_secs_f64() * 1e3
    );
}
