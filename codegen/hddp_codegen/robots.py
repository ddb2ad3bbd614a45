"""Loading robots into Pinocchio: URDF sources, joint selection (keep or lock) and the
catalog of the models the project derives and commits."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

#: Repository root (codegen/hddp_codegen/robots.py -> ../..).
ROOT = Path(__file__).resolve().parents[2]
#: Reference data beside the checkout (absent in a user's fresh clone).
SHARED = ROOT.parent / "shared"

ERD_PREFIX = "example-robot-data:"


class RobotError(ValueError):
    """A robot description or selection that cannot be used; the message says how to fix it."""


def resolve_urdf(spec: str) -> Path:
    """Path of a URDF given as a file path or as ``example-robot-data:<path in its share dir>``."""
    if spec.startswith(ERD_PREFIX):
        base = Path(pin.__file__).resolve()
        for parent in base.parents:
            share = parent / "share" / "example-robot-data"
            if share.is_dir():
                path = share / spec[len(ERD_PREFIX):]
                break
        else:
            raise RobotError("example-robot-data is not installed in this environment (see codegen/requirements.txt)")
    else:
        path = Path(spec)
    if not path.is_file():
        raise RobotError(f"URDF not found: {path}")
    return path


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def load_reduced(urdf: Path, keep: list[str] | None = None, lock: dict[str, float] | None = None) -> pin.Model:
    """Fixed-base Pinocchio model of ``urdf`` with only the ``keep`` joints free (all when None);
    the other joints and those in ``lock`` are locked (at the given value, neutral otherwise)."""
    try:
        full = pin.buildModelFromUrdf(str(urdf))
    except Exception as e:  # Pinocchio raises plain RuntimeError/ValueError
        raise RobotError(f"{urdf}: Pinocchio cannot read this URDF: {e}") from e
    names = list(full.names)[1:]
    lock = dict(lock or {})
    for name in list(keep or []) + list(lock):
        if name not in names:
            raise RobotError(f"unknown joint '{name}' in {urdf.name}; its joints are: {', '.join(names)}")
    locked = [n for n in names if (keep is not None and n not in keep) or n in lock]
    if not locked:
        return full
    q = pin.neutral(full)
    for name, value in lock.items():
        j = full.joints[full.getJointId(name)]
        if j.nq != 1:
            raise RobotError(f"joint '{name}' has {j.nq} configuration variables; it can only be locked at neutral")
        q[j.idx_q] = value
    return pin.buildReducedModel(full, [full.getJointId(n) for n in locked], q)


@dataclass(frozen=True)
class DerivedModel:
    """A model the project derives from a reference description and commits under models/."""

    name: str
    source: str
    keep: list[str] | None = None
    lock: dict[str, float] = field(default_factory=dict)
    note: str = ""

    @property
    def output(self) -> Path:
        return ROOT / "models" / f"{self.name}.urdf"

    def source_available(self) -> bool:
        try:
            catalog_source(self)
            return True
        except RobotError:
            return False


#: The paper's CoMan upper body: 11 joints, everything else locked at neutral, fixed base.
COMAN = DerivedModel(
    name="coman",
    source="../shared/models/coman/coman.urdf",
    keep="WaistLat WaistSag WaistYaw LShSag LShLat LShYaw LElbj RShSag RShLat RShYaw RElbj".split(),
    note="CoMan upper body of Romano et al. (ICRA 2015): 3 waist + 2 x 4 arm joints, the rest locked at neutral",
)

#: A robot of another maker: the Franka Emika Panda arm with its two prismatic fingers.
PANDA = DerivedModel(
    name="panda",
    source=ERD_PREFIX + "robots/panda_description/urdf/panda.urdf",
    note="Franka Emika Panda, 7 revolute joints and 2 prismatic fingers (mimic tag dropped)",
)

CATALOG = {m.name: m for m in (COMAN, PANDA)}


def catalog_source(model: DerivedModel) -> Path:
    """The reference URDF of a catalog model (paths relative to the repository root)."""
    spec = model.source
    if not spec.startswith(ERD_PREFIX):
        spec = str(ROOT / spec)
    return resolve_urdf(spec)


def configuration_bounds(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of our one-coordinate-per-joint configuration: the joint limits where finite,
    [-pi, pi] otherwise (continuous joints included, whose Pinocchio limits are for cos/sin)."""
    lo = np.full(model.nv, -np.pi)
    hi = np.full(model.nv, np.pi)
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nv != 1:
            raise RobotError(f"joint '{model.names[j]}' has {joint.nv} DoF; only one-DoF joints are supported")
        if joint.nq == 1:
            lower, upper = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
            lo[joint.idx_v] = lower if np.isfinite(lower) else -np.pi
            hi[joint.idx_v] = upper if np.isfinite(upper) else np.pi
    return lo, hi


def random_state(model: pin.Model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random (q, v, tau) in our convention: q uniform within ``configuration_bounds``,
    v in [-2, 2] rad/s (or m/s), tau in [-5, 5] N m (or N)."""
    lo, hi = configuration_bounds(model)
    return rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, model.nv), rng.uniform(-5.0, 5.0, model.nv)
