//! URDF reading: XML into a [`Model`], with fixed (and locked) joints lumped into their
//! parent body, the way Pinocchio's parser and `buildReducedModel` do it.

use super::{Frame, FrameKind, Joint, JointKind, JointLimits, Model, STANDARD_GRAVITY};
use crate::error::{Error, Result};
use crate::spatial::{Inertia, Se3};
use nalgebra::{Matrix3, Unit, Vector3};
use std::collections::HashMap;
use std::path::Path;

/// Largest accepted deviation of a URDF joint axis from unit length (it is then normalised).
pub const AXIS_NORM_TOLERANCE: f64 = 1e-6;

/// Relative slack (of the inertia's trace) of the physical-inertia checks: a principal moment
/// may be this much below zero, and the triangle inequality may fail by this much, to allow
/// for rounding in the printed values.
pub const INERTIA_TOLERANCE: f64 = 1e-6;

/// How to turn a URDF into a [`Model`].
///
/// - Joints of kind `revolute`, `continuous` (one angle, unbounded) and `prismatic` become
///   degrees of freedom; `fixed` joints are lumped into their parent body.
/// - A *locked* joint is treated as fixed at the given position; joints of other kinds
///   (`floating`, `planar`) can be locked at their neutral position (value `0`).
/// - `<mimic>` tags are ignored: a mimic joint stays an independent degree of freedom
///   (Pinocchio's default too).
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Joints to lock, with their position (rad or m).
    pub locked: Vec<(String, f64)>,
    /// When set, every joint not named here is locked at 0 (unless listed in `locked`).
    pub keep_only: Option<Vec<String>>,
    /// Gravity in the world frame, m/s^2.
    pub gravity: Vector3<f64>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self { locked: Vec::new(), keep_only: None, gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY) }
    }
}

impl LoadOptions {
    /// Locks `joint` at `position`.
    pub fn lock(mut self, joint: impl Into<String>, position: f64) -> Self {
        self.locked.push((joint.into(), position));
        self
    }

    /// Keeps only the named joints as degrees of freedom; all others are locked at 0.
    pub fn keep_only<S: Into<String>>(mut self, joints: impl IntoIterator<Item = S>) -> Self {
        self.keep_only = Some(joints.into_iter().map(Into::into).collect());
        self
    }

    /// Sets gravity (world frame, m/s^2).
    pub fn gravity(mut self, gravity: Vector3<f64>) -> Self {
        self.gravity = gravity;
        self
    }
}

pub(super) fn load_file(path: &Path, options: &LoadOptions) -> Result<Model> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    load_str(&text, &path.display().to_string(), options)
}

pub(super) fn load_str(text: &str, origin: &str, options: &LoadOptions) -> Result<Model> {
    let doc = roxmltree::Document::parse(text).map_err(|e| Error::Urdf {
        origin: origin.to_string(),
        line: Some(e.pos().row),
        message: format!("not well-formed XML: {e}"),
    })?;
    let parser = Parser { doc: &doc, origin };
    let robot = parser.robot()?;
    build(&parser, robot, options)
}

/// A URDF joint kind as written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RawKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Floating,
    Planar,
}

impl RawKind {
    fn as_str(self) -> &'static str {
        match self {
            RawKind::Revolute => "revolute",
            RawKind::Continuous => "continuous",
            RawKind::Prismatic => "prismatic",
            RawKind::Fixed => "fixed",
            RawKind::Floating => "floating",
            RawKind::Planar => "planar",
        }
    }
}

struct RawLink<'a> {
    name: &'a str,
    inertia: Inertia,
    node: roxmltree::Node<'a, 'a>,
}

struct RawJoint<'a> {
    name: &'a str,
    kind: RawKind,
    origin: Se3,
    parent: &'a str,
    child: &'a str,
    axis: Unit<Vector3<f64>>,
    limits: JointLimits,
    node: roxmltree::Node<'a, 'a>,
}

