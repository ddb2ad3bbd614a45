//! Solvers of prioritized optimal control: [`Hddp`] (the paper's method) and its baselines
//! [`Ilqr`] (one weighted cost) and [`DensePoc`] (the trajectory-level method HDDP replaces).
//!
//! Conventions: the controls applied by a policy are
//! `u_i = u_bar_i + sum_k nu^(k) du_hat_i^(k) - K_i (x_i - x_bar_i)` (eq. 8 and section IV.B),
//! so the gains have the paper's sign. Regularization parameters are dimensionless (see
//! [`Settings`]). A solve never returns NaN: divergent rollouts are rejected, and the status
//! says why the solve stopped.

mod backward;
mod driver;
mod hddp;
mod ilqr;
mod line_search;
mod linalg;
mod poc;
mod linearize;
mod settings;
mod solution;
#[cfg(test)]
mod tests;
mod trajectory;

pub use hddp::Hddp;
pub use ilqr::Ilqr;
pub use line_search::{higher_bound, COST_ROUNDOFF};
pub use poc::DensePoc;
pub use settings::{Settings, SettingsBuilder};
pub use solution::{IterationLog, PhaseTimes, Solution, Status};
pub use trajectory::Trajectory;
