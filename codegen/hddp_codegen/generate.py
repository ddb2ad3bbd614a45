"""Generates the C of one robot: discrete dynamics, their Jacobians, gravity torques and the
position kinematics of its task frames, with a header and a manifest, into
``generated/<name>/``.

Functions (symbols prefixed by the robot name, so that several robots link into one binary;
all arguments dense, matrices column-major):

- ``<name>_step(x, u) -> x_next``: semi-implicit Euler, ``x = (q, v)``, ``u = tau``;
- ``<name>_step_derivatives(x, u) -> (x_next, fx, fu)``;
- ``<name>_rnea_hessian(q, v, a, y) -> (h, h_aq)``: the second derivatives of ``y . RNEA(q, v, a)``
  over ``(q, v)`` and over ``(a, q)``, from which the Rust side assembles the curvature of the
  step along a costate (:func:`~hddp_codegen.derivatives.rnea_hessian`);
- ``<name>_gravity(q) -> g``;
- ``<name>_<frame>_position(q) -> h`` (world position of the frame origin);
- ``<name>_<frame>_jacobian(q) -> (h, J)`` with ``J = dh/dq`` (3 x nv, world-aligned), from
  which the Rust tasks form their costs and Gauss-Newton derivatives.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from . import CODEGEN_VERSION
from .derivatives import FORMULATION, rnea_hessian, step_derivatives
from .io import replace_dir_atomic
from .robots import ROOT, RobotError, load_reduced, resolve_urdf, sha256_file
from .symbolic import SymbolicModel, UnknownFrameError
from .urdf_writer import write_urdf


@dataclass(frozen=True)
class RobotSpec:
    """What to generate: a URDF, the joints to keep or lock, task frames, time step, armature."""

    name: str
    urdf: str  # a path (relative to the repository root for the catalog) or example-robot-data:...
    frames: tuple[str, ...]
    dt: float
    keep: tuple[str, ...] | None = None
    lock: dict[str, float] = field(default_factory=dict)
    #: Reflected rotor inertia (kg m^2, or kg for a prismatic joint) added to the mass matrix's
    #: diagonal, as Pinocchio's ``model.armature``: none (empty), one value for every joint, or
    #: one per joint in the model's joint order.
    armature: tuple[float, ...] = ()

    def command(self) -> str:
        """The command line that regenerates this robot."""
        if self.name in GENERATED and GENERATED[self.name] == self:
            return f"scripts/codegen generate {self.name}"
        parts = ["scripts/codegen generate", f"--urdf {self.urdf}", f"--name {self.name}", f"--dt {self.dt!r}"]
        parts.append("--frames " + " ".join(self.frames))
        if self.keep:
            parts.append("--keep " + " ".join(self.keep))
        if self.lock:
            parts.append("--lock " + " ".join(f"{k}={v!r}" for k, v in self.lock.items()))
        if self.armature:
            parts.append("--armature " + " ".join(repr(a) for a in self.armature))
        return " ".join(parts)


#: The robots committed under generated/: the paper's CoMan tasks, and the Panda arm.
GENERATED = {
    "coman": RobotSpec("coman", "models/coman.urdf", ("l_wrist", "r_wrist", "torso"), 0.005),
    "panda": RobotSpec(
        "panda",
        "models/panda.urdf",
        ("panda_hand_tcp", "panda_link4"),
        0.005,
        lock={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
    ),
}

_IDENT = re.compile(r"[^A-Za-z0-9_]")


def c_identifier(name: str) -> str:
    """``name`` with every character outside [A-Za-z0-9_] replaced by ``_``."""
    ident = _IDENT.sub("_", name)
    return ident if not ident[:1].isdigit() else "_" + ident


def _options() -> dict:
    # Common subexpression elimination shrinks the C and the work per call.
    return {"cse": True}


def build_functions(sym: SymbolicModel, spec: RobotSpec) -> dict[str, list[ca.Function]]:
    """The CasADi Functions of each C file, by file name."""
    n = sym.nv
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
    q, v = x[:n], x[n:]
    p = spec.name
    x_next = sym.step(q, v, u, spec.dt)
    xn, fx, fu = step_derivatives(sym, q, v, u, spec.dt)
    dynamics = [
        ca.Function(f"{p}_step", [x, u], [x_next], ["x", "u"], ["x_next"], _options()),
        ca.Function(f"{p}_gravity", [q], [sym.gravity(q)], ["q"], ["g"], _options()),
    ]
    derivs = [ca.Function(f"{p}_step_derivatives", [x, u], [xn, ca.densify(fx), ca.densify(fu)], ["x", "u"], ["x_next", "fx", "fu"], _options())]
    qs, vs, a, y = (ca.SX.sym(s, n) for s in ("q", "v", "a", "y"))
    h, h_aq = rnea_hessian(sym, qs, vs, a, y)
    curvature = [ca.Function(f"{p}_rnea_hessian", [qs, vs, a, y], [ca.densify(h), ca.densify(h_aq)], ["q", "v", "a", "y"], ["h", "h_aq"], _options())]
    tasks = []
    seen: dict[str, str] = {}
    for frame in spec.frames:
        ident = c_identifier(frame)
        if ident in seen:
            raise RobotError(f"frames '{seen[ident]}' and '{frame}' map to the same C name '{ident}'")
        seen[ident] = frame
        try:
            h = sym.frame_position(q, frame)
            jac = sym.frame_jacobian(q, frame)[:3, :]
        except UnknownFrameError as e:
            raise RobotError(str(e)) from None
        tasks.append(ca.Function(f"{p}_{ident}_position", [q], [h], ["q"], ["h"], _options()))
        tasks.append(ca.Function(f"{p}_{ident}_jacobian", [q], [h, ca.densify(jac)], ["q"], ["h", "J"], _options()))
    return {f"{p}_dynamics.c": dynamics, f"{p}_derivatives.c": derivs, f"{p}_curvature.c": curvature, f"{p}_tasks.c": tasks}


def _c_source(functions: list[ca.Function], prefix: str, banner: str) -> str:
    cg = ca.CodeGenerator("tmp.c", {"with_header": False, "prefix": prefix, "casadi_int": "long long int"})
    for f in functions:
        cg.add(f)
    return banner + cg.dump()


def _header(name: str, functions: list[ca.Function], banner: str) -> str:
    guard = f"HDDP_GENERATED_{name.upper()}_H"
    lines = [banner.rstrip("\n"), f"#ifndef {guard}", f"#define {guard}", "", "#ifndef casadi_real", "#define casadi_real double", "#endif",
             "#ifndef casadi_int", "#define casadi_int long long int", "#endif", "", "#ifdef __cplusplus", 'extern "C" {', "#endif", ""]
    for f in functions:
        s = f.name()
        lines += [
            f"/* {f} */",
            f"int {s}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);",
            f"int {s}_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);",
            f"const casadi_int* {s}_sparsity_in(casadi_int i);",
            f"const casadi_int* {s}_sparsity_out(casadi_int i);",
            "",
        ]
    lines += ["#ifdef __cplusplus", "}", "#endif", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def _shapes(f: ca.Function, io: str) -> list[dict]:
    n = f.n_in() if io == "in" else f.n_out()
    out = []
    for i in range(n):
        sp = f.sparsity_in(i) if io == "in" else f.sparsity_out(i)
        if not sp.is_dense():
            raise AssertionError(f"{f.name()} {io}put {i} is not dense")
        name = f.name_in(i) if io == "in" else f.name_out(i)
        out.append({"name": name, "rows": sp.size1(), "cols": sp.size2()})
    return out


def armature_values(spec: RobotSpec, nv: int) -> np.ndarray:
    """The armature of every joint: ``spec.armature`` checked and broadcast (zeros if none)."""
    values = np.array(spec.armature, dtype=float)
    if values.size not in (0, 1, nv):
        raise RobotError(f"--armature has {values.size} values; give one for every joint or {nv} (one per joint, in the model's order)")
    if not np.all(np.isfinite(values) & (values >= 0)):
        raise RobotError(f"--armature {' '.join(map(repr, spec.armature))}: an armature must be finite and >= 0 (kg m^2)")
    return np.zeros(nv) if values.size == 0 else np.broadcast_to(values, (nv,)).copy()


def joint_limits(model: pin.Model) -> list[dict]:
    """Every joint's URDF limits as the model holds them, for the manifest: effort (N m or N),
    velocity (rad/s or m/s), position (rad or m; none for a continuous joint); ``None`` where the
    URDF gives none (Pinocchio's infinite or largest-float defaults)."""
    def finite(v: float) -> float | None:
        return float(v) if math.isfinite(v) and abs(v) < 1e300 else None

    out = []
    for name, joint in zip(list(model.names)[1:], list(model.joints)[1:]):
        iq, iv = joint.idx_q, joint.idx_v
        one = joint.nq == 1
        out.append({
            "joint": name,
            "effort": finite(model.effortLimit[iv]),
            "velocity": finite(model.velocityLimit[iv]),
            "lower": finite(model.lowerPositionLimit[iq]) if one else None,
            "upper": finite(model.upperPositionLimit[iq]) if one else None,
        })
    return out


def generate_files(spec: RobotSpec, root: Path = ROOT) -> dict[str, str]:
    """Every file of ``generated/<name>/``, by file name."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", spec.name):
        raise RobotError(f"robot name '{spec.name}' must be a C identifier (letters, digits, _)")
    if not (spec.dt > 0 and np.isfinite(spec.dt)):
        raise RobotError(f"dt = {spec.dt}: the time step must be finite and > 0 (seconds)")
    if not spec.frames:
        raise RobotError("give at least one task frame (--frames)")
    urdf = resolve_urdf(spec.urdf if Path(spec.urdf).is_absolute() or spec.urdf.startswith("example-robot-data:") else str(root / spec.urdf))
    model = load_reduced(urdf, list(spec.keep) if spec.keep else None, spec.lock)
    model.armature = armature_values(spec, model.nv)
    sym = SymbolicModel(model)
    files_by_source = build_functions(sym, spec)
    command = spec.command()
    banner = (
        f"/* {spec.name}: generated by hddp codegen (format {CODEGEN_VERSION}) with CasADi {ca.__version__}; do not edit.\n"
        f" * Command: {command}\n"
        f" * Input: {spec.urdf} (sha256 {sha256_file(urdf)}). See manifest.json. */\n"
    )
    files: dict[str, str] = {}
    for fname, functions in files_by_source.items():
        files[fname] = _c_source(functions, f"{fname[:-2]}_", banner)
    every = [f for fs in files_by_source.values() for f in fs]
    files[f"{spec.name}.h"] = _header(spec.name, every, banner)
    files["model.urdf"] = write_urdf(
        model,
        spec.name,
        [f"{spec.name}: the lumped model of generated/{spec.name}, made by hddp codegen (format {CODEGEN_VERSION}); do not edit.",
         f"Command: {command}", f"Input: {spec.urdf} (sha256 {sha256_file(urdf)}), read with Pinocchio {pin.__version__}."],
    )
    functions = []
    for fname, fs in files_by_source.items():
        for f in fs:
            functions.append({"symbol": f.name(), "file": fname, "inputs": _shapes(f, "in"), "outputs": _shapes(f, "out")})
    p = spec.name
    manifest = {
        "format": CODEGEN_VERSION,
        "name": spec.name,
        "made_by": command,
        "input": {"urdf": spec.urdf, "sha256": sha256_file(urdf), "keep": list(spec.keep) if spec.keep else None, "lock": spec.lock},
        "nq": sym.nv, "nv": sym.nv, "nx": 2 * sym.nv, "nu": sym.nv,
        "dt": spec.dt,
        "gravity": [float(g) for g in model.gravity.linear],
        **({"armature": [float(a) for a in model.armature]} if np.any(model.armature) else {}),
        "joints": list(model.names)[1:],
        "limits": joint_limits(model),
        "frames": [{"name": f, "position": f"{p}_{c_identifier(f)}_position", "jacobian": f"{p}_{c_identifier(f)}_jacobian"} for f in spec.frames],
        "conventions": {
            "state": "x = (q, v); u = tau; matrices dense, column-major",
            "step": "semi-implicit Euler: v' = v + dt * aba(q, v, u), q' = q + dt * v'",
            "frame_jacobian": "J = dh/dq of the frame origin, 3 x nv, world-aligned",
            "rnea_hessian": "h = d2 (y . rnea(q, v, a)) / d(q, v)2, 2 nv x 2 nv; h_aq = d2 / da dq, rows a",
        },
        "formulation": FORMULATION,
        "functions": functions,
        "files": [{"path": name, "sha256": hashlib.sha256(text.encode()).hexdigest()} for name, text in sorted(files.items())],
        "versions": {"hddp_codegen": CODEGEN_VERSION, "casadi": ca.__version__, "pinocchio": pin.__version__, "numpy": np.__version__},
    }
    files["manifest.json"] = json.dumps(manifest, indent=1) + "\n"
    return files


def generate(spec: RobotSpec, out_dir: Path) -> Path:
    """Writes ``out_dir/<name>/`` atomically and returns it."""
    files = generate_files(spec)
    target = out_dir / spec.name
    replace_dir_atomic(target, files)
    return target
