"""Reference values from Pinocchio for the Rust tests of the native dynamics.

For each fixture robot, random states (q, v, tau, a) and what Pinocchio computes there: RNEA,
gravity torques, the mass matrix (CRBA), forward dynamics (ABA), placements and
local-world-aligned Jacobians of a few frames, and one semi-implicit Euler step.

Our configuration convention is one coordinate per joint (an angle for continuous joints);
Pinocchio's continuous joints take (cos, sin), converted here.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .robots import ROOT, random_state, sha256_file

SEED = 20150526
SAMPLES = 8
DT = 0.005


@dataclass(frozen=True)
class FixtureRobot:
    """A URDF of the repository and the frames whose kinematics the fixture records."""

    name: str
    urdf: str  # relative to the repository root
    frames: tuple[str, ...]

    @property
    def output(self) -> Path:
        return ROOT / "tests" / "fixtures" / f"{self.name}.json"


FIXTURE_ROBOTS = (
    FixtureRobot("coman", "models/coman.urdf", ("l_wrist", "r_wrist", "torso", "DWYTorso")),
    FixtureRobot("panda", "models/panda.urdf", ("panda_hand_tcp", "panda_link4", "panda_leftfinger")),
    FixtureRobot("synthetic", "tests/fixtures/synthetic.urdf", ("tool", "upper_plate", "side_arm", "base")),
)


def pinocchio_q(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Our one-coordinate-per-joint configuration as Pinocchio's (cos, sin for continuous joints)."""
    out = np.zeros(model.nq)
    for j in range(1, model.njoints):
        joint = model.joints[j]
        x = q[joint.idx_v]
        if joint.nq == 2:
            out[joint.idx_q : joint.idx_q + 2] = (np.cos(x), np.sin(x))
        else:
            out[joint.idx_q] = x
    return out


def _rows(m: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(m)]


def _vec(v: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(v).ravel()]


def compute(robot: FixtureRobot) -> dict:
    """The fixture content for ``robot``, computed by Pinocchio now."""
    path = ROOT / robot.urdf
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    rng = np.random.default_rng(SEED)
    samples = []
    for _ in range(SAMPLES):
        q, v, tau = random_state(model, rng)
        a = rng.uniform(-3.0, 3.0, model.nv)
        qp = pinocchio_q(model, q)
        rnea = pin.rnea(model, data, qp, v, a).copy()
        gravity = pin.computeGeneralizedGravity(model, data, qp).copy()
        mass = pin.crba(model, data, qp).copy()
        mass = np.triu(mass) + np.triu(mass, 1).T
        ddq = pin.aba(model, data, qp, v, tau).copy()
        pin.computeJointJacobians(model, data, qp)
        pin.framesForwardKinematics(model, data, qp)
        frames = {}
        for name in robot.frames:
            fid = model.getFrameId(name)
            placement = data.oMf[fid]
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            frames[name] = {
                "translation": _vec(placement.translation),
                "rotation": _rows(placement.rotation),
                "jacobian": _rows(jac),
            }
        v_next = v + DT * ddq
        q_next = q + DT * v_next
        samples.append(
            {
                "q": _vec(q), "v": _vec(v), "tau": _vec(tau), "a": _vec(a),
                "rnea": _vec(rnea), "gravity": _vec(gravity), "mass_matrix": _rows(mass),
                "aba": _vec(ddq), "frames": frames, "x_next": _vec(np.concatenate([q_next, v_next])),
            }
        )
    return {
        "robot": robot.name,
        "urdf": robot.urdf,
        "urdf_sha256": sha256_file(path),
        "made_by": "scripts/codegen fixtures",
        "pinocchio": pin.__version__,
        "seed": SEED,
        "dt": DT,
        "joint_names": list(model.names)[1:],
        "gravity": _vec(model.gravity.linear),
        "samples": samples,
    }


def render(content: dict) -> str:
    """The JSON text written to disk."""
    return json.dumps(content, indent=1) + "\n"
