//! # hddp: prioritized optimal control by Hierarchical Differential Dynamic Programming
//!
//! The crate follows the toolchain's pipeline:
//! - [`spatial`]: rigid transforms, spatial motions, forces and inertias;
//! - [`model`]: the immutable robot description (from URDF) and its preallocated [`model::Data`];
//! - [`dynamics`]: kinematics, RNEA, CRBA, ABA and the discrete step `x' = f(x, u)`.
//!
//! ## Conventions
//! Stated once, used everywhere: SI units; spatial vectors linear part first (as Pinocchio);
//! `aMb` maps frame-`b` coordinates to frame `a`; frame Jacobians in the local world-aligned
//! convention; state `x = (q, v)`, control `u = tau`, semi-implicit Euler steps
//! (see [`dynamics::SemiImplicitEuler`]); matrices are nalgebra's, column-major.

#![warn(missing_docs)]

pub mod dynamics;
pub mod error;
pub mod generated;
pub mod model;
pub mod paper;
pub mod problem;
pub mod solver;
pub mod spatial;
pub mod tasks;

pub use error::{Error, Result};
pub use model::{LoadOptions, Model};
