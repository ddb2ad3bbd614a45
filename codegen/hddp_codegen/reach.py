"""How close a frame of a generated robot can get to a target at all: the static optimum
``min over q of |h(q) - t|^2`` over every posture, the floor under any reaching task's cost.

A reach above the solver's tolerance is either a solver's failure or a target out of reach;
this tells which, independently of the Rust solvers. The kinematics are the generated code's
(:class:`~hddp_codegen.symbolic.SymbolicModel` on ``generated/<robot>/model.urdf``), the
problem is solved by IPOPT from seeded random postures (the problem has local optima), and the
best posture's frame position is recomputed with Pinocchio's own kinematics. The paper's
formulation has no joint limits, so neither has this by default; ``within_limits`` bounds each
joint by the URDF's position limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from .fixtures import pinocchio_q
from .generate import joint_limits
from .reference import generated_robots
from .robots import ROOT, RobotError
from .symbolic import SymbolicModel, UnknownFrameError

#: Random starting postures by default.
STARTS = 40


@dataclass(frozen=True)
class ReachOptimum:
    """The best posture found and how far the frame stays from the target there."""

    cost: float  # m^2: |h(q) - t|^2 at q, by Pinocchio's kinematics
    q: np.ndarray
    position: np.ndarray  # m, the frame's world position at q
    starts: int

    @property
    def distance(self) -> float:
        """m."""
        return math.sqrt(self.cost)


def reach_optimum(robot: str, frame: str, target, starts: int = STARTS, seed: int = 0,
                  within_limits: bool = False) -> ReachOptimum:
    """The least ``|h(q) - t|^2`` of ``frame`` over the postures of ``robot`` (module docs)."""
    if robot not in generated_robots():
        raise RobotError(f"robot '{robot}' is not generated; give one of {', '.join(generated_robots())} (scripts/codegen generate adds one)")
    urdf = ROOT / "generated" / robot / "model.urdf"
    target = np.asarray(target, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise RobotError(f"target {target.tolist()}: give three finite numbers (m, world frame)")
    if starts < 1:
        raise RobotError(f"--starts {starts}: give at least one start")
    model = pin.buildModelFromUrdf(str(urdf))
    sym = SymbolicModel(model)
    q = ca.SX.sym("q", sym.nv)
    try:
        h = sym.frame_position(q, frame)
    except UnknownFrameError as e:
        raise RobotError(str(e)) from None
    solver = ca.nlpsol("reach", "ipopt", {"x": q, "f": ca.sumsqr(h - ca.DM(target))},
                       {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": 1e-14, "ipopt.sb": "yes",
                        "ipopt.bound_relax_factor": 0.0})
    limits = joint_limits(model)
    lower = np.array([j["lower"] if within_limits and j["lower"] is not None else -np.inf for j in limits])
    upper = np.array([j["upper"] if within_limits and j["upper"] is not None else np.inf for j in limits])
    low, high = np.maximum(lower, -np.pi), np.minimum(upper, np.pi)
    rng = np.random.default_rng(seed)
    best = None
    for _ in range(starts):
        result = solver(x0=rng.uniform(low, high), lbx=lower, ubx=upper)
        qs = np.array(result["x"]).ravel()
        if best is None or float(result["f"]) < best[0]:
            best = (float(result["f"]), qs)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pinocchio_q(model, best[1]))
    position = np.array(data.oMf[model.getFrameId(frame)].translation)
    return ReachOptimum(float(np.sum((position - target) ** 2)), best[1], position, starts)
