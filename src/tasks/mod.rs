//! Tasks: the cost terms of a hierarchy, `G(X, U) = sum_i phi(x_i, u_i) + phi_N(x_N)` (eq. 2).
//!
//! A [`Task`] has a running cost `phi` (steps `0..N`) and/or a final cost `phi_N`, with
//! gradients and Hessians in `x` and `u`. Derivatives are *added*, scaled, into a
//! [`Quadratic`] that the solver preallocates and zeroes, so that a weighted sum of tasks costs
//! nothing extra and no evaluation allocates.
//!
//! Provided: [`FrameReach`] (squared distance of a frame to a target), [`Effort`] (squared
//! torques, optionally about a reference such as gravity compensation), [`StatePosture`]
//! (squared joint-space error of `q` and/or `v`), [`JointLimits`] (a C1 hinge on the joints'
//! position and velocity limits), [`LinearResidual`] (linear least squares), and
//! [`WeightedSum`] (the weighted baselines).
//! Implement [`Task`] for anything else.

/// Implements [`Task`] for a type whose cost depends on the state only and is the same
/// function at every step and at the end; the type provides `name: String`, `timing: Timing`
/// and the methods `cost(&mut self, x) -> Result<f64>` and
/// `add(&mut self, step, x, scale, out) -> Result<()>` (`step`: `Some(i)` for the running
/// cost at step `i`, `None` for the final cost); with `, residual` also `residual_len` and
/// `residual` (a cost that is a sum of squares, [`Task::final_residual`]).
macro_rules! state_task {
    ($ty:ty) => {
        state_task!($ty, {});
    };
    ($ty:ty, residual) => {
        state_task!($ty, {
            fn final_residual_len(&self) -> usize {
                self.residual_len()
            }

            fn final_residual(
                &mut self,
                x: &[f64],
                r: &mut nalgebra::DVector<f64>,
                jx: &mut nalgebra::DMatrix<f64>,
            ) -> $crate::Result<()> {
                self.residual(x, r, jx)
            }
        });
    };
    ($ty:ty, { $($extra:item)* }) => {
        impl $crate::tasks::Task for $ty {
            $($extra)*

            fn name(&self) -> &str {
                &self.name
            }

            fn timing(&self) -> $crate::tasks::Timing {
                self.timing
            }

            fn running_cost(&mut self, _i: usize, x: &[f64], _u: &[f64]) -> $crate::Result<f64> {
                self.cost(x)
            }

            fn add_running_derivatives(
                &mut self,
                _i: usize,
                x: &[f64],
                _u: &[f64],
                scale: f64,
                out: &mut $crate::tasks::Quadratic,
            ) -> $crate::Result<()> {
                self.add(Some(_i), x, scale, out)
            }

            fn final_cost(&mut self, x: &[f64]) -> $crate::Result<f64> {
                self.cost(x)
            }

            fn add_final_derivatives(
                &mut self,
                x: &[f64],
                scale: f64,
                out: &mut $crate::tasks::Quadratic,
            ) -> $crate::Result<()> {
                self.add(None, x, scale, out)
            }
        }
    };
}
pub(crate) use state_task;

mod effort;
mod limits;
mod posture;
mod reach;
mod residual;
mod weighted;

pub use effort::Effort;
pub use limits::{JointLimits, HOLD_ZONE};
pub use posture::StatePosture;
pub use reach::FrameReach;
pub use residual::LinearResidual;
pub use weighted::WeightedSum;

use crate::error::Result;
use nalgebra::{DMatrix, DVector};

/// When a task's cost applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Timing {
    /// Only at the final state `x_N` (`phi_N`).
    Final,
    /// At every step `0..N` (`phi`).
    Running,
    /// Both.
    Both,
}

impl Timing {
    /// Whether the running cost applies.
    pub fn running(self) -> bool {
        matches!(self, Timing::Running | Timing::Both)
    }

    /// Whether the final cost applies.
    pub fn final_(self) -> bool {
        matches!(self, Timing::Final | Timing::Both)
    }
}

