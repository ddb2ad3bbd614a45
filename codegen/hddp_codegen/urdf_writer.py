"""Writes a fixed-base Pinocchio model as a lumped URDF: one link per moving joint carrying the
joint's (lumped) inertia, and one massless link, on a fixed joint, per other frame.

Output is deterministic: numbers are written with 15 significant digits and magnitudes under
1e-14 as 0, so that last-bit differences of the arithmetic never change the file.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .robots import RobotError

#: Pinocchio joint kinds the writer (and the Rust model) represents: name -> (URDF type, axis or None).
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def fmt(x: float) -> str:
    """A number as written in the URDF."""
    x = float(x)
    if abs(x) < 1e-14:
        return "0"
    return format(x, ".15g")


def fmt_vec(v) -> str:
    return " ".join(fmt(x) for x in np.asarray(v).ravel())


def joint_type_and_axis(joint) -> tuple[str, np.ndarray]:
    """URDF type and unit axis of a one-DoF Pinocchio joint; RobotError for other kinds."""
    kind = joint.shortname()  # e.g. JointModelRX, JointModelRevoluteUnaligned, JointModelRUBZ
    body = kind.removeprefix("JointModel")
    if body in ("RX", "RY", "RZ"):
        return "revolute", np.array(_AXES[body[1]])
    if body in ("PX", "PY", "PZ"):
        return "prismatic", np.array(_AXES[body[1]])
    if body in ("RUBX", "RUBY", "RUBZ"):
        return "continuous", np.array(_AXES[body[3]])
    if body == "RevoluteUnaligned":
        return "revolute", np.array(joint.extract().axis)
    if body == "RevoluteUnboundedUnaligned":
        return "continuous", np.array(joint.extract().axis)
    if body == "PrismaticUnaligned":
        return "prismatic", np.array(joint.extract().axis)
    raise RobotError(
        f"joint kind {kind} is not supported: supported kinds are revolute, continuous, prismatic "
        "(any axis) and fixed; lock this joint"
    )


def _origin(m: pin.SE3) -> str:
    return f'<origin xyz="{fmt_vec(m.translation)}" rpy="{fmt_vec(pin.rpy.matrixToRpy(m.rotation))}"/>'


def write_urdf(model: pin.Model, robot_name: str, header: list[str]) -> str:
    """URDF text of ``model`` (fixed base), preceded by ``header`` as an XML comment."""
    body_frames = [f for f in model.frames if f.type == pin.FrameType.BODY]
    if not body_frames or body_frames[0].parentJoint != 0:
        raise RobotError("the model has no root link attached to the world")
    # The link of each joint: its first body frame at the joint origin.
    link_of: dict[int, str] = {0: body_frames[0].name}
    for f in body_frames:
        if f.parentJoint not in link_of and np.allclose(f.placement.homogeneous, np.eye(4), atol=0.0):
            link_of[f.parentJoint] = f.name
    for j in range(1, model.njoints):
        if j not in link_of:
            raise RobotError(f"joint '{model.names[j]}' has no link at its origin")

    lines = ['<?xml version="1.0"?>', "<!--"]
    lines += [f"  {h}".replace("--", "- -") for h in header]
    if any("--" in h for h in header):
        lines.append("  (An XML comment cannot hold a double hyphen, so each one above is written '- -'.)")
    lines += ["-->", f'<robot name="{robot_name}">', f'  <link name="{link_of[0]}"/>']
    for j in range(1, model.njoints):
        jtype, axis = joint_type_and_axis(model.joints[j])
        iq = model.joints[j].idx_q
        iv = model.joints[j].idx_v
        inertia = model.inertias[j]
        c = inertia.inertia  # rotational inertia about the centre of mass, joint-frame axes
        lines += [
            f'  <joint name="{model.names[j]}" type="{jtype}">',
            f"    {_origin(model.jointPlacements[j])}",
            f'    <parent link="{link_of[model.parents[j]]}"/>',
            f'    <child link="{link_of[j]}"/>',
            f'    <axis xyz="{fmt_vec(axis)}"/>',
        ]
        bounds = [("effort", model.effortLimit[iv]), ("velocity", model.velocityLimit[iv])]
        if jtype != "continuous":
            bounds = [("lower", model.lowerPositionLimit[iq]), ("upper", model.upperPositionLimit[iq])] + bounds
        # URDF leaves unbounded limits out: "inf" is no valid value.
        limit = " ".join(f'{key}="{fmt(value)}"' for key, value in bounds if np.isfinite(value))
        lines += [
            f"    <limit {limit}/>",
            "  </joint>",
            f'  <link name="{link_of[j]}">',
            "    <inertial>",
            f'      <origin xyz="{fmt_vec(inertia.lever)}" rpy="0 0 0"/>',
            f'      <mass value="{fmt(inertia.mass)}"/>',
            f'      <inertia ixx="{fmt(c[0, 0])}" ixy="{fmt(c[0, 1])}" ixz="{fmt(c[0, 2])}" '
            f'iyy="{fmt(c[1, 1])}" iyz="{fmt(c[1, 2])}" izz="{fmt(c[2, 2])}"/>',
            "    </inertial>",
            "  </link>",
        ]
    # Every other link becomes a massless frame on a fixed joint named as its original joint.
    primary = set(link_of.values())
    for f in body_frames:
        if f.name in primary:
            continue
        joint_name = model.frames[f.parentFrame].name if f.parentFrame < len(model.frames) else f.name + "_joint"
        lines += [
            f'  <joint name="{joint_name}" type="fixed">',
            f"    {_origin(f.placement)}",
            f'    <parent link="{link_of[f.parentJoint]}"/>',
            f'    <child link="{f.name}"/>',
            "  </joint>",
            f'  <link name="{f.name}"/>',
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
