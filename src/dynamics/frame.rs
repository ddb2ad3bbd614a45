//! Position kinematics of one frame behind a trait, as [`super::DiscreteDynamics`] is for the
//! dynamics: tasks such as [`crate::tasks::FrameReach`] take any implementation, the native
//! model's ([`ModelFrame`]) or a compiled robot's ([`crate::robots::RobotFrame`]).
//!
//! Convention: `h(q)` is the frame origin in world coordinates (m) and `J = dh/dq` its
//! `3 x nq` Jacobian, the linear rows of the local world-aligned frame Jacobian.

use super::{frame_jacobian, world_placement};
use crate::error::{check_vector, Result};
use crate::model::{Data, FrameId, Model};
use nalgebra::{Matrix3xX, Vector3};

/// The world position of one frame and its Jacobian in the joint coordinates.
///
/// Methods take `&mut self` so that an implementation keeps its scratch memory (a model's
/// `Data`, a generated function's work arrays): one value per thread, no allocation per call.
pub trait FrameKinematics: Send {
    /// The frame's name.
    fn frame_name(&self) -> &str;

    /// Number of joint coordinates `q`.
    fn nq(&self) -> usize;

    /// The frame origin `h(q)` in world coordinates, m.
    fn position(&mut self, q: &[f64]) -> Result<Vector3<f64>>;

    /// `h(q)`, and its Jacobian `dh/dq` written into `jacobian` (`3 x nq`).
    fn position_jacobian(&mut self, q: &[f64], jacobian: &mut Matrix3xX<f64>) -> Result<Vector3<f64>>;
}

/// A frame of the native [`Model`], with its own copy of the model and its workspace.
#[derive(Clone, Debug)]
pub struct ModelFrame {
    name: String,
    model: Box<Model>,
    data: Box<Data>,
    frame: FrameId,
}

impl ModelFrame {
    /// Frame `name` of `model`; fails with the model's frame names if there is none.
    pub fn new(model: &Model, name: &str) -> Result<Self> {
        let frame = model.frame_id(name)?;
        Ok(ModelFrame {
            name: name.to_string(),
            model: Box::new(model.clone()),
            data: Box::new(model.create_data()),
            frame,
        })
    }
}

impl FrameKinematics for ModelFrame {
    fn frame_name(&self) -> &str {
        &self.name
    }

    fn nq(&self) -> usize {
        self.model.nv()
    }

    fn position(&mut self, q: &[f64]) -> Result<Vector3<f64>> {
        Ok(super::frame_placement(&self.model, &mut self.data, q, self.frame)?.translation)
    }

    fn position_jacobian(&mut self, q: &[f64], jacobian: &mut Matrix3xX<f64>) -> Result<Vector3<f64>> {
        check_vector("q", q, self.nq())?;
        if jacobian.ncols() != self.nq() {
            return Err(crate::Error::Dimension {
                what: "frame jacobian columns".into(),
                expected: self.nq(),
                got: jacobian.ncols(),
            });
        }
        // One kinematics pass: the Jacobian's, whose joint placements give the position.
        frame_jacobian(&self.model, &mut self.data, q, self.frame)?;
        jacobian.copy_from(&self.data.jacobian.rows(0, 3));
        Ok(world_placement(&self.model, &self.data, self.frame).translation)
    }
}
