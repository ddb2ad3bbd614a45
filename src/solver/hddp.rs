//! HDDP: the hierarchical solver of the paper (Algorithms 1 and 2).

use super::backward::{Backward, TaskRegularization, TaskStats};
use super::driver::{self, BackwardPass};
use super::linearize::Linearization;
use super::settings::Settings;
use super::solution::Solution;
use super::trajectory::Policy;
use crate::dynamics::DiscreteDynamics;
use crate::error::Result;
use crate::problem::Problem;

impl BackwardPass for Backward {
    fn run(&mut self, lin: &Linearization, reg: &[TaskRegularization], settings: &Settings, policy: &mut Policy) -> Result<bool> {
        match Backward::run(self, lin, reg, settings.rank_tol, policy) {
            Ok(()) => Ok(true),
            Err(crate::Error::Numerical { .. }) => Ok(false),
            Err(e) => Err(e),
        }
    }

    fn stats(&self) -> &[TaskStats] {
        &self.stats
    }
}

/// Hierarchical Differential Dynamic Programming: strict priorities, task 1 first.
pub struct Hddp<D: DiscreteDynamics> {
    problem: Problem<D>,
    settings: Settings,
    backward: Backward,
}

impl<D: DiscreteDynamics> Hddp<D> {
    /// A solver for `problem` (its workspaces allocated here, once).
    pub fn new(problem: Problem<D>, settings: Settings) -> Result<Self> {
        settings.validate()?;
        let backward = Backward::new(problem.tasks.len(), problem.dynamics.nx(), problem.dynamics.nu());
        Ok(Hddp { problem, settings, backward })
    }

    /// Solves from the problem's initial controls.
    pub fn solve(&mut self) -> Result<Solution> {
        driver::solve(&mut self.problem, &self.settings, &mut self.backward)
    }

    /// The problem.
    pub fn problem(&self) -> &Problem<D> {
        &self.problem
    }

    /// The problem, to change initial controls or inspect tasks between solves.
    pub fn problem_mut(&mut self) -> &mut Problem<D> {
        &mut self.problem
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The problem back.
    pub fn into_problem(self) -> Problem<D> {
        self.problem
    }

    /// Injects a deliberate fault into the backward pass (tests only).
    #[cfg(test)]
    pub(crate) fn inject(&mut self, fault: super::backward::Fault) {
        self.backward.fault = fault;
    }
}
