//! Solvers of prioritized optimal control: [`Hddp`] (the paper's method) and its baselines
//! [`Ilqr`] (one weighted cost) and [`DensePoc`] (the trajectory-level method HDDP replaces).
//!
//! All three are one [`Solver`]: the outer loop of Algorithm 2 (`outer_loop.rs`: linearize,
//! backward pass, lexicographic line search, per-task regularization, stopping rules) around
//! a [`BackwardPass`]: the hierarchical pass of Algorithm 1 ([`Hierarchical`]), the Riccati
//! recursion of iLQR ([`Riccati`]) or the dense cascade of POC ([`DenseCascade`]). The
//! Q-function algebra they share is in `qfunction.rs`. [`Settings`] are built and validated
//! apart; a solve returns a [`Solution`] with its per-iteration log.
//!
//! Conventions: the controls applied by a policy are
//! `u_i = u_bar_i + sum_k nu^(k) du_hat_i^(k) - K_i (x_i - x_bar_i)` (eq. 8 and section IV.B),
//! so the gains have the paper's sign. Regularization parameters are dimensionless (see
//! [`Settings`]). A solve never returns NaN: divergent rollouts are rejected, and the status
//! says why the solve stopped.

mod backward;
mod final_lock;
mod final_optimum;
mod final_pull;
mod hierarchical;
mod lagrangian;
mod linalg;
mod line_search;
mod linearize;
mod outer_loop;
mod parallel;
mod poc;
mod qfunction;
mod riccati;
mod settings;
mod slack;
mod solution;
#[cfg(test)]
mod tests;
mod trajectory;

pub use backward::{BackwardOutcome, BackwardPass};
pub use hierarchical::Hierarchical;
pub use line_search::{higher_bound, COST_ROUNDOFF};
pub use outer_loop::Solver;
pub use parallel::{MAX_THREADS, SPIN_BEFORE_PARKING};
pub use poc::{memory_gib as dense_poc_memory_gib, DenseCascade, MAX_MEMORY_GIB as DENSE_POC_MAX_MEMORY_GIB};
pub use riccati::Riccati;
pub use settings::{LineSearchKind, Settings, SettingsBuilder};
pub use solution::{IterationLog, PhaseTimes, Solution, Status};
pub use trajectory::Trajectory;

/// Hierarchical Differential Dynamic Programming: strict priorities, task 1 first.
pub type Hddp<D> = Solver<D, Hierarchical>;

/// iLQR on a problem with exactly one task (use [`crate::tasks::WeightedSum`] for a weighted
/// hierarchy): the paper's baseline of Table II.
pub type Ilqr<D> = Solver<D, Riccati>;

/// Dense prioritized optimal control (POC, Del Prete et al. 2014): open loop, `O((mN)^3)` per
/// iteration; allocates `O((mN)^2)` memory per task.
pub type DensePoc<D> = Solver<D, DenseCascade>;

#[cfg(test)]
impl<D: crate::dynamics::DiscreteDynamics> Hddp<D> {
    /// Injects a deliberate fault into the backward pass (tests only).
    pub(crate) fn inject(&mut self, fault: hierarchical::Fault) {
        self.backward.fault = fault;
    }
}