/// Second-order model of a function of `(x, u)` at one point: its gradient and Hessian, each
/// field named by the derivative it holds (`xx` is `d2/dx2`, `ux` is `d2/du dx`, nu x nx).
///
/// Tasks add their cost's derivatives `l` into one (for final costs the `u` parts stay zero);
/// the solvers hold the Q-function of eq. (7) in the same type (`q.uu` is `Q_uu`).
#[derive(Clone, Debug, PartialEq)]
pub struct Quadratic {
    /// `d/dx` (nx).
    pub x: DVector<f64>,
    /// `d/du` (nu).
    pub u: DVector<f64>,
    /// `d2/dx2` (nx x nx).
    pub xx: DMatrix<f64>,
    /// `d2/du2` (nu x nu).
    pub uu: DMatrix<f64>,
    /// `d2/du dx` (nu x nx).
    pub ux: DMatrix<f64>,
}

impl Quadratic {
    /// Zeros for state dimension `nx` and control dimension `nu`.
    pub fn zeros(nx: usize, nu: usize) -> Self {
        Quadratic {
            x: DVector::zeros(nx),
            u: DVector::zeros(nu),
            xx: DMatrix::zeros(nx, nx),
            uu: DMatrix::zeros(nu, nu),
            ux: DMatrix::zeros(nu, nx),
        }
    }

    /// Adds the Gauss-Newton model of `(c / 2) |r|^2` for a residual `r` with Jacobians
    /// `jx = dr/dx` and `ju = dr/du` (`None`: no control dependence): gradient `c J^T r`,
    /// curvature `c J^T J`. A cost `w |r|^2` scaled by `s` takes `c = 2 s w`.
    pub fn add_gauss_newton(&mut self, c: f64, r: &DVector<f64>, jx: &DMatrix<f64>, ju: Option<&DMatrix<f64>>) {
        self.x.gemv_tr(c, jx, r, 1.0);
        self.xx.gemm_tr(c, jx, jx, 1.0);
        if let Some(ju) = ju {
            self.u.gemv_tr(c, ju, r, 1.0);
            self.uu.gemm_tr(c, ju, ju, 1.0);
            self.ux.gemm_tr(c, ju, jx, 1.0);
        }
    }

    /// Sets every entry to zero (on the contiguous storage: a `memset`, where nalgebra's `fill`
    /// walks an iterator).
    pub fn clear(&mut self) {
        self.x.as_mut_slice().fill(0.0);
        self.u.as_mut_slice().fill(0.0);
        for m in [&mut self.xx, &mut self.uu, &mut self.ux] {
            m.as_mut_slice().fill(0.0);
        }
    }
}

/// One task of a hierarchy (or one term of a weighted sum).
///
/// Methods take `&mut self` so that a task can keep preallocated scratch memory (a kinematics
/// workspace, say); `i` is the time step, so costs may vary along the horizon.
pub trait Task: Send {
    /// A short name for logs and reports.
    fn name(&self) -> &str;

    /// Whether the task has a running and/or a final cost.
    fn timing(&self) -> Timing;

    /// `phi(x_i, u_i)`; called only when [`Timing::running`] (default: none, 0).
    fn running_cost(&mut self, _i: usize, _x: &[f64], _u: &[f64]) -> Result<f64> {
        Ok(0.0)
    }

    /// Adds `scale *` the derivatives of `phi(x_i, u_i)` into `out` (default: none).
    fn add_running_derivatives(
        &mut self,
        _i: usize,
        _x: &[f64],
        _u: &[f64],
        _scale: f64,
        _out: &mut Quadratic,
    ) -> Result<()> {
        Ok(())
    }

    /// `phi_N(x_N)`; called only when [`Timing::final_`] (default: none, 0).
    fn final_cost(&mut self, _x: &[f64]) -> Result<f64> {
        Ok(0.0)
    }

    /// Adds `scale *` the derivatives of `phi_N(x_N)` into `out`, its `u` parts untouched
    /// (default: none).
    fn add_final_derivatives(&mut self, _x: &[f64], _scale: f64, _out: &mut Quadratic) -> Result<()> {
        Ok(())
    }

