"""Reference solutions of ``hddp solve`` problem files: a lexicographic cascade of NLPs solved
by IPOPT, independent of the Rust solvers, to check what they converge to.

A problem file (format: ``src/problem/file.rs``) describes tasks ``G_1 .. G_K`` in
priority order on a generated robot, each ``G = sum_{i<N} phi(x_i, u_i) + phi_N(x_N)`` (eq. 2 of
the paper, running costs not multiplied by dt). The reference is the strict hierarchy as a
sequence of multiple-shooting NLPs over ``X = (x_1 .. x_N)`` and ``U = (u_0 .. u_{N-1})``
(``x_0`` fixed): stage ``k`` minimises ``G_k`` subject to the dynamics ``x_{i+1} = f(x_i, u_i)``
and ``G_j <= G_j* + tol_abs`` for every ``j < k``, ``G_j*`` the optimum of stage ``j``. For
``solver = "ilqr"`` there is one stage: the sum of every task with its own weight.

The dynamics are the generated code's: :class:`~hddp_codegen.symbolic.SymbolicModel` (the same
algorithms the C is emitted from) on ``generated/<robot>/model.urdf``, the lumped model that the
C was generated from; ``f`` is its semi-implicit Euler step. Derivatives are CasADi's AD, exact
Hessians included (the Rust side uses Gauss-Newton for reaches; the optimum does not depend on
it). Each stage warm-starts from the previous stage's solution, the first from the rollout of
the file's initial controls. Constrained stages are solved in an exact-penalty (elastic) form by
continuation, from a few starts, keeping the best (see :class:`Cascade`): on conflicting tasks
the problem has many local optima, and what is found is a local optimum, not a certified global
one. After the last stage the optimal controls are re-simulated open loop with Pinocchio's own
ABA and every cost recomputed on that trajectory with Pinocchio's kinematics, so the recorded
numbers do not rest on our symbolic model alone.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

# One BLAS thread: MUMPS's results (hence IPOPT's iterates) then do not depend on thread
# timing, and nothing is lost on problems this size. Read when IPOPT's libraries load, at the
# first solve.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from . import CODEGEN_VERSION  # noqa: E402
from .fixtures import pinocchio_q  # noqa: E402
from .robots import ROOT  # noqa: E402
from .symbolic import SymbolicModel  # noqa: E402

#: Version of the reference JSON layout.
REFERENCE_FORMAT = 1
#: Where ``scripts/codegen reference`` writes by default.
REFERENCE_DIR = ROOT / "tests" / "reference"
#: The longest horizon a problem file may ask for (as ``hddp solve``).
MAX_HORIZON = 100_000
#: Keys of ``[settings]`` that ``hddp solve`` accepts; only ``tol_abs`` matters here.
SETTINGS_KEYS = (
    "max_iterations", "tol_abs", "tol_rel", "rank_tol", "lambda_init", "lambda_min", "mu_init", "reg_min",
    "reg_max", "reg_factor", "step_beta", "step_min", "armijo", "state_bound", "line_search",
    "corrections", "hold_satisfied", "hold_level", "restore_level", "retry_level", "use_slack", "release_floor", "release_clamps",
    "gradient_in_range", "lock_final_state", "lock_iterations", "final_pull", "pull_early", "lagrangian_curvature",
    "pull_interpolated", "pull_descent", "euler_structure", "threads",
)
TOP_KEYS = ("robot", "horizon", "dt", "x0", "initial_controls", "solver", "torque_limits", "limits", "settings", "tasks")
TASK_FIELDS = {
    "reach": ("frame", "target", "timing", "weight"),
    "effort": ("weight", "reference"),
    "posture": ("reference", "weights", "timing"),
    "final_velocity": ("weight",),
    "joint_limits": ("weight", "velocity", "margin", "timing"),
}
TIMINGS = ("final", "running", "both")
SOLVERS = ("hddp", "ilqr", "poc")
#: IPOPT return statuses accepted as solved.
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: Iteration caps of one IPOPT solve: a stage without bounds (and the ceiling of the others),
#: the first solve of a penalty continuation, a warm-started step of one.
MAX_ITER, START_MAX_ITER, WARM_MAX_ITER = 3000, 1000, 300
#: Penalty continuation of the constrained stages: the first rho of each start (times the stage
#: objective at its start), the factor between solves, and the largest rho tried.
#: A failed step is retried with the square root of the factor, down to RHO_FACTOR_MIN.
RHO_STARTS, RHO_FACTOR, RHO_MAX, RHO_FACTOR_MIN = (1e1, 1e4, 1e6), 10.0, 1e14, 1.1


class ProblemError(ValueError):
    """A problem file that cannot be solved: ``at`` is the field (``tasks[2].target``)."""

    def __init__(self, at: str, message: str):
        super().__init__(f"{at}: {message}")
        self.at = at


class SolveError(RuntimeError):
    """A stage that IPOPT did not solve, or a solution that fails its own checks."""


# --- Problem files ------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """One task, every default resolved. ``reference`` is the effort's ``u_ref`` (nv) or the
    posture's state reference (2 nv); ``weights`` the posture's per-coordinate weights."""

    kind: str
    name: str
    timing: str = "final"
    weight: float = 1.0
    frame: str | None = None
    target: tuple[float, ...] | None = None
    reference: tuple[float, ...] | None = None
    weights: tuple[float, ...] | None = None
    #: The joint limits' hinge bounds per state coordinate (q then v; infinite: none), and
    #: the file's ``velocity`` and ``margin``.
    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None
    velocity: bool | None = None
    margin: float | None = None

    @property
    def running(self) -> bool:
        return self.timing in ("running", "both")

    @property
    def final(self) -> bool:
        return self.timing in ("final", "both")

    def as_json(self) -> dict:
        """The resolved task as recorded in a reference (fields that apply only)."""
        out = {"kind": self.kind, "name": self.name, "timing": self.timing}
        if self.kind != "posture":
            out["weight"] = self.weight
        if self.frame is not None:
            out["frame"] = self.frame
            out["target"] = list(self.target)
        if self.reference is not None:
            out["reference"] = list(self.reference)
        if self.weights is not None:
            out["weights"] = list(self.weights)
        if self.kind == "joint_limits":
            out["velocity"], out["margin"] = self.velocity, self.margin
        return out


@dataclass
class Problem:
    """A validated problem file."""

    path: Path
    robot: str
    urdf: Path
    nv: int
    horizon: int
    dt: float
    x0: np.ndarray
    initial_controls: np.ndarray
    solver: str
    tol_abs: float
    tasks: list[Task]
    frames: list[str] = field(default_factory=list)
    tol_abs_override: float | None = None
    #: ``|u_j| <= torque_limits[j]`` at every step (``torque_limits`` of the file), or None.
    torque_limits: np.ndarray | None = None


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numbers(at: str, v, n: int, what: str) -> np.ndarray:
    if not isinstance(v, list) or not all(_is_number(a) for a in v):
        raise ProblemError(at, f"give a list of {n} numbers: {what}")
    if len(v) != n:
        raise ProblemError(at, f"{len(v)} numbers; give {n}: {what}")
    for i, a in enumerate(v):
        if not math.isfinite(a):
            raise ProblemError(f"{at}[{i}]", f"{a}; every entry must be finite")
    return np.array(v, dtype=float)


def _weight(at: str, table: dict) -> float:
    w = table.get("weight", 1.0)
    if not _is_number(w) or not (w > 0 and math.isfinite(w)):
        raise ProblemError(at, f"{w}; a weight must be finite and > 0")
    return float(w)


def _robot_dir(name: str) -> Path:
    return ROOT / "generated" / name


def generated_robots() -> list[str]:
    """Names of the robots under generated/."""
    return sorted(p.parent.name for p in (ROOT / "generated").glob("*/manifest.json"))


def gravity_torques(urdf: Path, q: np.ndarray) -> np.ndarray:
    """``g(q)`` of the generated code's model (the effort's and the initial controls' "gravity")."""
    sym = _symbolic(urdf)
    qs = ca.SX.sym("q", sym.nv)
    return np.array(ca.Function("g", [qs], [sym.gravity(qs)])(q)).ravel()


