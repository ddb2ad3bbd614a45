//! Experiments from the literature, as problem builders on the compiled robots: shared by the
//! benchmarks, the tests and `hddp reproduce`. Not part of the solver: a user's own problems
//! are built the same way, from [`crate::problem::Problem`] and [`crate::tasks`].
//!
//! - [`paper`]: section V of the HDDP paper (Romano, Del Prete, Mansard, Nori, ICRA 2015) on
//!   the CoMan upper body.

pub mod paper;
