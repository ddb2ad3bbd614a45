//! Recursive Newton-Euler algorithm: inverse dynamics `tau = M(q) a + b(q, v)`.

use super::check_inputs;
use crate::error::Result;
use crate::model::{Data, Model};
use crate::spatial::Motion;
use nalgebra::DVector;

/// Joint torques `tau` that produce acceleration `a` at state `(q, v)`, gravity included.
/// Written into (and returned from) `data.tau`.
pub fn rnea<'d>(model: &Model, data: &'d mut Data, q: &[f64], v: &[f64], a: &[f64]) -> Result<&'d DVector<f64>> {
    check_inputs(model, data, &[("q", q), ("v", v), ("a", a)])?;
    rnea_unchecked(model, data, q, Some(v), Some(a));
    Ok(&data.tau)
}

/// Gravity torques `g(q) = rnea(q, 0, 0)`: the torques that hold the robot still.
pub fn gravity_torques<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DVector<f64>> {
    check_inputs(model, data, &[("q", q)])?;
    rnea_unchecked(model, data, q, None, None);
    Ok(&data.tau)
}

/// RNEA with `v` or `a` absent meaning zero; inputs already checked.
fn rnea_unchecked(model: &Model, data: &mut Data, q: &[f64], v: Option<&[f64]>, a: Option<&[f64]>) {
    super::kinematics::placements(model, data, q);
    let base_acc = Motion::new(-model.gravity(), nalgebra::Vector3::zeros());
    for (i, joint) in model.joints().iter().enumerate() {
        let s = joint.kind.subspace();
        let li_m_i = &data.parent_placements[i];
        let (v_parent, a_parent) = match joint.parent {
            Some(p) => (data.velocities[p], data.accelerations[p]),
            None => (Motion::zero(), base_acc),
        };
        let vj = s.scale(v.map_or(0.0, |v| v[i]));
        let vi = li_m_i.inv_act_motion(&v_parent).add(&vj);
        let ai = li_m_i.inv_act_motion(&a_parent).add(&s.scale(a.map_or(0.0, |a| a[i]))).add(&vi.cross_motion(&vj));
        let inertia = &joint.inertia;
        data.forces[i] = inertia.apply(&ai).add(&vi.cross_force(&inertia.apply(&vi)));
        data.velocities[i] = vi;
        data.accelerations[i] = ai;
    }
    for (i, joint) in model.joints().iter().enumerate().rev() {
        data.tau[i] = joint.kind.subspace().dot_force(&data.forces[i]) + model.armature()[i] * a.map_or(0.0, |a| a[i]);
        if let Some(p) = joint.parent {
            let f = data.parent_placements[i].act_force(&data.forces[i]);
            data.forces[p] = data.forces[p].add(&f);
        }
    }
}
