//! The optimal-control problem with a task hierarchy (eq. 3): dynamics, initial state, horizon,
//! tasks in priority order and the initial control trajectory; and [`mod@file`], the problem
//! files that describe one on a compiled robot ([`ProblemSpec`]).

pub mod file;

pub use file::{ProblemFile, ProblemSpec, SpecError};

use crate::dynamics::DiscreteDynamics;
use crate::error::{check_vector, Error, Result};
use crate::model::Model;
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
    pub(crate) bounds: Option<ControlBounds>,
    /// How many initial control entries were outside the bounds and clamped.
    clamped_initial: usize,
}

/// Box bounds on the controls, `lower <= u_i <= upper` at every step (N m for torques): hard
/// constraints at every priority level of HDDP (`docs/hddp-derivation.md`, section 2.6).
#[derive(Clone, Debug, PartialEq)]
pub struct ControlBounds {
    /// Lower bounds (nu).
    pub lower: DVector<f64>,
    /// Upper bounds (nu).
    pub upper: DVector<f64>,
}

impl ControlBounds {
    /// Checks `lower` and `upper` for `nu` controls: the right lengths, finite, `lower <= upper`.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>, nu: usize) -> Result<Self> {
        check_vector("control bounds: lower", &lower, nu)?;
        check_vector("control bounds: upper", &upper, nu)?;
        for (j, (&l, &u)) in lower.iter().zip(&upper).enumerate() {
            if !(l.is_finite() && u.is_finite()) {
                return Err(Error::invalid(
                    format!("control bounds of control {j}"),
                    format!("[{l}, {u}]; bounds must be finite (leave a control unbounded with a large bound, or no bounds)"),
                ));
            }
            if l > u {
                return Err(Error::invalid(
                    format!("control bounds of control {j}"),
                    format!("lower {l} > upper {u}; the lower bound must not exceed the upper"),
                ));
            }
        }
        Ok(ControlBounds { lower: DVector::from_vec(lower), upper: DVector::from_vec(upper) })
    }

    /// `-limits <= u <= limits`, from limits that must be finite and > 0 (torque limits).
    pub fn symmetric(limits: &[f64]) -> Result<Self> {
        if let Some(j) = limits.iter().position(|&l| !(l > 0.0 && l.is_finite())) {
            return Err(Error::invalid(
                format!("control limit of control {j}"),
                format!("{}; a limit must be finite and > 0 (the bounds are -limit..limit)", limits[j]),
            ));
        }
        Self::new(limits.iter().map(|l| -l).collect(), limits.to_vec(), limits.len())
    }

    /// The symmetric bounds of `model`'s joint effort limits (the URDF's `<limit effort>`:
    /// torques, or forces for prismatic joints); an error naming the first joint without one.
    pub fn from_effort_limits(model: &Model) -> Result<Self> {
        let joints = model.joints();
        if let Some(j) = joints.iter().find(|j| !(j.limits.effort > 0.0 && j.limits.effort.is_finite())) {
            return Err(Error::invalid(
                "effort limits",
                format!(
                    "the URDF gives joint '{}' no effort limit (<limit effort=...>); give the limits as numbers instead",
                    j.name
                ),
            ));
        }
        Self::symmetric(&joints.iter().map(|j| j.limits.effort).collect::<Vec<_>>())
    }

    /// `u` clamped into the box, in place; returns how many entries moved.
    pub fn clamp(&self, u: &mut DVector<f64>) -> usize {
        let mut moved = 0;
        for ((v, &l), &h) in u.iter_mut().zip(&self.lower).zip(&self.upper) {
            let c = v.clamp(l, h);
            if c != *v {
                moved += 1;
                *v = c;
            }
        }
        moved
    }

    /// Whether `u_j` is at one of its bounds (within `1e-9` of the bound's magnitude, or of 1).
    pub fn active(&self, j: usize, u: f64) -> bool {
        let tol = |b: f64| 1e-9 * b.abs().max(1.0);
        u <= self.lower[j] + tol(self.lower[j]) || u >= self.upper[j] - tol(self.upper[j])
    }

    /// For each control, at how many of `controls` it is at one of its bounds ([`Self::active`]).
    pub fn active_counts(&self, controls: &[DVector<f64>]) -> Vec<usize> {
        let mut counts = vec![0; self.lower.len()];
        for u in controls {
            for (j, (count, &v)) in counts.iter_mut().zip(u.iter()).enumerate() {
                *count += usize::from(self.active(j, v));
            }
        }
        counts
    }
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
        Ok(Problem {
            dynamics,
            x0: DVector::from_vec(x0),
            horizon,
            tasks,
            initial_controls,
            bounds: None,
            clamped_initial: 0,
        })
    }

    /// Adds box bounds on the controls at every step (see [`ControlBounds`]; solved by HDDP,
    /// whose every task then steps only within them). Initial controls outside them are
    /// clamped into them ([`Self::clamped_initial_controls`] says how many entries).
    pub fn with_control_bounds(mut self, bounds: ControlBounds) -> Result<Self> {
        check_vector("control bounds: lower", bounds.lower.as_slice(), self.dynamics.nu())?;
        self.bounds = Some(bounds);
        self.clamp_initial();
        Ok(self)
    }

    /// The control bounds, if any.
    pub fn control_bounds(&self) -> Option<&ControlBounds> {
        self.bounds.as_ref()
    }

    /// How many entries of the initial controls were outside the bounds and clamped (by
    /// [`Self::with_control_bounds`] or when the initial controls were last set).
    pub fn clamped_initial_controls(&self) -> usize {
        self.clamped_initial
    }

    fn clamp_initial(&mut self) {
        self.clamped_initial = match &self.bounds {
            Some(b) => self.initial_controls.iter_mut().map(|u| b.clamp(u)).sum(),
            None => 0,
        };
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
        self.clamp_initial();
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
