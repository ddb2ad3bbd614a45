//! The immutable description of a fixed-base robot (its kinematic tree, joints, inertias and
//! frames), kept apart from the preallocated workspace [`Data`] that the algorithms write into.
//!
//! Build one from a URDF with [`Model::from_urdf_file`]; every algorithm of
//! [`crate::dynamics`] then takes `(&Model, &mut Data, ...)` and allocates nothing.

mod data;
mod urdf;

pub use data::Data;
pub use urdf::LoadOptions;

use crate::error::{suggest, Error, Result};
use crate::spatial::{Inertia, Motion, Se3};
use nalgebra::{Unit, Vector3};

/// Standard gravity used by default, in m/s^2, along world -z (as Pinocchio).
pub const STANDARD_GRAVITY: f64 = 9.81;

/// The motion a one-degree-of-freedom joint allows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointKind {
    /// Rotation about a unit axis of the joint frame; `q` in rad. URDF `revolute` and `continuous`.
    Revolute {
        /// Unit rotation axis in the joint frame.
        axis: Unit<Vector3<f64>>,
    },
    /// Translation along a unit axis of the joint frame; `q` in m. URDF `prismatic`.
    Prismatic {
        /// Unit translation axis in the joint frame.
        axis: Unit<Vector3<f64>>,
    },
}

impl JointKind {
    /// Motion subspace `S` (a single column) in the joint frame: `v_joint = S * qdot`.
    #[inline]
    pub fn subspace(&self) -> Motion {
        match self {
            JointKind::Revolute { axis } => Motion::new(Vector3::zeros(), axis.into_inner()),
            JointKind::Prismatic { axis } => Motion::new(axis.into_inner(), Vector3::zeros()),
        }
    }

    /// The joint's own transform `M_J(q)` from its frame at `q = 0` to its frame at `q`.
    #[inline]
    pub fn transform(&self, q: f64) -> Se3 {
        match self {
            JointKind::Revolute { axis } => Se3::rotation_about(axis, q),
            JointKind::Prismatic { axis } => Se3::translation(axis.into_inner() * q),
        }
    }
}

/// Position, velocity and effort limits read from URDF `<limit>` (informative; the
/// dynamics do not enforce them). Absent values are infinite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lowest position (rad or m).
    pub lower: f64,
    /// Highest position (rad or m).
    pub upper: f64,
    /// Largest absolute velocity (rad/s or m/s).
    pub velocity: f64,
    /// Largest absolute effort (N m or N).
    pub effort: f64,
}

impl Default for JointLimits {
    fn default() -> Self {
        Self { lower: f64::NEG_INFINITY, upper: f64::INFINITY, velocity: f64::INFINITY, effort: f64::INFINITY }
    }
}

/// One actuated joint and the (lumped) body it carries.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    /// Index of the parent joint; `None` when the parent is the fixed world.
    pub parent: Option<usize>,
    /// Placement of this joint's frame (at `q = 0`) in its parent joint's frame.
    pub placement: Se3,
    /// Revolute or prismatic, with its axis.
    pub kind: JointKind,
    /// Inertia of everything rigidly attached after this joint, in the joint frame.
    pub inertia: Inertia,
    /// Limits from the URDF.
    pub limits: JointLimits,
}

/// What a frame marks in the original description.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameKind {
    /// A URDF link.
    Body,
    /// A moving joint (its frame, after the joint motion).
    Joint,
    /// A fixed or locked URDF joint.
    Fixed,
}

/// A named frame rigidly attached to a joint (or to the world).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Link or joint name.
    pub name: String,
    /// The joint it moves with; `None` for frames fixed to the world.
    pub parent: Option<usize>,
    /// Placement in the parent joint's frame (or in the world).
    pub placement: Se3,
    /// What the frame marks.
    pub kind: FrameKind,
}

/// Index of a frame in [`Model::frames`], obtained from [`Model::frame_id`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FrameId(pub usize);

/// A fixed-base kinematic tree of one-degree-of-freedom joints: `nq = nv = joints().len()`.
///
/// Joints are ordered so that a parent always precedes its children (depth first, children
/// of a link in alphabetical order of joint name, as Pinocchio's URDF parser does).
#[derive(Clone, Debug)]
pub struct Model {
    name: String,
    joints: Vec<Joint>,
    frames: Vec<Frame>,
    gravity: Vector3<f64>,
    /// Reflected rotor inertia of each joint, added to the mass matrix's diagonal.
    armature: Vec<f64>,
    /// Joint indices from each joint to the root (itself first), for Jacobians.
    supports: Vec<Vec<usize>>,
}