_SYMBOLIC: dict[Path, SymbolicModel] = {}


def _symbolic(urdf: Path) -> SymbolicModel:
    if urdf not in _SYMBOLIC:
        _SYMBOLIC[urdf] = SymbolicModel(pin.buildModelFromUrdf(str(urdf)))
    return _SYMBOLIC[urdf]


def load_problem(path: Path, tol_abs: float | None = None) -> Problem:
    """Parses and checks a problem file as ``hddp solve`` does; ``tol_abs`` overrides the file's.

    Raises :class:`ProblemError` naming the first bad field."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ProblemError(str(path), f"cannot read the problem file: {e.strerror}") from None
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ProblemError("file", f"invalid TOML: {e}") from None
    for key in doc:
        if key not in TOP_KEYS:
            raise ProblemError(key, f"unknown field; a problem file takes {', '.join(TOP_KEYS)}")

    robots = generated_robots()
    robot = doc.get("robot")
    if robot is None:
        raise ProblemError("robot", f"missing; give a generated robot ({', '.join(robots)})")
    if not isinstance(robot, str) or robot not in robots:
        raise ProblemError("robot", f"'{robot}' is not a generated robot; give one of {', '.join(robots)}")
    manifest = json.loads((_robot_dir(robot) / "manifest.json").read_text())
    nv, robot_dt = int(manifest["nv"]), float(manifest["dt"])
    frames = [f["name"] for f in manifest["frames"]]
    urdf = _robot_dir(robot) / "model.urdf"
    nx = 2 * nv

    horizon = doc.get("horizon")
    if horizon is None:
        raise ProblemError("horizon", "missing; give the number of steps N >= 1")
    if not isinstance(horizon, int) or isinstance(horizon, bool) or not 1 <= horizon <= MAX_HORIZON:
        raise ProblemError("horizon", f"{horizon!r}; N must be an integer in 1..={MAX_HORIZON}")

    dt = doc.get("dt", robot_dt)
    if not _is_number(dt) or not (dt > 0 and math.isfinite(dt)):
        raise ProblemError("dt", f"{dt!r}; the time step must be finite and > 0 s")
    if abs(dt - robot_dt) > 1e-12 * robot_dt:
        raise ProblemError("dt", f"{dt} s, but robot '{robot}' was generated with dt = {robot_dt} s; omit dt or set it to {robot_dt}")

    x0 = _numbers("x0", doc["x0"], nx, f"2 nv = {nx} for robot '{robot}' (q then v)") if "x0" in doc else np.zeros(nx)
    gravity = None

    def g0() -> np.ndarray:
        nonlocal gravity
        if gravity is None:
            gravity = gravity_torques(urdf, x0[:nv])
        return gravity

    init = doc.get("initial_controls", "gravity")
    if init == "gravity":
        u_init = g0()
    elif isinstance(init, list):
        u_init = _numbers("initial_controls", init, nv, f"nv = {nv} torques for robot '{robot}'")
    else:
        raise ProblemError("initial_controls", f"{init!r}; give \"gravity\" (gravity compensation at x0) or a list of nv = {nv} torques")

    solver = doc.get("solver", "hddp")
    if solver not in SOLVERS:
        raise ProblemError("solver", f"{solver!r}; give one of {', '.join(SOLVERS)}")

    settings = doc.get("settings", {})
    if not isinstance(settings, dict):
        raise ProblemError("settings", "give a table [settings]")
    for key in settings:
        if key not in SETTINGS_KEYS:
            raise ProblemError(f"settings.{key}", f"unknown field; [settings] takes {', '.join(SETTINGS_KEYS)}")
    tol = settings.get("tol_abs", 1e-8)
    if not _is_number(tol) or not (tol >= 0 and math.isfinite(tol)):
        raise ProblemError("settings.tol_abs", f"{tol!r}; must be finite and >= 0")
    if tol_abs is not None:
        if not (tol_abs >= 0 and math.isfinite(tol_abs)):
            raise ProblemError("--tol-abs", f"{tol_abs}; must be finite and >= 0")
        tol = tol_abs

    urdf_limits = _urdf_limits(doc)
    limits = _torque_limits({"torque_limits": "urdf"} if urdf_limits else doc, urdf, nv, robot, solver,
                            "limits" if urdf_limits else "torque_limits")
    if limits is not None:
        u_init = np.clip(u_init, -limits, limits)

    tables = doc.get("tasks")
    if not tables:
        raise ProblemError("tasks", "no task; give at least one [[tasks]] table, highest priority first")
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ProblemError("tasks", "give [[tasks]] tables")
    tasks = [_task(i, t, robot, nv, frames, x0, g0, urdf) for i, t in enumerate(tables)]
    if urdf_limits:
        tasks.insert(0, _task(0, {"kind": "joint_limits", "velocity": True}, robot, nv, frames, x0, g0, urdf, where="limits"))
    return Problem(path, robot, urdf, nv, horizon, float(dt), x0, np.asarray(u_init, float),
                   solver, float(tol), tasks, frames, tol_abs, limits)


def _urdf_limits(doc: dict) -> bool:
    """``limits = "urdf"``, as ``hddp solve`` reads it: ``torque_limits = "urdf"`` and a
    ``joint_limits`` task with ``velocity = true`` above the file's tasks."""
    if "limits" not in doc:
        return False
    if doc["limits"] != "urdf":
        raise ProblemError("limits", f"{doc['limits']!r}; give \"urdf\" (the robot's effort, position and velocity limits), or torque_limits and a joint_limits task")
    if "torque_limits" in doc:
        raise ProblemError("limits", "\"urdf\" sets the torque limits too; give either limits or torque_limits")
    tables = doc.get("tasks") or []
    for i, t in enumerate(tables if isinstance(tables, list) else []):
        if isinstance(t, dict) and t.get("kind") == "joint_limits":
            raise ProblemError("limits", f"\"urdf\" puts the joint limits first, and tasks[{i}] is a joint_limits task too; remove one of them")
    return True


def _torque_limits(doc: dict, urdf: Path, nv: int, robot: str, solver: str, at: str = "torque_limits") -> np.ndarray | None:
    """``torque_limits``: "urdf" (every joint's effort limit in the robot's URDF) or nv numbers
    > 0, as ``hddp solve`` reads them; only the strict hierarchy (``hddp``) takes them. Errors
    name the field ``at``."""
    if "torque_limits" not in doc:
        return None
    value = doc["torque_limits"]
    if value == "urdf":
        limits = np.asarray(pin.buildModelFromUrdf(str(urdf)).effortLimit, float)
        if limits.shape != (nv,) or not np.all((limits > 0) & np.isfinite(limits)):
            raise ProblemError(at, f"\"urdf\", but the URDF of robot '{robot}' lacks an effort limit; give a list of nv = {nv} numbers")
    elif isinstance(value, list):
        limits = _numbers("torque_limits", value, nv, f"nv = {nv} limits (N m) for robot '{robot}'")
        if not np.all(limits > 0):
            raise ProblemError("torque_limits", "every limit must be > 0 (the bounds are -limit..limit)")
    else:
        raise ProblemError("torque_limits", f"{value!r}; give \"urdf\" (the URDF's effort limits) or a list of nv = {nv} numbers > 0")
    if solver != "hddp":
        raise ProblemError(at, f"given with solver = {solver!r}; only \"hddp\" takes control bounds")
    return limits


