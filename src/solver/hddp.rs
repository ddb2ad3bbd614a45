//! HDDP: the hierarchical solver of the paper (Algorithms 1 and 2).

use super::backward::{Backward, TaskRegularization, TaskStats};
use super::driver::{solver_api, BackwardPass, Engine};
use super::linearize::Linearization;
use super::settings::Settings;
use super::solution::{Solution, Status};
use super::trajectory::Trajectory;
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
    engine: Engine<D, Backward>,
}

impl<D: DiscreteDynamics> Hddp<D> {
    /// A solver for `problem`, its workspaces allocated here once.
    pub fn new(problem: Problem<D>, settings: Settings) -> Result<Self> {
        let backward = Backward::new(problem.tasks.len(), problem.dynamics.nx(), problem.dynamics.nu());
        let engine = Engine::new(&problem, &settings, backward)?;
        Ok(Hddp { problem, settings, engine })
    }

    /// Injects a deliberate fault into the backward pass (tests only).
    #[cfg(test)]
    pub(crate) fn inject(&mut self, fault: super::backward::Fault) {
        self.engine.backward.fault = fault;
    }
}

solver_api!(Hddp, Backward);