impl Model {
    /// Assembles a model from parts; `joints` must be in topological order.
    pub fn new(
        name: impl Into<String>,
        joints: Vec<Joint>,
        frames: Vec<Frame>,
        gravity: Vector3<f64>,
    ) -> Result<Model> {
        for (i, j) in joints.iter().enumerate() {
            if let Some(p) = j.parent {
                if p >= i {
                    return Err(Error::invalid(
                        "model",
                        format!("joint '{}' comes before its parent; order joints parents first", j.name),
                    ));
                }
            }
        }
        for f in &frames {
            if f.parent.is_some_and(|p| p >= joints.len()) {
                return Err(Error::invalid("model", format!("frame '{}' names a joint that does not exist", f.name)));
            }
        }
        let supports =
            (0..joints.len()).map(|i| std::iter::successors(Some(i), |&k| joints[k].parent).collect()).collect();
        let armature = vec![0.0; joints.len()];
        Ok(Model { name: name.into(), joints, frames, gravity, armature, supports })
    }

    /// The same model with armature (reflected rotor inertia, kg m^2; kg for a prismatic
    /// joint) added to the mass matrix's diagonal, as Pinocchio's `model.armature`: RNEA adds
    /// `armature_i a_i` to each torque, CRBA `armature_i` to `M_ii`, and ABA to each joint's
    /// articulated inertia along its axis. One value per joint, finite and >= 0.
    pub fn with_armature(mut self, armature: &[f64]) -> Result<Model> {
        if armature.len() != self.joints.len() {
            return Err(Error::invalid(
                "armature",
                format!("{} values for {} joints; give one per joint", armature.len(), self.joints.len()),
            ));
        }
        if let Some((i, a)) = armature.iter().enumerate().find(|(_, a)| !(a.is_finite() && **a >= 0.0)) {
            return Err(Error::invalid(
                "armature",
                format!("{a} for joint '{}'; an armature must be finite and >= 0", self.joints[i].name),
            ));
        }
        self.armature.copy_from_slice(armature);
        Ok(self)
    }

    /// Reflected rotor inertia of each joint (zeros unless set by [`Model::with_armature`]).
    pub fn armature(&self) -> &[f64] {
        &self.armature
    }

    /// Loads a URDF file (see [`LoadOptions`] for locking joints and gravity).
    pub fn from_urdf_file(path: impl AsRef<std::path::Path>, options: &LoadOptions) -> Result<Model> {
        urdf::load_file(path.as_ref(), options)
    }

    /// Loads a URDF document held in memory.
    pub fn from_urdf_str(text: &str, options: &LoadOptions) -> Result<Model> {
        urdf::load_str(text, "<string>", options)
    }

    /// Loads a URDF document held in memory; errors name it `origin` (a file name, say).
    pub fn from_urdf_source(text: &str, origin: &str, options: &LoadOptions) -> Result<Model> {
        urdf::load_str(text, origin, options)
    }

    /// A workspace sized for this model.
    pub fn create_data(&self) -> Data {
        Data::new(self)
    }

    /// The robot's name (URDF `<robot name>`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Dimension of the configuration `q` (equal to [`Model::nv`]: all joints have one DoF).
    pub fn nq(&self) -> usize {
        self.joints.len()
    }

    /// Dimension of the velocity `v` and of the torques `tau`.
    pub fn nv(&self) -> usize {
        self.joints.len()
    }

    /// The joints, parents first.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// The frames (every link and joint of the URDF).
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// Gravity acceleration in the world frame, m/s^2.
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Joint indices from `joint` to the root, `joint` first.
    pub fn support(&self, joint: usize) -> &[usize] {
        &self.supports[joint]
    }

    /// Index of the joint named `name`.
    pub fn joint_index(&self, name: &str) -> Result<usize> {
        self.joints.iter().position(|j| j.name == name).ok_or_else(|| Error::UnknownJoint {
            name: name.to_string(),
            available: self.joints.iter().map(|j| j.name.as_str()).collect::<Vec<_>>().join(", "),
        })
    }

    /// The frame named `name`; a link wins over a joint of the same name.
    pub fn frame_id(&self, name: &str) -> Result<FrameId> {
        let by_kind = |kind| self.frames.iter().position(|f| f.kind == kind && f.name == name);
        by_kind(FrameKind::Body).or_else(|| self.frames.iter().position(|f| f.name == name)).map(FrameId).ok_or_else(
            || {
                let close = suggest(name, self.frames.iter().map(|f| f.name.as_str()));
                let hint = if close.is_empty() {
                    let all: Vec<&str> =
                        self.frames.iter().filter(|f| f.kind == FrameKind::Body).map(|f| f.name.as_str()).collect();
                    format!(" (the model's links are: {})", all.join(", "))
                } else {
                    format!(" (did you mean {}?)", close.join(", "))
                };
                Error::UnknownFrame { name: name.to_string(), hint }
            },
        )
    }

    /// The frame with index `id`.
    pub fn frame(&self, id: FrameId) -> &Frame {
        &self.frames[id.0]
    }

    /// Total mass of the bodies that move (the fixed base excluded), in kg.
    pub fn moving_mass(&self) -> f64 {
        self.joints.iter().map(|j| j.inertia.mass).sum()
    }
}
