//! Articulated-body algorithm (Featherstone): forward dynamics `a = M(q)^-1 (tau - b(q, v))`.
//!
//! ABA is O(n) and needs no matrix factorisation, which makes it the natural forward dynamics
//! for rollouts; CRBA + Cholesky is O(n^3) and is only worth it when `M` is needed anyway.

use super::check_inputs;
use crate::error::{Error, Result};
use crate::model::{Data, Model};
use crate::spatial::{Force, Motion};
use nalgebra::{DVector, Vector3};

/// Joint accelerations produced by torques `tau` at state `(q, v)`, gravity included.
/// Written into (and returned from) `data.ddq`.
///
/// Fails with [`Error::Numerical`] when a joint drives a subtree without inertia along its
/// axis (the mass matrix is singular).
pub fn aba<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], tau: &[f64]) -> Result<&'d DVector<f64>> {
    check_inputs(model, data, &[("q", q), ("v", v), ("tau", tau)])?;
    super::kinematics::placements(model, data, q);
    let joints = model.joints();
    for (i, joint) in joints.iter().enumerate() {
        let s = joint.kind.subspace();
        let v_parent = joint.parent.map_or(Motion::zero(), |p| data.velocities[p]);
        let vj = s.scale(v[i]);
        let vi = data.parent_placements[i].inv_act_motion(&v_parent).add(&vj);
        data.velocities[i] = vi;
        data.bias_accelerations[i] = vi.cross_motion(&vj);
        data.articulated[i] = joint.inertia.matrix();
        data.articulated_bias[i] = vi.cross_force(&joint.inertia.apply(&vi)).to_vector();
    }
    for i in (0..joints.len()).rev() {
        let s = joints[i].kind.subspace().to_vector();
        let u = data.articulated[i] * s;
        let d = s.dot(&u) + model.armature()[i];
        if !(d > 0.0) || !d.is_finite() {
            return Err(Error::Numerical {
                what: "aba".into(),
                message: format!(
                    "joint '{}' moves a subtree with no inertia along its axis (D = {d}); give its links mass and inertia, or lock the joint",
                    joints[i].name
                ),
            });
        }
        data.u_columns[i] = u;
        data.d_inverse[i] = 1.0 / d;
        data.u_scalars[i] = tau[i] - s.dot(&data.articulated_bias[i]);
        if let Some(p) = joints[i].parent {
            let ia = data.articulated[i] - u * u.transpose() / d;
            let c = data.bias_accelerations[i].to_vector();
            let pa = data.articulated_bias[i] + ia * c + u * (data.u_scalars[i] / d);
            let x_inv = data.parent_placements[i].inverse().motion_matrix();
            data.articulated[p] += x_inv.transpose() * ia * x_inv;
            let f = data.parent_placements[i].act_force(&Force::from_vector(&pa));
            data.articulated_bias[p] += f.to_vector();
        }
    }
    let base_acc = Motion::new(-model.gravity(), Vector3::zeros());
    for (i, joint) in joints.iter().enumerate() {
        let a_parent = joint.parent.map_or(base_acc, |p| data.accelerations[p]);
        let a = data.parent_placements[i].inv_act_motion(&a_parent).add(&data.bias_accelerations[i]);
        let qdd = (data.u_scalars[i] - data.u_columns[i].dot(&a.to_vector())) * data.d_inverse[i];
        data.ddq[i] = qdd;
        data.accelerations[i] = a.add(&joint.kind.subspace().scale(qdd));
    }
    Ok(&data.ddq)
}
