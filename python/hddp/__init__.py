"""hddp from Python: prioritized optimal control of robots by Hierarchical DDP.

The solvers are the Rust library's (the extension module ``hddp._hddp``); this package adds
the task helpers and builds problems as problem files describe them, so that a problem
solved here and the same file solved by ``hddp solve`` give the same numbers, bit for bit::

    import hddp
    p = hddp.load_problem("examples/test3.toml", max_iterations=30)
    s = p.solve()                 # s.costs, s.states (N+1, nx), s.controls (N, nu), s.gains ...

    coman = hddp.robot("coman")
    p = hddp.problem(coman, [hddp.reach("l_wrist", [0.3, 0.1, 0.35]), hddp.effort(1e-3)], horizon=50)

Every error is an :class:`HddpError` whose message names the field and says what is accepted.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ._hddp import HddpError, Problem, Robot, Solution, __version__, robot, robots

__all__ = [
    "HddpError",
    "Problem",
    "Robot",
    "Solution",
    "__version__",
    "effort",
    "final_velocity",
    "joint_limits",
    "load_problem",
    "posture",
    "problem",
    "python_task",
    "reach",
    "robot",
    "robots",
    "weighted",
]


def reach(frame: str, target: Sequence[float], timing: str = "final", weight: float = 1.0) -> dict:
    """Squared distance of a robot frame's origin to ``target`` (m, world frame), at the final
    state (``timing="final"``), at every step (``"running"``) or both (``"both"``)."""
    return {"kind": "reach", "frame": frame, "target": _vector("target", target), "timing": timing, "weight": weight}


def effort(weight: float = 1.0, reference: str | Sequence[float] | None = None) -> dict:
    """``weight |u - u_ref|^2`` at every step; ``reference``: None (zero), ``"gravity"`` (g(x0)) or nv torques."""
    task: dict[str, Any] = {"kind": "effort", "weight": weight}
    if reference is not None:
        task["reference"] = reference if isinstance(reference, str) else _vector("reference", reference)
    return task


def posture(reference: str | Sequence[float], weights: Sequence[float], timing: str = "final") -> dict:
    """``sum_j w_j (x_j - ref_j)^2``; ``reference``: ``"x0"`` or 2 nv numbers; ``weights``: 2 nv numbers >= 0."""
    ref = reference if isinstance(reference, str) else _vector("reference", reference)
    return {"kind": "posture", "reference": ref, "weights": _vector("weights", weights), "timing": timing}


def final_velocity(weight: float = 1.0) -> dict:
    """``weight |v_N|^2``: end the motion at rest."""
    return {"kind": "final_velocity", "weight": weight}


def joint_limits(weight: float = 1.0, velocity: bool = False, margin: float = 0.0, timing: str = "both") -> dict:
    """``weight sum_j hinge(x_j)^2``: zero inside the URDF's joint position limits (and, with
    ``velocity``, velocity limits) less ``margin``, quadratic outside; usually the first task."""
    return {"kind": "joint_limits", "weight": weight, "velocity": bool(velocity), "margin": margin, "timing": timing}


def weighted(terms: Iterable[Mapping[str, Any]], name: str | None = None) -> dict:
    """One priority level: the sum of ``terms`` (tasks from the helpers above, not weighted
    sums or Python tasks themselves), each with its own weight."""
    terms = [dict(t) for t in terms]
    if any(t.get("kind") == _PYTHON for t in terms):
        raise HddpError("weighted: a Python task cannot be a term of a weighted sum; give it its own level")
    task: dict[str, Any] = {"kind": "weighted", "terms": terms}
    if name is not None:
        task["name"] = name
    return task


def python_task(task: Any, weight: float = 1.0, timing: str = "final", name: str | None = None) -> dict:
    """A task written in Python, for prototyping: ``task.residual(x, u)`` returns the residual
    r (1-D) and ``task.jacobian(x, u)`` the pair ``(dr/dx, dr/du)`` (``dr/du`` may be None), with
    ``u`` None for a final cost; the cost is ``weight |r|^2`` (Gauss-Newton derivatives).
    Every evaluation calls Python (two calls per step and iteration), so it is much slower than
    the built-in tasks (see ``benches/python/overhead.py``)."""
    for method in ("residual", "jacobian"):
        if not callable(getattr(task, method, None)):
            raise HddpError(f"python task: {task!r} has no method {method}(x, u)")
    return {"kind": _PYTHON, "object": task, "weight": weight, "timing": timing, "name": name or type(task).__name__}


_PYTHON = "python"


def problem(
    robot: Robot | str,
    tasks: Iterable[Mapping[str, Any]],
    horizon: int = 50,
    *,
    x0: Sequence[float] | None = None,
    initial_controls: str | Sequence[float] = "gravity",
    solver: str = "hddp",
    torque_limits: str | Sequence[float] | None = None,
    settings: Mapping[str, Any] | None = None,
) -> Problem:
    """A problem on a compiled robot: ``tasks`` in priority order (from :func:`reach`,
    :func:`effort`, :func:`posture`, :func:`final_velocity`, :func:`joint_limits`, :func:`weighted`, :func:`python_task`), ``solver`` one of ``"hddp"``
    (strict priorities), ``"ilqr"`` (the tasks summed with their weights) or ``"poc"``;
    ``torque_limits`` ``"urdf"`` or nv limits, ``|u_j| <= limit_j`` at every step (HDDP only);
    ``settings`` any subset of the solver settings (``hddp::solver::Settings``)."""
    doc: dict[str, Any] = {
        "robot": robot.name if isinstance(robot, Robot) else robot,
        "horizon": horizon,
        "initial_controls": initial_controls if isinstance(initial_controls, str) else _vector("initial_controls", initial_controls),
        "solver": solver,
    }
    if x0 is not None:
        doc["x0"] = _vector("x0", x0)
    if torque_limits is not None:
        doc["torque_limits"] = torque_limits if isinstance(torque_limits, str) else _vector("torque_limits", torque_limits)
    if settings:
        doc["settings"] = dict(settings)
    doc["tasks"], custom = [], []
    for i, t in enumerate(tasks):
        t = dict(t)
        if t.get("kind") == _PYTHON and "object" in t:
            # A placeholder the file format accepts, replaced by the Python task when solving.
            custom.append((i, t["object"], t["name"], t["timing"], float(t["weight"])))
            t = {"kind": "effort"}
        doc["tasks"].append(t)
    return Problem.from_toml(_toml(doc), python_tasks=custom)


def load_problem(path: str | Path, max_iterations: int | None = None, threads: int | None = None, verbose: bool = False) -> Problem:
    """A problem file (TOML, as ``hddp solve`` reads it); ``max_iterations`` and ``threads``
    override its settings as the binary's flags do."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise HddpError(f"{path}: {e.strerror or e}") from None
    return Problem.from_toml(text, max_iterations=max_iterations, threads=threads, verbose=verbose)


