//! # hddp: prioritized optimal control by Hierarchical Differential Dynamic Programming
//!
//! The crate follows the toolchain's pipeline (the codegen stage and `generated/` come before
//! it, `build.rs` compiles them into [`robots`]):
//! - [`spatial`]: rigid transforms, spatial motions, forces and inertias;
//! - [`model`]: the immutable robot description (from URDF) and its preallocated [`model::Data`];
//! - [`dynamics`]: kinematics, RNEA, CRBA, ABA, the discrete step `x' = f(x, u)` behind
//!   [`dynamics::DiscreteDynamics`] and frame kinematics behind [`dynamics::FrameKinematics`];
//! - [`robots`]: the robots compiled into this build (generated dynamics and kinematics);
//! - [`tasks`]: the cost terms of a hierarchy ([`tasks::Task`]);
//! - [`problem`]: a task hierarchy over a horizon, and problem files ([`problem::ProblemSpec`]);
//! - [`solver`]: HDDP and its baselines, one [`solver::Solver`] around three backward passes;
//! - [`experiments`]: the paper's experiments as problem builders.
//!
//! ## Conventions
//! Stated here for the whole crate:
//! - SI units (m, rad, s, kg, N, N m); gravity is the model's, `-9.81 z` by default.
//! - Spatial vectors linear part first, as Pinocchio: a motion is `(linear, angular)`, a force
//!   `(force, torque)`, both at the origin of the frame they are written in; a placement `aMb`
//!   maps frame-`b` coordinates to frame `a` ([`spatial`]).
//! - Frame Jacobians in the local world-aligned convention: rows 0..3 give the velocity of the
//!   frame origin, rows 3..6 the angular velocity, in world axes.
//! - State `x = (q, v)` (length `2 nv`), control `u = tau` (length `nv`); one step of length
//!   `dt` is semi-implicit Euler, `v' = v + dt a(q, v, u)` then `q' = q + dt v'`
//!   ([`dynamics::SemiImplicitEuler`]).
//! - A policy applies `u_i = u_bar_i + sum_k nu_k du_hat_i^(k) - K_i (x_i - x_bar_i)` (the
//!   paper's eq. 8 and section IV.B): gains have the paper's sign.
//! - Matrices are nalgebra's, column-major; `Quadratic::ux` and `Q_ux` are `nu x nx`.

#![warn(missing_docs)]

pub mod dynamics;
pub mod error;
pub mod experiments;
pub mod model;
pub mod problem;
pub mod robots;
pub mod solver;
pub mod spatial;
pub mod tasks;

pub use error::{Error, Result};
pub use model::{LoadOptions, Model};
