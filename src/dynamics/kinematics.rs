//! Forward kinematics, frame placements and frame Jacobians.

use super::check_inputs;
use crate::error::Result;
use crate::model::{Data, FrameId, Model};
use crate::spatial::{Motion, Se3};

/// Joint placements `liMi(q)` and `oMi(q)` for configuration `q` (no velocities).
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) -> Result<()> {
    check_inputs(model, data, &[("q", q)])?;
    placements(model, data, q);
    Ok(())
}

/// Fills `data.parent_placements` and `data.placements`; inputs already checked.
pub(crate) fn placements(model: &Model, data: &mut Data, q: &[f64]) {
    for (i, joint) in model.joints().iter().enumerate() {
        let li_m_i = joint.placement.compose(&joint.kind.transform(q[i]));
        data.placements[i] = match joint.parent {
            Some(p) => data.placements[p].compose(&li_m_i),
            None => li_m_i,
        };
        data.parent_placements[i] = li_m_i;
    }
}

/// World placements of every frame, `data.frame_placements`, from the joint placements of the
/// last kinematics call (`forward_kinematics`, `rnea`, `aba`, ...).
pub fn update_frame_placements(model: &Model, data: &mut Data) {
    for (k, frame) in model.frames().iter().enumerate() {
        data.frame_placements[k] = match frame.parent {
            Some(j) => data.placements[j].compose(&frame.placement),
            None => frame.placement,
        };
    }
}

/// World placement `oMf(q)` of one frame.
pub fn frame_placement(model: &Model, data: &mut Data, q: &[f64], frame: FrameId) -> Result<Se3> {
    forward_kinematics(model, data, q)?;
    Ok(world_placement(model, data, frame))
}

/// World placement of `frame` from the joint placements of the last kinematics call (for
/// instance right after [`frame_jacobian`], which computes them), without redoing them.
pub fn world_placement(model: &Model, data: &Data, frame: FrameId) -> Se3 {
    let f = model.frame(frame);
    match f.parent {
        Some(j) => data.placements[j].compose(&f.placement),
        None => f.placement,
    }
}

/// Jacobian of `frame` at `q`, 6 x nv, in the *local world-aligned* convention: rows 0..3 map
/// `v` to the linear velocity of the frame origin, rows 3..6 to the angular velocity, both in
/// world axes. Written into (and returned from) `data.jacobian`.
pub fn frame_jacobian<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    frame: FrameId,
) -> Result<&'d nalgebra::DMatrix<f64>> {
    forward_kinematics(model, data, q)?;
    let o_m_f = world_placement(model, data, frame);
    data.jacobian.fill(0.0);
    if let Some(j) = model.frame(frame).parent {
        for &k in model.support(j) {
            // Joint axis as a world-frame motion, then shifted to the frame origin.
            let s = data.placements[k].act_motion(&model.joints()[k].kind.subspace());
            let col = Motion::new(s.linear + s.angular.cross(&o_m_f.translation), s.angular);
            data.jacobian.fixed_view_mut::<6, 1>(0, k).copy_from(&col.to_vector());
        }
    }
    Ok(&data.jacobian)
}