struct RawRobot<'a> {
    name: String,
    links: Vec<RawLink<'a>>,
    joints: Vec<RawJoint<'a>>,
}

struct Parser<'a> {
    doc: &'a roxmltree::Document<'a>,
    origin: &'a str,
}

impl<'a> Parser<'a> {
    fn error(&self, node: roxmltree::Node<'_, '_>, message: impl Into<String>) -> Error {
        Error::Urdf { origin: self.origin.to_string(), line: Some(self.line(node)), message: message.into() }
    }

    fn line(&self, node: roxmltree::Node<'_, '_>) -> u32 {
        self.doc.text_pos_at(node.range().start).row
    }

    fn robot(&self) -> Result<RawRobot<'a>> {
        let root = self.doc.root_element();
        if root.tag_name().name() != "robot" {
            return Err(self.error(root, format!("the root element is <{}>, expected <robot>", root.tag_name().name())));
        }
        let mut links = Vec::new();
        let mut joints = Vec::new();
        for node in root.children().filter(|n| n.is_element()) {
            match node.tag_name().name() {
                "link" => links.push(self.link(node)?),
                "joint" => joints.push(self.joint(node)?),
                _ => {}
            }
        }
        if links.is_empty() {
            return Err(self.error(root, "the robot has no <link>"));
        }
        Ok(RawRobot { name: root.attribute("name").unwrap_or("robot").to_string(), links, joints })
    }

    fn required_attr(&self, node: roxmltree::Node<'a, 'a>, attr: &str) -> Result<&'a str> {
        node.attribute(attr)
            .ok_or_else(|| self.error(node, format!("<{}> needs a '{attr}' attribute", node.tag_name().name())))
    }

    fn child(&self, node: roxmltree::Node<'a, 'a>, tag: &str) -> Option<roxmltree::Node<'a, 'a>> {
        node.children().find(|n| n.has_tag_name(tag))
    }

    fn floats<const N: usize>(&self, node: roxmltree::Node<'_, '_>, attr: &str, default: [f64; N]) -> Result<[f64; N]> {
        let Some(text) = node.attribute(attr) else { return Ok(default) };
        let what = || format!("<{} {attr}=\"{text}\">", node.tag_name().name());
        let values: Vec<f64> = text
            .split_whitespace()
            .map(|t| t.parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| self.error(node, format!("{} is not a list of numbers", what())))?;
        let values: [f64; N] = values
            .try_into()
            .map_err(|v: Vec<f64>| self.error(node, format!("{} has {} numbers, expected {N}", what(), v.len())))?;
        if values.iter().any(|v| !v.is_finite()) {
            return Err(self.error(node, format!("{} must be finite", what())));
        }
        Ok(values)
    }

    fn float(&self, node: roxmltree::Node<'_, '_>, attr: &str, default: f64) -> Result<f64> {
        Ok(self.floats::<1>(node, attr, [default])?[0])
    }

    fn pose(&self, parent: roxmltree::Node<'a, 'a>) -> Result<Se3> {
        match self.child(parent, "origin") {
            None => Ok(Se3::identity()),
            Some(o) => Ok(Se3::from_xyz_rpy(self.floats(o, "xyz", [0.0; 3])?, self.floats(o, "rpy", [0.0; 3])?)),
        }
    }

    fn link(&self, node: roxmltree::Node<'a, 'a>) -> Result<RawLink<'a>> {
        let name = self.required_attr(node, "name")?;
        let Some(inertial) = self.child(node, "inertial") else {
            return Ok(RawLink { name, inertia: Inertia::zero(), node });
        };
        let frame = self.pose(inertial)?;
        let mass_node = self.child(inertial, "mass").ok_or_else(|| {
            self.error(inertial, format!("<inertial> of link '{name}' has no <mass value=...>; add its mass in kg"))
        })?;
        if mass_node.attribute("value").is_none() {
            return Err(self.error(
                mass_node,
                format!("<mass> of link '{name}' has no value attribute; write <mass value=\"...\"/> in kg"),
            ));
        }
        let mass = self.float(mass_node, "value", f64::NAN)?;
        if !(mass >= 0.0) {
            return Err(self.error(mass_node, format!("link '{name}' has mass {mass}; a mass must be >= 0 kg")));
        }
        let inode = self.child(inertial, "inertia").ok_or_else(|| {
            self.error(inertial, format!("<inertial> of link '{name}' has no <inertia ixx=... .../>"))
        })?;
        let mut c = [0.0; 6];
        for (k, attr) in ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"].iter().enumerate() {
            c[k] = self.float(inode, attr, 0.0)?;
        }
        let local = Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]);
        self.check_inertia(name, mass, &local, mass_node, inode)?;
        let rotational = frame.rotation * local * frame.rotation.transpose();
        Ok(RawLink { name, inertia: Inertia { mass, com: frame.translation, rotational }, node })
    }

    /// A rotational inertia that some rigid body can have: positive semidefinite, principal
    /// moments obeying the triangle inequality, and carried by a positive mass.
    fn check_inertia(
        &self,
        name: &str,
        mass: f64,
        local: &Matrix3<f64>,
        mass_node: roxmltree::Node<'_, '_>,
        inode: roxmltree::Node<'_, '_>,
    ) -> Result<()> {
        let scale = local.diagonal().iter().map(|v| v.abs()).sum::<f64>().max(local.amax());
        if scale == 0.0 {
            return Ok(());
        }
        if mass == 0.0 {
            return Err(self.error(
                mass_node,
                format!("link '{name}' has mass 0 but a rotational inertia; a body with inertia has mass: give its mass in kg, or remove its <inertial> if the link is massless"),
            ));
        }
        let mut m = nalgebra::SymmetricEigen::new(*local).eigenvalues;
        m.as_mut_slice().sort_by(f64::total_cmp);
        let tol = INERTIA_TOLERANCE * scale;
        let moments = format!("[{:e}, {:e}, {:e}]", m[0], m[1], m[2]);
        if m[0] < -tol {
            return Err(self.error(
                inode,
                format!("link '{name}' has a rotational inertia with principal moments {moments} kg m^2, one negative: an inertia must be positive semidefinite; check ixx, iyy, izz and the signs of ixy, ixz, iyz"),
            ));
        }
        if m[0] + m[1] < m[2] - tol {
            return Err(self.error(
                inode,
                format!("link '{name}' has principal moments of inertia {moments} kg m^2 that violate the triangle inequality (the largest exceeds the sum of the other two), which no rigid body can have; check ixx, iyy, izz"),
            ));
        }
        Ok(())
    }

    fn joint(&self, node: roxmltree::Node<'a, 'a>) -> Result<RawJoint<'a>> {
        let name = self.required_attr(node, "name")?;
        let kind = match self.required_attr(node, "type")? {
            "revolute" => RawKind::Revolute,
            "continuous" => RawKind::Continuous,
            "prismatic" => RawKind::Prismatic,
            "fixed" => RawKind::Fixed,
            "floating" => RawKind::Floating,
            "planar" => RawKind::Planar,
            other => {
                return Err(self.error(
                    node,
                    format!("joint '{name}' has unknown type '{other}'; URDF types are revolute, continuous, prismatic, fixed, floating and planar"),
                ))
            }
        };
        let link_of = |tag: &str| -> Result<&'a str> {
            let n = self
                .child(node, tag)
                .ok_or_else(|| self.error(node, format!("joint '{name}' has no <{tag} link=...>")))?;
            self.required_attr(n, "link")
        };
        let axis_raw = match self.child(node, "axis") {
            Some(a) => Vector3::from(self.floats(a, "xyz", [1.0, 0.0, 0.0])?),
            None => Vector3::x(),
        };
        let norm = axis_raw.norm();
        let moving = matches!(kind, RawKind::Revolute | RawKind::Continuous | RawKind::Prismatic);
        if moving && (norm - 1.0).abs() > AXIS_NORM_TOLERANCE {
            let n = self.child(node, "axis").unwrap_or(node);
            return Err(self.error(
                n,
                format!("joint '{name}' has axis {:?} of length {norm}; write a unit vector", axis_raw.as_slice()),
            ));
        }
        let axis = if norm > 0.0 { Unit::new_normalize(axis_raw) } else { Vector3::x_axis() };
        let mut limits = JointLimits::default();
        if let Some(l) = self.child(node, "limit") {
            limits.effort = self.float(l, "effort", f64::INFINITY)?;
            limits.velocity = self.float(l, "velocity", f64::INFINITY)?;
            if kind != RawKind::Continuous {
                limits.lower = self.float(l, "lower", f64::NEG_INFINITY)?;
                limits.upper = self.float(l, "upper", f64::INFINITY)?;
            }
            for (what, v) in [("effort", limits.effort), ("velocity", limits.velocity)] {
                if v < 0.0 {
                    return Err(self.error(
                        l,
                        format!(
                            "joint '{name}' has <limit {what}=\"{v}\">; the {what} limit is a magnitude: write it >= 0"
                        ),
                    ));
                }
            }
            if limits.lower > limits.upper {
                return Err(self.error(
                    l,
                    format!("joint '{name}' has <limit lower=\"{}\" upper=\"{}\">; lower must not exceed upper (swap them?)", limits.lower, limits.upper),
                ));
            }
        }
        Ok(RawJoint {
            name,
            kind,
            origin: self.pose(node)?,
            parent: link_of("parent")?,
            child: link_of("child")?,
            axis,
            limits,
            node,
        })
    }
}

