//! Rigid-body algorithms on a [`Model`] writing into its [`Data`]: forward kinematics, frame
//! Jacobians, inverse dynamics (RNEA), the mass matrix (CRBA), forward dynamics (ABA) and the
//! discrete-time step used by the solver.
//!
//! Conventions: `q` in rad (revolute) or m (prismatic), `v = dq/dt`, `tau` in N m or N;
//! spatial quantities as in [`crate::spatial`]; gravity is the model's (default `-9.81 z`),
//! entered as a base acceleration `a_0 = -g`.
//!
//! Every function checks the lengths and finiteness of its inputs and returns an error
//! rather than panicking or producing NaN.

mod aba;
mod crba;
mod discrete;
mod frame;
mod kinematics;
mod linear;
mod rnea;

pub use aba::aba;
pub use crba::crba;
pub(crate) use discrete::check_jacobian_shapes;
pub use discrete::{DiscreteDynamics, EulerWorkspace, SemiImplicitEuler, FD_STEP};
pub use frame::{FrameKinematics, ModelFrame};
pub use kinematics::{forward_kinematics, frame_jacobian, frame_placement, update_frame_placements, world_placement};
pub use linear::LinearSystem;
pub use rnea::{gravity_torques, rnea};

use crate::error::{check_vector, Error, Result};
use crate::model::{Data, Model};

/// Checks that `data` belongs to `model` and that every named vector has length `nv` and is finite.
pub(crate) fn check_inputs(model: &Model, data: &Data, vectors: &[(&str, &[f64])]) -> Result<()> {
    if !data.fits(model) {
        return Err(Error::invalid("data", "this Data was created for another model; use model.create_data()"));
    }
    for (what, x) in vectors {
        check_vector(what, x, model.nv())?;
    }
    Ok(())
}