def joint_limit_bounds(urdf: Path, velocity: bool, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the joint limits' hinge starts, per state coordinate (q then v), as the Rust
    ``JointLimits::from_model``: a joint's position limits where both are finite, and with
    ``velocity`` ``|v_j| <= velocity_j`` where that is finite and > 0, each moved inwards by
    ``margin`` (at most half the range); infinite where a coordinate is free."""
    model = pin.buildModelFromUrdf(str(urdf))
    nv = model.nv
    lower, upper = np.full(2 * nv, -np.inf), np.full(2 * nv, np.inf)
    for joint in model.joints[1:]:
        iq, iv = joint.idx_q, joint.idx_v
        if joint.nq == 1:  # a continuous joint, (cos, sin), has no position limit
            lo, up = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
            if math.isfinite(lo) and math.isfinite(up) and abs(lo) < 1e300 and abs(up) < 1e300:
                m = min(margin, 0.5 * (up - lo))
                lower[iv], upper[iv] = lo + m, up - m
        vel = float(model.velocityLimit[iv])
        if velocity and math.isfinite(vel) and 0 < vel < 1e300:
            m = min(margin, vel)
            lower[nv + iv], upper[nv + iv] = -(vel - m), vel - m
    return lower, upper


def _task(i: int, t: dict, robot: str, nv: int, frames: list[str], x0: np.ndarray, g0, urdf: Path,
          where: str | None = None) -> Task:
    """Task ``i`` of the file, its errors naming ``tasks[i]`` (or ``where``: the task that
    ``limits = "urdf"`` adds is named ``limits``)."""
    at = lambda f: f"{where or f'tasks[{i}]'}.{f}"  # noqa: E731
    nx = 2 * nv
    kind = t.get("kind")
    if kind is None:
        raise ProblemError(at("kind"), f"missing; give one of {', '.join(TASK_FIELDS)}")
    if kind not in TASK_FIELDS:
        raise ProblemError(at("kind"), f"{kind!r}; give one of {', '.join(TASK_FIELDS)}")
    for key in t:
        if key != "kind" and key not in TASK_FIELDS[kind]:
            raise ProblemError(at(key), f"not a field of a {kind} task (it takes kind, {', '.join(TASK_FIELDS[kind])})")
    timing = t.get("timing", "both" if kind == "joint_limits" else "final")
    if timing not in TIMINGS:
        raise ProblemError(at("timing"), f"{timing!r}; give one of {', '.join(TIMINGS)}")
    if kind == "reach":
        frame = t.get("frame")
        if frame is None:
            raise ProblemError(at("frame"), f"missing; give a task frame of robot '{robot}' ({', '.join(frames)})")
        if frame not in frames:
            raise ProblemError(at("frame"), f"{frame!r} is not a task frame of robot '{robot}'; give one of {', '.join(frames)}")
        if "target" not in t:
            raise ProblemError(at("target"), "missing; give the target point [x, y, z] in m (world frame)")
        target = _numbers(at("target"), t["target"], 3, "the target point [x, y, z] in m (world frame)")
        return Task("reach", f"reach {frame}", timing, _weight(at("weight"), t), frame=frame, target=tuple(float(a) for a in target))
    if kind == "effort":
        ref = t.get("reference")
        if ref is None:
            reference = np.zeros(nv)
        elif ref == "gravity":
            reference = g0()
        elif isinstance(ref, list):
            reference = _numbers(at("reference"), ref, nv, f"nv = {nv} torques for robot '{robot}'")
        else:
            raise ProblemError(at("reference"), f"{ref!r}; give \"gravity\" (gravity compensation at x0) or a list of nv = {nv} torques")
        return Task("effort", "effort", "running", _weight(at("weight"), t), reference=tuple(float(r) for r in reference))
    if kind == "posture":
        ref = t.get("reference")
        if ref is None:
            raise ProblemError(at("reference"), f"missing; give \"x0\" or a list of 2 nv = {nx} numbers (q then v)")
        if ref == "x0":
            reference = x0
        elif isinstance(ref, list):
            reference = _numbers(at("reference"), ref, nx, f"2 nv = {nx} for robot '{robot}' (q then v)")
        else:
            raise ProblemError(at("reference"), f"{ref!r}; give \"x0\" or a list of 2 nv = {nx} numbers (q then v)")
        if "weights" not in t:
            raise ProblemError(at("weights"), f"missing; give 2 nv = {nx} weights >= 0 (q then v), not all zero")
        weights = _numbers(at("weights"), t["weights"], nx, f"one weight >= 0 per state coordinate, 2 nv = {nx} (q then v)")
        if (weights < 0).any():
            j = int(np.argmax(weights < 0))
            raise ProblemError(f"{at('weights')}[{j}]", f"{weights[j]}; weights must be >= 0")
        if not weights.any():
            raise ProblemError(at("weights"), "all zero; give at least one positive weight")
        return Task("posture", "posture", timing, 1.0, reference=tuple(float(r) for r in reference), weights=tuple(float(w) for w in weights))
    if kind == "joint_limits":
        velocity = t.get("velocity", False)
        if not isinstance(velocity, bool):
            raise ProblemError(at("velocity"), f"{velocity!r}; give true or false")
        margin = t.get("margin", 0.0)
        if not _is_number(margin) or not (margin >= 0 and math.isfinite(margin)):
            raise ProblemError(at("margin"), f"{margin!r}; must be finite and >= 0 (rad, rad/s)")
        lower, upper = joint_limit_bounds(urdf, velocity, float(margin))
        if not (np.isfinite(lower).any() or np.isfinite(upper).any()):
            raise ProblemError(at("kind"), f"joint_limits, but the URDF of robot '{robot}' has no finite limit")
        return Task("joint_limits", "joint limits", timing, _weight(at("weight"), t), lower=tuple(lower), upper=tuple(upper),
                    velocity=velocity, margin=float(margin))
    w = _weight(at("weight"), t)
    return Task("final_velocity", "final velocity", "final", w, reference=tuple([0.0] * nx), weights=tuple([0.0] * nv + [w] * nv))


# --- Costs --------------------------------------------------------------------------------


def _phi(task: Task, x, u, position):
    """The task's cost at one step (``u`` None at the end) as an expression or a number;
    ``position(frame, q)`` gives a frame origin. Posture and final velocity carry their
    weights per coordinate."""
    nv = len(x) // 2 if isinstance(x, np.ndarray) else x.shape[0] // 2
    if task.kind == "reach":
        r = position(task.frame, x[:nv]) - np.array(task.target)
        return task.weight * _dot(r, r)
    if task.kind == "effort":
        d = u - np.array(task.reference)
        return task.weight * _dot(d, d)
    if task.kind == "joint_limits":
        return task.weight * _hinge_squares(x, task.lower, task.upper)
    d = x - np.array(task.reference)
    return _dot(np.array(task.weights) * d if isinstance(d, np.ndarray) else ca.DM(task.weights) * d, d)


def _hinge_squares(x, lower, upper):
    """``sum_k h_k^2``, ``h(s) = max(0, s - upper) + min(0, s - lower)`` over the coordinates
    with a bound (the Rust ``JointLimits`` cost, C1)."""
    numeric = isinstance(x, np.ndarray)
    fmax, fmin = (max, min) if numeric else (ca.fmax, ca.fmin)
    total = 0.0
    for k, (lo, up) in enumerate(zip(lower, upper)):
        if not (math.isfinite(lo) or math.isfinite(up)):
            continue
        h = 0.0
        if math.isfinite(up):
            h = h + fmax(0.0, x[k] - up)
        if math.isfinite(lo):
            h = h + fmin(0.0, x[k] - lo)
        total = total + h * h
    return float(total) if numeric else total


def _dot(a, b):
    return float(np.dot(a, b)) if isinstance(a, np.ndarray) else ca.dot(a, b)


def task_cost(task: Task, states, controls, position) -> object:
    """``G = sum_{i<N} phi(x_i, u_i) + phi_N(x_N)`` along a trajectory (states: N+1 columns or
    rows, controls: N), exactly as the Rust ``task_cost``: running costs at ``x_0 .. x_{N-1}``."""
    n = len(controls)
    total = 0.0
    if task.kind == "effort" or task.running:
        for i in range(n):
            total = total + _phi(task, states[i], controls[i], position)
    if task.kind != "effort" and task.final:
        total = total + _phi(task, states[n], None, position)
    return total


# --- Pinocchio re-simulation --------------------------------------------------------------


class PinocchioRobot:
    """Pinocchio's own ABA and kinematics on the generated robot's lumped URDF, in our
    one-coordinate-per-joint convention (a continuous joint's angle becomes ``(cos, sin)``)."""

    def __init__(self, urdf: Path):
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        self.nv = self.model.nv
        self._frame_ids: dict[str, int] = {}

    def configuration(self, q: np.ndarray) -> np.ndarray:
        return pinocchio_q(self.model, q)

    def step(self, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Semi-implicit Euler with ``pin.aba``."""
        q, v = x[: self.nv], x[self.nv:]
        a = pin.aba(self.model, self.data, self.configuration(q), v, u)
        v_next = v + dt * a
        return np.concatenate([q + dt * v_next, v_next])

    def simulate(self, x0: np.ndarray, controls: np.ndarray, dt: float) -> np.ndarray:
        states = [np.array(x0, float)]
        for u in controls:
            states.append(self.step(states[-1], u, dt))
        return np.array(states)

    def position(self, frame: str, q: np.ndarray) -> np.ndarray:
        if frame not in self._frame_ids:
            self._frame_ids[frame] = self.model.getFrameId(frame)
        fid = self._frame_ids[frame]
        pin.framesForwardKinematics(self.model, self.data, self.configuration(q))
        return np.array(self.data.oMf[fid].translation)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, self.configuration(q)))


# --- The NLP cascade ----------------------------------------------------------------------


def ipopt_options(verbose: bool = False, max_iter: int = MAX_ITER, warm: bool = False) -> dict:
    """IPOPT settings of every solve: tight tolerances (optima to ~1e-10 relative), no bound
    relaxation (it would loosen the hierarchy constraints ``G_j <= G_j* + tol`` by ~1e-8, the
    size of the slack itself), exact Hessians, MUMPS on one BLAS thread (deterministic).
    ``warm``: start from given multipliers with a small barrier parameter (the continuation
    steps of a stage, each close to the last)."""
    opts = {
        "ipopt.tol": 1e-12,
        "ipopt.dual_inf_tol": 1e-10,
        "ipopt.constr_viol_tol": 1e-12,
        "ipopt.compl_inf_tol": 1e-12,
        "ipopt.acceptable_tol": 1e-9,
        "ipopt.acceptable_constr_viol_tol": 1e-11,
        "ipopt.acceptable_compl_inf_tol": 1e-11,
        "ipopt.acceptable_iter": 10,
        "ipopt.max_iter": max_iter,
        "ipopt.mu_strategy": "adaptive",
        "ipopt.bound_relax_factor": 0.0,
        "ipopt.hessian_approximation": "exact",
        "ipopt.linear_solver": "mumps",
        "ipopt.print_level": 5 if verbose else 0,
        "ipopt.sb": "yes",
        "print_time": False,
    }
    if warm:
        opts.update({
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
            "ipopt.warm_start_slack_bound_push": 1e-9,
            "ipopt.mu_init": 1e-6,
        })
    return opts


@dataclass
class Stage:
    """One solved stage: what it minimised (one task, or every task for ilqr), its optimum,
    the IPOPT solves of its penalty continuation (``rho``, status, iterations), every task's
    cost and bound multiplier at its solution, the optimum corrected to exact bounds, and the
    starts tried."""

    objective: str
    optimum: float
    status: str
    iterations: int
    wall_time_s: float
    costs: list[float]
    continuation: list[dict]
    multipliers: list[float]
    corrected: float
    candidates: list[dict] = field(default_factory=list)


class Cascade:
    """The NLP of one problem, built once and solved for every stage.

    Variables ``w = (u_0, x_1, u_1, x_2, .., u_{N-1}, x_N)`` (each step's ``(x_i, u_i)`` one
    contiguous slice) and one elastic variable ``t_k >= 0`` per task. Parameters: weights
    ``c``, the penalty ``rho`` and scales ``s``. Objective ``sum_k c_k G_k + rho sum_k t_k``;
    constraints: the dynamics ``f(x_i, u_i) - x_{i+1} = 0``, then ``s_k G_k - t_k <= s_k b_k``.

    A stage fixes ``t_k = 0`` for the tasks it does not constrain. The constrained ones enter
    relative to their bound, ``G_j / b_j - t_j <= 1`` (parameters ``s_j = 1 / b_j``), so that
    IPOPT's absolute constraint tolerance (1e-12) is relative to each bound and the penalty
    weighs every task alike. The elastic form is an exact penalty: once ``rho`` exceeds every
    (relative) multiplier, ``t = 0`` and the solution is that of ``min G_k s.t. G_j <= b_j``. The direct form is badly conditioned on
    conflicting tasks (the feasible set ``G_j <= G_j* + tol`` is a thin shell around the
    optimal set of the stage above, with multipliers up to ~1e8), and IPOPT crawls along it; the
    elastic form, with ``rho`` raised tenfold from a small value and each solve warm-started
    from the last, follows the solution as the constraints tighten.

    The constraint Jacobian and the Hessian of the Lagrangian are assembled from per-step SX
    functions (a block-banded Jacobian, a block-diagonal Hessian), an order of magnitude faster
    than CasADi's generic MX derivatives."""

    def __init__(self, problem: Problem, hard_limits: bool = False):
        self.problem = p = problem
        #: Whether the joint-limits tasks' hinge bounds are also bounds of the states (``--hard-limits``).
        self.hard_limits = hard_limits
        self.sym = sym = _symbolic(p.urdf)
        nv, n, k_tasks = p.nv, p.horizon, len(p.tasks)
        nx = 2 * nv
        nz = nx + nv
        self.nx, self.nu, self.nz, self.k = nx, nv, nz, k_tasks
        position = lambda frame, q: sym.frame_position(q, frame)  # noqa: E731

        # Per-step SX functions.
        xs, us, lam, a = ca.SX.sym("x", nx), ca.SX.sym("u", nv), ca.SX.sym("lam", nx), ca.SX.sym("a", k_tasks)
        z = ca.vertcat(xs, us)
        x_next = sym.step(xs[:nv], xs[nv:], us, p.dt)
        zero = ca.SX(1, 1)
        run = ca.vertcat(*[_phi(t, xs, us, position) if (t.kind == "effort" or t.running) else zero for t in p.tasks])
        fin = ca.vertcat(*[_phi(t, xs, None, position) if (t.kind != "effort" and t.final) else zero for t in p.tasks])
        self.step = ca.Function("f", [xs, us], [x_next])
        step_jac = ca.Function("f_z", [xs, us], [ca.jacobian(x_next, z)])
        run_f = ca.Function("phi", [xs, us], [run, ca.jacobian(run, z)])
        fin_f = ca.Function("phi_N", [xs], [fin, ca.jacobian(fin, xs)])
        lagrangian = ca.dot(lam, x_next) + ca.dot(a, run)
        hess_step = ca.Function("H", [xs, us, lam, a], [ca.triu(ca.hessian(lagrangian, z)[0])])
        hess_final = ca.Function("H_N", [xs, a], [ca.triu(ca.hessian(ca.dot(a, fin), xs)[0])])

        # The NLP (MX), each per-step function mapped over the horizon.
        w = ca.MX.sym("w", nz * n)
        t = ca.MX.sym("t", k_tasks)
        c, rho, scale = ca.MX.sym("c", k_tasks), ca.MX.sym("rho"), ca.MX.sym("s", k_tasks)
        v, par = ca.vertcat(w, t), ca.vertcat(c, rho, scale)
        W = ca.reshape(w, nz, n)
        U, X = W[:nv, :], W[nv:, :]
        Xprev = ca.horzcat(ca.DM(p.x0), X[:, : n - 1])
        dynamics = ca.reshape(self.step.map(n)(Xprev, U) - X, -1, 1)
        run_all, run_jac = run_f.map(n)(Xprev, U)
        fin_val, fin_jac = fin_f(X[:, n - 1])
        costs = ca.sum2(run_all) + fin_val
        self.m_dyn = nx * n
        self.n_w = nz * n
        g = ca.vertcat(dynamics, scale * costs - t)
        self.cost_function = ca.Function("G", [w], [costs])

        # Jacobian of g: dynamics rows of step i span the columns of (x_i, u_i, x_{i+1}).
        fz = step_jac.map(n)(Xprev, U)
        minus_i = -ca.DM.eye(nx)
        rows = []
        for i in range(n):
            block = fz[:, i * nz: (i + 1) * nz]
            start = i * nz - nx
            if i == 0:
                block, start = block[:, nx:], 0
            block = ca.horzcat(block, minus_i)
            rows.append(ca.horzcat(ca.MX(nx, start), block, ca.MX(nx, n * nz - start - block.shape[1])))
        cost_rows = ca.horzcat(run_jac[:, nx:nz], *[run_jac[:, i * nz:(i + 1) * nz] for i in range(1, n)], fin_jac)
        jac = ca.blockcat([[ca.vertcat(*rows), ca.MX(self.m_dyn, k_tasks)], [ca.mtimes(ca.diag(scale), cost_rows), -ca.DM.eye(k_tasks)]])
        jac_g = ca.Function("nlp_jac_g", [v, par], [g, jac], ["x", "p"], ["g", "jac_g_x"])

        # Hessian of sigma f + lam_g' g: task k enters with sigma c_k + (its constraint's multiplier).
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        coeff = lam_f * c + scale * lam_g[self.m_dyn:]
        hs = hess_step.map(n)(Xprev, U, ca.reshape(lam_g[: self.m_dyn], nx, n), ca.repmat(coeff, 1, n))
        blocks = [hs[nx:, nx:nz]] + [hs[:, i * nz:(i + 1) * nz] for i in range(1, n)] + [hess_final(X[:, n - 1], coeff), ca.MX(k_tasks, k_tasks)]
        hess = ca.Function("nlp_hess_l", [v, par, lam_f, lam_g], [ca.diagcat(*blocks)], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self._nlp = {"x": v, "p": par, "f": ca.dot(c, costs) + rho * ca.sum1(t), "g": g}
        self._derivatives = {"jac_g": jac_g, "hess_lag": hess}
        self._solvers: dict[tuple, ca.Function] = {}

    def solver(self, warm: bool, verbose: bool, max_iter: int) -> ca.Function:
        key = (warm, verbose, max_iter)
        if key not in self._solvers:
            self._solvers[key] = ca.nlpsol("reference", "ipopt", self._nlp, {**ipopt_options(verbose, max_iter, warm), **self._derivatives})
        return self._solvers[key]

    def pack(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        return np.concatenate([np.concatenate([controls[i], states[i + 1]]) for i in range(self.problem.horizon)])

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        W = np.asarray(w)[: self.n_w].reshape(self.problem.horizon, self.nz)
        return np.vstack([self.problem.x0, W[:, self.nu:]]), W[:, : self.nu].copy()

    def rollout(self, controls: np.ndarray) -> np.ndarray:
        """States from ``x0`` under ``controls`` with the symbolic step."""
        states = [self.problem.x0]
        for u in controls:
            states.append(np.array(self.step(states[-1], u)).ravel())
        return np.array(states)

    def costs(self, w: np.ndarray) -> list[float]:
        """Every task's cost at ``w`` (on the NLP's own states)."""
        return [float(v) for v in np.array(self.cost_function(np.asarray(w)[: self.n_w])).ravel()]

    def solve_stage(self, weights: np.ndarray, bounds: dict[int, float], w0: np.ndarray, name: str,
                    verbose: bool = False, max_iter: int = MAX_ITER, log=None,
                    rho_starts: tuple[float, ...] = RHO_STARTS) -> tuple[np.ndarray, Stage]:
        """Minimises ``sum_k weights_k G_k`` under the dynamics and ``G_j <= bounds[j]``, from
        ``w0``; returns the solution ``w`` and the stage's record.

        Without bounds this is one IPOPT solve. With bounds, one penalty continuation per
        entry of ``rho_starts`` (its first ``rho``, relative to the objective at ``w0``), each
        from ``w0``, smallest first; the lowest optimum wins, compared with every bound met
        exactly (``optimum_corrected``: the optimum plus each multiplier times its bound's
        violation, within IPOPT's tolerance, to first order). Conflicting tasks leave many local
        optima, and the continuation's start decides which one it finds. Once a start is exact
        at its first ``rho`` (no task traded), the larger ones are skipped. Raises
        SolveError when every continuation fails."""
        if not bounds:
            w, stage = self._continuation(weights, bounds, w0, name, verbose, max_iter, log, 0.0)
            stage.candidates = [{"rho_start": None, "optimum": stage.optimum, "iterations": stage.iterations}]
            return w, stage
        best, candidates, errors, total = None, [], [], 0.0
        for rho_start in sorted(rho_starts):
            if best is not None and len(best[1].continuation) == 1:
                break  # exact at its first rho: a larger start begins where it ended
            started = time.perf_counter()
            try:
                w, stage = self._continuation(weights, bounds, w0, name, verbose, max_iter, log, rho_start)
            except SolveError as e:
                total += time.perf_counter() - started
                candidates.append({"rho_start": rho_start, "error": str(e).split(": ", 2)[-1]})
                errors.append(str(e))
                continue
            total += time.perf_counter() - started
            candidates.append({"rho_start": rho_start, "optimum": stage.optimum, "optimum_corrected": stage.corrected,
                               "iterations": stage.iterations, "wall_time_s": round(stage.wall_time_s, 3)})
            if log:
                log(f"    start rho {rho_start:g}: optimum {stage.optimum:.10g}, {stage.iterations} iterations")
            if best is None or stage.corrected < best[1].corrected:
                best = (w, stage)
        if best is None:
            raise SolveError("; ".join(errors))
        w, stage = best
        stage.candidates = candidates
        stage.iterations = sum(c.get("iterations", 0) for c in candidates)
        stage.wall_time_s = total
        return w, stage

    def _continuation(self, weights, bounds, w0, name, verbose, max_iter, log, rho_start) -> tuple[np.ndarray, Stage]:
        """One penalty continuation: rho from ``rho_start`` times the objective at ``w0``, then
        up by RHO_FACTOR after each solve (warm-started from the last), until every elastic
        variable is zero (below 1e-14, relative to its bound). A warm solve gets WARM_MAX_ITER
        iterations; when one fails, the step is retried from the last solution with the
        square root of the factor (the factor grows back after a success)."""
        k = self.k
        elastic = np.array([j in bounds for j in range(k)])
        lower, upper = np.full(self.n_w, -np.inf), np.full(self.n_w, np.inf)
        if self.problem.torque_limits is not None:  # w = (u_0, x_1, u_1, x_2, ...)
            for i in range(self.problem.horizon):
                lower[i * self.nz: i * self.nz + self.nu] = -self.problem.torque_limits
                upper[i * self.nz: i * self.nz + self.nu] = self.problem.torque_limits
        for t in (t for t in self.problem.tasks if self.hard_limits and t.kind == "joint_limits"):
            for i in range(self.problem.horizon):  # x_{i+1} follows u_i
                at = i * self.nz + self.nu
                lower[at: at + self.nx] = np.maximum(lower[at: at + self.nx], t.lower)
                upper[at: at + self.nx] = np.minimum(upper[at: at + self.nx], t.upper)
        args = {
            "lbx": np.concatenate([lower, np.zeros(k)]),
            "ubx": np.concatenate([upper, np.where(elastic, np.inf, 0.0)]),
            "lbg": np.concatenate([np.zeros(self.m_dyn), np.full(k, -np.inf)]),
        }
        b = np.array([bounds.get(j, 0.0) for j in range(k)])
        scale = np.where(elastic, 1.0 / np.maximum(b, 1e-12), 1.0)
        args["ubg"] = np.concatenate([np.zeros(self.m_dyn), np.where(elastic, scale * b, np.inf)])
        t_tol = 1e-14
        objective0 = float(np.dot(weights, self.costs(w0)))
        rho = rho_start * max(abs(objective0), 1e-6)
        last = None  # (rho, x, lam_g, lam_x) of the last solve that succeeded
        x = np.concatenate([np.asarray(w0)[: self.n_w], np.zeros(k)])
        factor, steps, seconds, iterations = RHO_FACTOR, [], 0.0, 0
        while True:
            warm = last is not None
            cap = min(max_iter, WARM_MAX_ITER if warm else START_MAX_ITER if elastic.any() else max_iter)
            solver = self.solver(warm, verbose, cap)
            start = time.perf_counter()
            sol = solver(x0=last[1] if warm else x, p=np.concatenate([weights, [rho], scale]), **args,
                         **({"lam_g0": last[2], "lam_x0": last[3]} if warm else {}))
            seconds += time.perf_counter() - start
            stats = solver.stats()
            status = stats.get("return_status", "unknown")
            count = int(stats.get("iter_count", 0))
            iterations += count
            steps.append({"rho": rho, "status": status, "iterations": count})
            if status not in SOLVED:
                if not warm or factor < RHO_FACTOR_MIN:
                    raise SolveError(f"{self.problem.path.name}: stage '{name}': IPOPT returned {status} after "
                                     f"{count} iterations (rho {rho:.3g}, max_iter {cap})")
                factor = math.sqrt(factor)
                rho = last[0] * factor
                if log:
                    log(f"      rho {steps[-1]['rho']:.3g}: {status} after {count} iterations; retrying at {rho:.3g}")
                continue
            x = np.array(sol["x"]).ravel()
            last = (rho, x, np.array(sol["lam_g"]).ravel(), np.array(sol["lam_x"]).ravel())
            slack = x[self.n_w:]
            if log and elastic.any():
                log(f"      rho {rho:.3g}: {status}, {count} iterations, max t {slack.max():.3g}")
            if not elastic.any() or (slack <= t_tol).all():
                break
            if rho >= RHO_MAX:
                j = int(np.argmax(slack - t_tol))
                raise SolveError(f"{self.problem.path.name}: stage '{name}': task '{self.problem.tasks[j].name}' stays "
                                 f"{slack[j]:.3g} above its bound at penalty rho = {rho:.3g}")
            factor = min(RHO_FACTOR, factor * factor)
            rho *= factor
        w = x[: self.n_w]
        lam_g = last[2]
        costs = self.costs(w)
        optimum = float(np.dot(weights, costs))
        multipliers = [float(m) for m in scale * lam_g[self.m_dyn:]]
        over = np.where(elastic, np.maximum(0.0, np.array(costs) - b), 0.0)
        corrected = optimum + float(np.dot(multipliers, over))
        return w, Stage(name, optimum, status, iterations, seconds, costs, steps, multipliers, corrected)


@dataclass
class Start:
    """Initial controls for the cascade, from a solution file (``hddp solve --out`` or a
    reference): its ``controls``, N rows of nv numbers."""
    path: Path
    controls: np.ndarray


def load_start(path: Path, problem: Problem) -> Start:
    """The ``controls`` of the JSON file ``path``, checked against ``problem``'s N and nv."""
    where = f"--start {path}"
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as e:
        raise ProblemError(where, f"cannot read it ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ProblemError(where, "not a text file; give an hddp solve --out file or a reference") from None
    except json.JSONDecodeError as e:
        raise ProblemError(where, f"not JSON ({e.msg} at line {e.lineno}); give an hddp solve --out file or a reference") from None
    controls = doc.get("controls") if isinstance(doc, dict) else None
    if not isinstance(controls, list):
        raise ProblemError(where, "has no \"controls\" list; give an hddp solve --out file or a reference")
    try:
        u = np.array(controls, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ProblemError(where, "\"controls\" must be N lists of nv numbers") from None
    if u.shape != (problem.horizon, problem.nv):
        raise ProblemError(where, f"\"controls\" is {'x'.join(map(str, u.shape))}, the problem needs "
                                  f"{problem.horizon}x{problem.nv} (horizon x nv)")
    if not np.all(np.isfinite(u)):
        raise ProblemError(where, "\"controls\" has a non-finite number")
    return Start(Path(path), u)


def stage_objectives(problem: Problem) -> list[tuple[str, list[int]]]:
    """(name, tasks summed) of each stage: one per task in priority order, or one weighted
    sum of every task for ``solver = "ilqr"``."""
    if problem.solver == "ilqr":
        return [("weighted sum", list(range(len(problem.tasks))))]
    return [(t.name, [k]) for k, t in enumerate(problem.tasks)]


def solve(problem: Problem, verbose: bool = False, max_iter: int = MAX_ITER, log=print,
          rho_starts: tuple[float, ...] = RHO_STARTS, start: Start | None = None, hard_limits: bool = False) -> dict:
    """Solves the cascade, re-simulates with Pinocchio, and returns the reference (a dict in
    the JSON layout of :func:`render`). The first stage starts from the rollout of the
    problem's initial controls, or of ``start``'s controls (another solver's solution: the
    cascade then finds the lexicographic optimum nearest to it, a local one). With
    ``hard_limits`` the joint-limits tasks' bounds also bound the NLP's states: a stricter
    problem (no coordinate beyond its bound at all, where the hinge allows sqrt(tol_abs / w)),
    well posed where the hinge's constraint is degenerate (many velocity limits active: its
    gradient vanishes on the bounds, and IPOPT's effort stages fail)."""
    cascade = Cascade(problem, hard_limits)
    u0 = np.tile(problem.initial_controls, (problem.horizon, 1)) if start is None else start.controls
    w = cascade.pack(cascade.rollout(u0), u0)
    stages: list[Stage] = []
    bounds: dict[int, float] = {}
    plan = stage_objectives(problem)
    for s, (name, terms) in enumerate(plan):
        weights = np.zeros(len(problem.tasks))
        weights[terms] = 1.0
        w, stage = cascade.solve_stage(weights, bounds, w, name, verbose, max_iter, log if verbose else None, rho_starts)
        stages.append(stage)
        log(f"  stage {s + 1}/{len(plan)} ({name}): optimum {stage.optimum:.10g}, {stage.status}, "
            f"{stage.iterations} iterations, {stage.wall_time_s:.1f} s" + _candidates_note(stage))
        if len(terms) == 1:
            bounds[terms[0]] = stage.optimum + problem.tol_abs
    states, controls = cascade.unpack(w)
    return _result(problem, cascade, [stage_record(st) for st in stages], states, controls, tuple(sorted(rho_starts)),
                   start)


def stage_record(st: Stage) -> dict:
    """A stage as recorded in a reference."""
    return {"objective": st.objective, "optimum": st.optimum, "optimum_corrected": st.corrected, "status": st.status, "iterations": st.iterations,
            "wall_time_s": round(st.wall_time_s, 3), "costs": st.costs, "multipliers": st.multipliers,
            "continuation": st.continuation, "candidates": st.candidates}


def _candidates_note(stage: Stage) -> str:
    found = [c for c in stage.candidates if "optimum" in c and c["rho_start"] is not None]
    if len(stage.candidates) <= 1:
        return ""
    spread = ", ".join(f"{c['optimum']:.6g}" for c in found)
    failed = len(stage.candidates) - len(found)
    return f" (best of {len(found)} starts: {spread}" + (f"; {failed} failed" if failed else "") + ")"


def _result(problem: Problem, cascade: Cascade, stages: list[dict], nlp_states: np.ndarray, controls: np.ndarray,
            rho_starts: tuple, start: Start | None = None) -> dict:
    """The reference of a solution. Its states are the rollout of its controls with the
    generated code's model (what a solver simulating these controls gets); the NLP's own states
    differ from them by IPOPT's dynamics defects, amplified along the horizon on fast motions."""
    nv = problem.nv
    states = cascade.rollout(controls)
    defect = max(float(np.max(np.abs(np.array(cascade.step(x, u)).ravel() - y))) for x, u, y in zip(nlp_states[:-1], controls, nlp_states[1:]))
    robot = PinocchioRobot(problem.urdf)
    resim = robot.simulate(problem.x0, controls, problem.dt)
    costs = [task_cost(t, resim, controls, robot.position) for t in problem.tasks]
    hierarchy = [
        {"task": problem.tasks[k].name, "optimum": st["optimum"], "bound": st["optimum"] + problem.tol_abs, "final": costs[k]}
        for k, st in enumerate(stages[:-1])
    ] if problem.solver != "ilqr" else []
    finals = {t.frame: [float(a) for a in robot.position(t.frame, resim[-1][:nv])] for t in problem.tasks if t.kind == "reach"}
    return {
        "format": REFERENCE_FORMAT,
        "made_by": f"scripts/codegen reference {_display_path(problem.path)}"
        + (f" --tol-abs {problem.tol_abs_override!r}" if problem.tol_abs_override is not None else "")
        + (f" --starts {','.join(f'{r:g}' for r in rho_starts)}" if rho_starts != tuple(sorted(RHO_STARTS)) else "")
        + (f" --start {_display_path(start.path)}" if start is not None else "")
        + (" --hard-limits" if cascade.hard_limits else ""),
        "problem": problem_record(problem),
        "versions": versions(),
        "solver": problem.solver,
        "tol_abs": problem.tol_abs,
        "rho_starts": list(rho_starts),
        "task_names": [t.name for t in problem.tasks],
        "stages": stages,
        "hierarchy": hierarchy,
        "costs": costs,
        "resimulation_error": float(np.max(np.abs(resim - states))),
        "nlp_defect": defect,
        "nlp_state_difference": float(np.max(np.abs(nlp_states - states))),
        "max_abs_tau": float(np.max(np.abs(controls))),
        "max_abs_v_final": float(np.max(np.abs(resim[-1][nv:]))),
        "max_abs_v": float(np.max(np.abs(resim[:, nv:]))),
        "final_frame_positions": finals,
        "states": [[float(a) for a in x] for x in states],
        "controls": [[float(a) for a in u] for u in controls],
    }


def problem_record(problem: Problem) -> dict:
    """The problem as solved, every default resolved: what a reference records, and what a
    problem file must still resolve to for its reference to hold (comments may change)."""
    return {
        "file": problem.path.name,
        "path": _display_path(problem.path),
        "robot": problem.robot,
        "horizon": problem.horizon,
        "dt": problem.dt,
        "x0": [float(a) for a in problem.x0],
        "initial_controls": [float(a) for a in problem.initial_controls],
        "solver": problem.solver,
        "tol_abs": problem.tol_abs,
        "tasks": [t.as_json() for t in problem.tasks],
        **({} if problem.torque_limits is None else {"torque_limits": [float(a) for a in problem.torque_limits]}),
    }


def _display_path(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def versions() -> dict:
    """Versions of the tools that made a reference."""
    return {"hddp_codegen": CODEGEN_VERSION, "casadi": ca.__version__, "ipopt": ipopt_version(),
            "pinocchio": pin.__version__, "numpy": np.__version__}


def ipopt_version() -> str | None:
    """IPOPT's version, read from the name of the library bundled with CasADi (None if absent)."""
    for lib in sorted(Path(ca.__file__).parent.glob("libipopt.so.*")) + sorted(Path(ca.__file__).parent.glob("libipopt.*.dylib")):
        m = re.search(r"(\d+\.\d+\.\d+)", lib.name)
        if m:
            return m.group(1)
    return None


# --- Output -------------------------------------------------------------------------------


def render(reference: dict) -> str:
    """JSON text of a reference: keys in the order built, floats in repr precision, one line
    per state or control vector."""
    return _render(reference, 0) + "\n"


def _render(v, depth: int) -> str:
    pad, inner = " " * depth, " " * (depth + 1)
    if isinstance(v, dict):
        if not v:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_render(val, depth + 1)}" for k, val in v.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(v, list):
        if all(not isinstance(a, (dict, list)) for a in v):
            return "[" + ", ".join(_render(a, depth + 1) for a in v) + "]"
        return "[\n" + ",\n".join(inner + _render(a, depth + 1) for a in v) + "\n" + pad + "]"
    if isinstance(v, float):
        if not math.isfinite(v):
            raise SolveError(f"non-finite number {v} in a reference")
        return repr(float(v))
    return json.dumps(v)


#: How far a reference's states may be from Pinocchio's re-simulation of its controls, relative
#: to the largest state (IPOPT satisfies each step's dynamics to 1e-12; fast motions amplify it).
TOL_RESIMULATION = 1e-10
#: How far a task may be above its stage's optimum + tol_abs, relative to that bound (IPOPT's
#: acceptable constraint violation).
TOL_HIERARCHY = 1e-11


def task_from_json(t: dict, urdf: Path) -> Task:
    """A task as a reference records it ([`Task.as_json`]); joint limits get their bounds from
    the robot's URDF again (the record keeps ``velocity`` and ``margin``: JSON has no infinity)."""
    task = Task(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in t.items()})
    if task.kind == "joint_limits":
        lower, upper = joint_limit_bounds(urdf, task.velocity, task.margin)
        task = dataclasses.replace(task, lower=tuple(lower), upper=tuple(upper))
    return task


def check(reference: dict) -> list[str]:
    """What is wrong with a reference (empty if nothing): its states against Pinocchio's
    re-simulation of its controls (TOL_RESIMULATION), its recorded costs against those
    recomputed on that re-simulation, and the hierarchy (TOL_HIERARCHY)."""
    problems = []
    p = reference["problem"]
    urdf = _robot_dir(p["robot"]) / "model.urdf"
    robot = PinocchioRobot(urdf)
    controls = np.array(reference["controls"])
    states = np.array(reference["states"])
    resim = robot.simulate(np.array(p["x0"]), controls, p["dt"])
    err = float(np.max(np.abs(resim - states)))
    scale = max(1.0, float(np.max(np.abs(states))))
    if not err <= TOL_RESIMULATION * scale:
        problems.append(f"states differ from Pinocchio's re-simulation by {err:.3g} (largest state {scale:.3g})")
    tasks = [task_from_json(t, urdf) for t in p["tasks"]]
    costs = [task_cost(t, resim, controls, robot.position) for t in tasks]
    for name, got, want in zip(reference["task_names"], costs, reference["costs"]):
        if not abs(got - want) <= 1e-12 + 1e-10 * abs(want):
            problems.append(f"{name}: recorded cost {want!r}, recomputed {got!r}")
    for h in reference["hierarchy"]:
        k = reference["task_names"].index(h["task"])
        if not costs[k] <= h["bound"] + TOL_HIERARCHY * max(1.0, abs(h["bound"])):
            problems.append(f"{h['task']}: {costs[k]!r} exceeds its stage's optimum + tol_abs = {h['bound']!r}")
    return problems


def default_output(problem_path: Path, out_dir: Path | None) -> Path:
    """``<out_dir>/<stem>.json``; ``tests/reference/`` by default."""
    return (Path(out_dir) if out_dir else REFERENCE_DIR) / f"{Path(problem_path).stem}.json"


# --- Files and batches --------------------------------------------------------------------


def problem_files(paths: list[str]) -> list[Path]:
    """The problem files named: files as given, folders as their ``*.toml`` (sorted)."""
    out: list[Path] = []
    for spec in paths:
        path = Path(spec)
        if path.is_dir():
            found = sorted(path.glob("*.toml"))
            if not found:
                raise ProblemError(spec, "a folder with no *.toml problem file")
            out.extend(found)
        else:
            out.append(path)
    return out


def solve_file(path: Path, out: Path, verbose: bool = False, tol_abs: float | None = None,
               max_iter: int = MAX_ITER, log=print, rho_starts: tuple[float, ...] = RHO_STARTS,
               start: Start | None = None, hard_limits: bool = False) -> dict:
    """Solves one problem file (from the controls of ``start``, a loaded solution file, if
    given), checks the reference and writes it (atomically) to ``out``."""
    from .io import write_atomic

    problem = load_problem(path, tol_abs)
    names = ", ".join(t.name for t in problem.tasks)
    log(f"{path.name}: {problem.robot}, N = {problem.horizon}, solver {problem.solver}, tasks: {names}"
        + (f", from the controls of {start.path}" if start is not None else ""))
    reference = solve(problem, verbose, max_iter, log, rho_starts, start, hard_limits)
    if Path(out).resolve().parent != REFERENCE_DIR.resolve():
        reference["made_by"] += f" --out-dir {_display_path(Path(out).parent)}"
    faults = check(reference)
    if faults:
        raise SolveError(f"{path.name}: the solution fails its checks: {'; '.join(faults)}")
    write_atomic(out, render(reference))
    return reference


def summary(reference: dict) -> str:
    """One line: every task's cost, max |tau|, max |v_N|, re-simulation error."""
    costs = ", ".join(f"{n} {c:.6g}" for n, c in zip(reference["task_names"], reference["costs"]))
    return (f"{costs}; max |tau| {reference['max_abs_tau']:.3g}, max |v_N| {reference['max_abs_v_final']:.3g}, "
            f"re-simulation error {reference['resimulation_error']:.2g}")


def _worker(job: tuple) -> tuple[str, dict | None, str | None, float]:
    path, out, verbose, tol_abs, max_iter, rho_starts, initial, hard_limits = job
    t0 = time.perf_counter()
    try:
        ref = solve_file(path, out, verbose, tol_abs, max_iter, lambda m: print(f"  [{path.name}] {m}", flush=True), rho_starts,
                         initial, hard_limits)
        return str(path), ref, None, time.perf_counter() - t0
    except ProblemError as e:
        return str(path), None, f"{path}: {e}", time.perf_counter() - t0
    except SolveError as e:
        return str(path), None, str(e), time.perf_counter() - t0


def run_batch(paths: list[str], out_dir: str | None = None, verbose: bool = False, tol_abs: float | None = None,
              max_iter: int = MAX_ITER, jobs: int = 1, log=print, rho_starts: tuple[float, ...] = RHO_STARTS,
              start: str | None = None, hard_limits: bool = False) -> int:
    """Solves every problem named (files or folders of ``*.toml``), ``jobs`` at a time, with a
    progress line and a running estimate of the time left after each; returns the number of
    problems that failed (each reported as one line). ``start``: a solution file whose controls
    start the cascade (one problem only). ``hard_limits``: see :func:`solve`."""
    files = problem_files(paths)
    if start is not None and len(files) != 1:
        raise ProblemError("--start", f"starts one problem, not {len(files)}; give a single problem file")
    initial = None
    if start is not None:
        # Read and checked once, here, before any solve (a bad problem file named as in a solve).
        try:
            problem = load_problem(files[0], tol_abs)
        except ProblemError as e:
            raise ProblemError(str(files[0]), str(e)) from None
        initial = load_start(Path(start), problem)
    outs = [default_output(f, out_dir) for f in files]
    seen: dict[Path, Path] = {}
    for f, o in zip(files, outs):
        if o in seen:
            raise ProblemError(str(f), f"writes the same output {o} as {seen[o]}; give problems distinct file names")
        seen[o] = f
    todo = [(f, o, verbose, tol_abs, max_iter, tuple(rho_starts), initial, hard_limits) for f, o in zip(files, outs)]
    start, failed = time.perf_counter(), 0

    def report(i: int, result: tuple) -> None:
        nonlocal failed
        path, data, error, seconds = result
        elapsed = time.perf_counter() - start
        left = len(todo) - i
        eta = f"about {_duration(elapsed / i * left)} left for {left} more" if left else f"{len(todo)} done in {_duration(elapsed)}"
        if error:
            failed += 1
            print(f"error: {error}", file=sys.stderr, flush=True)
            log(f"[{i}/{len(todo)}] {Path(path).name} failed ({seconds:.0f} s); {eta}")
        else:
            log(f"[{i}/{len(todo)}] {Path(path).name} ({seconds:.0f} s): {summary(data)}")
            log(f"    wrote {_display_path(default_output(Path(path), out_dir))}; {eta}")

    if jobs <= 1:
        for i, job in enumerate(todo, 1):
            report(i, _worker(job))
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_worker, job) for job in todo]
            for i, fut in enumerate(as_completed(futures), 1):
                report(i, fut.result())
    return failed


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"