/// The links and joints arranged as a tree, with every consistency check done.
fn build(p: &Parser<'_>, robot: RawRobot<'_>, options: &LoadOptions) -> Result<Model> {
    let root_node = p.doc.root_element();
    let mut link_index: HashMap<&str, usize> = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if let Some(first) = link_index.insert(l.name, i) {
            return Err(p.error(
                l.node,
                format!(
                    "two links are named '{}' (lines {} and {}); link names must be unique: rename one",
                    l.name,
                    p.line(robot.links[first].node),
                    p.line(l.node)
                ),
            ));
        }
    }
    let mut joint_names: HashMap<&str, usize> = HashMap::new();
    let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    for (k, j) in robot.joints.iter().enumerate() {
        if let Some(first) = joint_names.insert(j.name, k) {
            return Err(p.error(
                j.node,
                format!(
                    "two joints are named '{}' (lines {} and {}); joint names must be unique: rename one",
                    j.name,
                    p.line(robot.joints[first].node),
                    p.line(j.node)
                ),
            ));
        }
        let find = |link: &str, role: &str| {
            link_index.get(link).copied().ok_or_else(|| {
                p.error(
                    j.node,
                    format!("joint '{}' names {role} link '{link}', which is not a <link> of the robot", j.name),
                )
            })
        };
        let (parent, child) = (find(j.parent, "parent")?, find(j.child, "child")?);
        if let Some(other) = parent_joint[child] {
            return Err(p.error(
                j.node,
                format!(
                    "link '{}' is the child of two joints ('{}' and '{}'); a URDF must be a tree",
                    j.child, robot.joints[other].name, j.name
                ),
            ));
        }
        parent_joint[child] = Some(k);
        children[parent].push(k);
    }
    for c in &mut children {
        c.sort_by_key(|&k| robot.joints[k].name);
    }
    let roots: Vec<usize> = (0..robot.links.len()).filter(|&i| parent_joint[i].is_none()).collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => return Err(p.error(root_node, "every link has a parent joint, so the joints form a cycle; a URDF must be a tree: remove a joint of the cycle")),
        many => {
            let names: Vec<&str> = many.iter().map(|&i| robot.links[i].name).collect();
            return Err(p.error(root_node, format!("the robot has several root links ({}); connect them with joints into one tree", names.join(", "))));
        }
    };

    let locks = lock_table(p, &robot, options)?;

    // Depth-first walk from the root, lumping fixed and locked joints into their parent body.
    let mut joints: Vec<Joint> = Vec::new();
    // The URDF joint of each model joint, for errors.
    let mut raw_of: Vec<usize> = Vec::new();
    let mut frames = vec![Frame {
        name: robot.links[root].name.to_string(),
        parent: None,
        placement: Se3::identity(),
        kind: FrameKind::Body,
    }];
    // For each link reached: the joint whose body it belongs to, and its placement in that joint's frame.
    let mut attach: Vec<Option<(Option<usize>, Se3)>> = vec![None; robot.links.len()];
    attach[root] = Some((None, Se3::identity()));
    let mut stack: Vec<usize> = children[root].iter().rev().copied().collect();
    while let Some(k) = stack.pop() {
        let j = &robot.joints[k];
        let parent_link = link_index[j.parent];
        let child_link = link_index[j.child];
        let (body, body_m_parent_link) = attach[parent_link].expect("parents are visited first");
        let placement = body_m_parent_link.compose(&j.origin);
        let lock = locks.get(j.name).copied();
        let kind = if let Some(value) = lock {
            if matches!(j.kind, RawKind::Floating | RawKind::Planar) && value != 0.0 {
                return Err(p.error(
                    j.node,
                    format!(
                        "joint '{}' is {}; it can only be locked at its neutral position 0",
                        j.name,
                        j.kind.as_str()
                    ),
                ));
            }
            None
        } else {
            match j.kind {
                RawKind::Revolute | RawKind::Continuous => Some(JointKind::Revolute { axis: j.axis }),
                RawKind::Prismatic => Some(JointKind::Prismatic { axis: j.axis }),
                RawKind::Fixed => None,
                RawKind::Floating | RawKind::Planar => {
                    return Err(p.error(
                        j.node,
                        format!(
                            "joint '{}' is {}, which is not supported: supported kinds are revolute, continuous, prismatic and fixed; lock it (LoadOptions::lock) to use the robot with that joint fixed",
                            j.name,
                            j.kind.as_str()
                        ),
                    ))
                }
            }
        };
        let child_inertia = robot.links[child_link].inertia;
        match kind {
            Some(kind) => {
                let index = joints.len();
                joints.push(Joint {
                    name: j.name.to_string(),
                    parent: body,
                    placement,
                    kind,
                    inertia: child_inertia,
                    limits: j.limits,
                });
                raw_of.push(k);
                frames.push(Frame {
                    name: j.name.to_string(),
                    parent: Some(index),
                    placement: Se3::identity(),
                    kind: FrameKind::Joint,
                });
                attach[child_link] = Some((Some(index), Se3::identity()));
            }
            None => {
                let motion = match (j.kind, lock) {
                    (RawKind::Revolute | RawKind::Continuous, Some(v)) => {
                        JointKind::Revolute { axis: j.axis }.transform(v)
                    }
                    (RawKind::Prismatic, Some(v)) => JointKind::Prismatic { axis: j.axis }.transform(v),
                    _ => Se3::identity(),
                };
                let child_placement = placement.compose(&motion);
                if let Some(b) = body {
                    let lumped = child_inertia.transformed(&child_placement);
                    joints[b].inertia = joints[b].inertia.combined(&lumped);
                }
                frames.push(Frame {
                    name: j.name.to_string(),
                    parent: body,
                    placement: child_placement,
                    kind: FrameKind::Fixed,
                });
                attach[child_link] = Some((body, child_placement));
            }
        }
        let (b, m) = attach[child_link].expect("just set");
        frames.push(Frame { name: j.child.to_string(), parent: b, placement: m, kind: FrameKind::Body });
        stack.extend(children[child_link].iter().rev().copied());
    }
    if let Some(lost) = attach.iter().position(Option::is_none) {
        return Err(p.error(
            robot.links[lost].node,
            format!("link '{}' cannot be reached from the root link '{}': its joints form a cycle; a URDF must be a tree: remove a joint of the cycle", robot.links[lost].name, robot.links[root].name),
        ));
    }
    check_moved_inertia(p, &robot, &joints, &raw_of)?;
    Model::new(robot.name, joints, frames, options.gravity)
}

