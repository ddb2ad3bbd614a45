//! The optimal-control problem with a task hierarchy (eq. 3): dynamics, initial state, horizon,
//! tasks in priority order and the initial control trajectory; and [`file`], the problem
//! files that describe one on a compiled robot ([`ProblemSpec`]).

pub mod file;

pub use file::{ProblemFile, ProblemSpec, SpecError};

use crate::dynamics::DiscreteDynamics;
use crate::error::{check_vector, Error, Result};
use crate::tasks::Task;
use nalgebra::DVector;

/// `minimize G^(k)(X, U) for k = 1..K` in strict priority order, subject to
/// `x_{i+1} = f(x_i, u_i)`, `x_0` fixed, over `N` steps.
pub struct Problem<D: DiscreteDynamics> {
    pub(crate) dynamics: D,
    pub(crate) x0: DVector<f64>,
    pub(crate) horizon: usize,
    pub(crate) tasks: Vec<Box<dyn Task>>,
    pub(crate) initial_controls: Vec<DVector<f64>>,
}

impl<D: DiscreteDynamics> Problem<D> {
    /// A problem over `horizon` steps from `x0`, with `tasks` ordered from highest priority
    /// (task 1) to lowest, and every initial control equal to `u_init` (the paper starts from
    /// gravity compensation, which holds the robot still).
    pub fn new(dynamics: D, x0: Vec<f64>, horizon: usize, tasks: Vec<Box<dyn Task>>, u_init: Vec<f64>) -> Result<Self> {
        if horizon == 0 {
            return Err(Error::invalid("horizon", "N = 0; the horizon needs at least one step"));
        }
        if tasks.is_empty() {
            return Err(Error::invalid("hierarchy", "no task; give at least one"));
        }
        check_vector("x0", &x0, dynamics.nx())?;
        check_vector("initial control", &u_init, dynamics.nu())?;
        let initial_controls = vec![DVector::from_vec(u_init); horizon];
        Ok(Problem { dynamics, x0: DVector::from_vec(x0), horizon, tasks, initial_controls })
    }

    /// Replaces the initial controls by a whole trajectory (`N` vectors of length `nu`).
    pub fn with_initial_controls(mut self, controls: Vec<Vec<f64>>) -> Result<Self> {
        let controls: Vec<DVector<f64>> = controls.into_iter().map(DVector::from_vec).collect();
        self.set_initial_controls(&controls)?;
        Ok(self)
    }

    /// Sets the initial controls of the next solve (for instance to warm-start from a
    /// previous solution's controls).
    pub fn set_initial_controls(&mut self, controls: &[DVector<f64>]) -> Result<()> {
        if controls.len() != self.horizon {
            return Err(Error::Dimension {
                what: "initial controls".into(),
                expected: self.horizon,
                got: controls.len(),
            });
        }
        for (i, u) in controls.iter().enumerate() {
            check_vector(&format!("initial control {i}"), u.as_slice(), self.dynamics.nu())?;
        }
        for (dst, src) in self.initial_controls.iter_mut().zip(controls) {
            dst.copy_from(src);
        }
        Ok(())
    }

    /// The dynamics.
    pub fn dynamics(&self) -> &D {
        &self.dynamics
    }

    /// Initial state.
    pub fn x0(&self) -> &DVector<f64> {
        &self.x0
    }

    /// Number of steps `N`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Number of tasks `K`.
    pub fn num_tasks(&self) -> usize {
        self.tasks.len()
    }

    /// Task names in priority order.
    pub fn task_names(&self) -> Vec<String> {
        self.tasks.iter().map(|t| t.name().to_string()).collect()
    }

    /// The tasks. Mutable because evaluating a task uses its scratch memory: to read a
    /// reaching task's frame position, say, or to evaluate costs on another trajectory.
    pub fn tasks_mut(&mut self) -> &mut [Box<dyn Task>] {
        &mut self.tasks
    }
}
