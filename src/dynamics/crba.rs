//! Composite rigid-body algorithm: the joint-space mass matrix `M(q)`.

use super::check_inputs;
use crate::error::Result;
use crate::model::{Data, Model};
use nalgebra::DMatrix;

/// Joint-space mass matrix `M(q)` (full and symmetric), written into (and returned from)
/// `data.mass_matrix`.
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DMatrix<f64>> {
    check_inputs(model, data, &[("q", q)])?;
    super::kinematics::placements(model, data, q);
    for (i, joint) in model.joints().iter().enumerate() {
        data.composite[i] = joint.inertia;
    }
    let joints = model.joints();
    for i in (0..joints.len()).rev() {
        // Force needed to accelerate the subtree of i along its own axis, carried to the root.
        let mut f = data.composite[i].apply(&joints[i].kind.subspace());
        let mut j = i;
        loop {
            let m = joints[j].kind.subspace().dot_force(&f);
            data.mass_matrix[(i, j)] = m;
            data.mass_matrix[(j, i)] = m;
            match joints[j].parent {
                Some(p) => {
                    f = data.parent_placements[j].act_force(&f);
                    j = p;
                }
                None => break,
            }
        }
        if let Some(p) = joints[i].parent {
            let moved = data.composite[i].transformed(&data.parent_placements[i]);
            data.composite[p] = data.composite[p].combined(&moved);
        }
    }
    for (i, a) in model.armature().iter().enumerate() {
        data.mass_matrix[(i, i)] += a;
    }
    Ok(&data.mass_matrix)
}