/// Every moving joint must move some inertia along its motion, or the mass matrix is singular
/// (ABA would fail at the first step): a joint whose whole subtree has no mass, or a last joint
/// of a chain that spins its body about an axis along which the body has no inertia (a point
/// mass on the axis), is refused here, at load time, naming the joint and its link.
fn check_moved_inertia(p: &Parser<'_>, robot: &RawRobot<'_>, joints: &[Joint], raw_of: &[usize]) -> Result<()> {
    let n = joints.len();
    let mut subtree_mass: Vec<f64> = joints.iter().map(|j| j.inertia.mass).collect();
    let mut leaf = vec![true; n];
    for i in (0..n).rev() {
        if let Some(parent) = joints[i].parent {
            subtree_mass[parent] += subtree_mass[i];
            leaf[parent] = false;
        }
    }
    for (i, joint) in joints.iter().enumerate() {
        let raw = &robot.joints[raw_of[i]];
        let kind = raw.kind.as_str();
        if !(subtree_mass[i] > 0.0) {
            return Err(p.error(
                raw.node,
                format!(
                    "{kind} joint '{}' moves link '{}', but nothing it moves has mass (the mass matrix would be singular); give link '{}' or a link below it an <inertial> with a mass, or make the joint fixed",
                    joint.name, raw.child, raw.child
                ),
            ));
        }
        if leaf[i] {
            let s = joint.kind.subspace().to_vector();
            let d = s.dot(&(joint.inertia.matrix() * s));
            let scale =
                joint.inertia.rotational.trace().abs() + joint.inertia.mass * (1.0 + joint.inertia.com.norm_squared());
            if !(d > 1e-12 * scale) {
                return Err(p.error(
                    raw.node,
                    format!(
                        "{kind} joint '{}' moves link '{}', which has no inertia along the joint's motion (a point mass on the joint axis; the mass matrix would be singular); give link '{}' its rotational <inertia>, or make the joint fixed",
                        joint.name, raw.child, raw.child
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The lock position of every joint to lock, after checking that the names exist.
fn lock_table<'a>(p: &Parser<'_>, robot: &RawRobot<'a>, options: &LoadOptions) -> Result<HashMap<&'a str, f64>> {
    let unknown = |name: &str| Error::UnknownJoint {
        name: name.to_string(),
        available: robot
            .joints
            .iter()
            .filter(|j| j.kind != RawKind::Fixed)
            .map(|j| j.name)
            .collect::<Vec<_>>()
            .join(", "),
    };
    let find = |name: &str| robot.joints.iter().find(|j| j.name == name).ok_or_else(|| unknown(name));
    let mut table = HashMap::new();
    if let Some(keep) = &options.keep_only {
        for name in keep {
            find(name)?;
        }
        for j in robot.joints.iter().filter(|j| j.kind != RawKind::Fixed && !keep.iter().any(|k| k == j.name)) {
            table.insert(j.name, 0.0);
        }
    }
    for (name, value) in &options.locked {
        let j = find(name)?;
        if !value.is_finite() {
            return Err(p.error(j.node, format!("joint '{name}' is locked at {value}; lock positions must be finite")));
        }
        table.insert(j.name, *value);
    }
    Ok(table)
}