def _vector(name: str, values: Any) -> list[float]:
    """``values`` as a list of floats, from any sequence or array of numbers (1-D)."""
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise HddpError(f"{name}: {values!r} is not a list of numbers") from None
    if a.ndim != 1:
        raise HddpError(f"{name}: an array of shape {a.shape}; give a 1-D list of numbers")
    return [float(v) for v in a]


def _toml_value(name: str, v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return "nan" if math.isnan(f) else ("inf" if f == math.inf else ("-inf" if f == -math.inf else repr(f)))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(f"{name}[{i}]", x) for i, x in enumerate(v)) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(f'{name}.{k}', x)}" for k, x in v.items()) + " }"
    raise HddpError(f"{name}: {v!r} ({type(v).__name__}) is not a number, string, bool or list")


def _toml(doc: Mapping[str, Any]) -> str:
    """A problem document as TOML: scalars, then [settings], then [[tasks]]."""
    lines = [f"{k} = {_toml_value(k, v)}" for k, v in doc.items() if k not in ("settings", "tasks")]
    if "settings" in doc:
        lines.append("[settings]")
        lines += [f"{k} = {_toml_value('settings.' + k, v)}" for k, v in doc["settings"].items()]
    for i, task in enumerate(doc.get("tasks", [])):
        lines.append("[[tasks]]")
        lines += [f"{k} = {_toml_value(f'tasks[{i}].{k}', v)}" for k, v in task.items()]
    return "\n".join(lines) + "\n"