    /// Length of the residual `r` when the final cost is a sum of squares `phi_N = |r(x_N)|^2`
    /// (default 0: it is not, or the task does not say). The solver then knows where the
    /// task's cost is zero and how it moves, which [`crate::solver::Settings::use_slack`],
    /// `final_pull` and `lagrangian_curvature` (its multipliers) need.
    fn final_residual_len(&self) -> usize {
        0
    }

    /// Writes `r(x_N)` into `r` and `dr/dx` into `jx` (`final_residual_len x nx`); called only
    /// when [`Task::final_residual_len`] is not 0.
    fn final_residual(&mut self, _x: &[f64], _r: &mut DVector<f64>, _jx: &mut DMatrix<f64>) -> Result<()> {
        Ok(())
    }

    /// Length of the residual `c(x_N)` whose square is the task's final cost in the static
    /// problem that places the final pull's target (`docs/hddp-derivation.md` 6.7): a final
    /// least-squares task's own residual (the default), or, for a task that is not one (it has
    /// a running cost too, or a residual only piecewise smooth) but whose final part the final
    /// posture must respect, that part's: above the pull's block such a task is a constraint of
    /// the static problem. 0: none.
    fn final_constraint_len(&self) -> usize {
        self.final_residual_len()
    }

    /// Writes that residual into `r` and its Jacobian into `jx` (`final_constraint_len x
    /// nx`); called only when [`Task::final_constraint_len`] is not 0. Default: the final
    /// residual.
    fn final_constraint(&mut self, x: &[f64], r: &mut DVector<f64>, jx: &mut DMatrix<f64>) -> Result<()> {
        self.final_residual(x, r, jx)
    }

    /// Whether the task holds state coordinates near bounds one-sidedly: only against the
    /// tasks below pushing them outwards, which it learns from [`Task::set_push`] (joint
    /// limits; `docs/hddp-derivation.md` 2.7). Default: no.
    fn one_sided(&self) -> bool {
        false
    }

    /// For a [`Task::one_sided`] task: the direction in which the tasks below it would move
    /// each state coordinate at `step` (`Some(i)`: the running cost's step `i`; `None`: the
    /// final state), from the last backward pass: `push[j] > 0` up, `< 0` down, 0 no
    /// agreement (see [`crate::solver::Hierarchical`]). The task's next models use it.
    /// Default: ignored.
    fn set_push(&mut self, _step: Option<usize>, _push: &[f64]) {}

    /// For a [`Task::one_sided`] task: forgets every push ([`Task::set_push`]) and makes room
    /// for those of `horizon` steps, as when a solve starts or its trajectory and hierarchy
    /// are replaced (the final pull); the iterations then allocate nothing. Default: nothing.
    fn clear_push(&mut self, _horizon: usize) {}

    /// For a [`Task::one_sided`] task: holds again (both ways) each coordinate at `step` that
    /// its push frees and that the linear step `dx` from `x` takes past its bound; `true` if
    /// any was. The solver asks it after a backward pass, then computes the task's models and
    /// the pass again: the freed set then agrees with the step the pass takes. Default: none.
    fn hold_against(&mut self, _step: Option<usize>, _x: &[f64], _dx: &[f64]) -> bool {
        false
    }

    /// The box `lower <= x <= upper` on the state that the task keeps, if it is one (joint
    /// limits): the final pull's moves of the nominal stay inside it. Default: none.
    fn state_bounds(&self) -> Option<(&[f64], &[f64])> {
        None
    }
}

/// Whether `task` is a final least-squares task: a final cost `|r(x_N)|^2` that gives its
/// residual ([`Task::final_residual`]), as the solver's slack, final pull and Lagrangian
/// curvature need.
pub(crate) fn is_final_square(task: &dyn Task) -> bool {
    task.timing().final_() && task.final_residual_len() > 0
}

/// Checks a task weight: finite and positive (the one check of every task's weight).
pub fn check_weight(what: &str, w: f64) -> Result<()> {
    if !(w > 0.0 && w.is_finite()) {
        return Err(crate::Error::invalid(what, format!("{w}; a weight must be finite and > 0")));
    }
    Ok(())
}
