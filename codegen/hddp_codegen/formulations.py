"""Benchmark symbolic formulations of the discrete-step Jacobians in generated C.

For the 11-DoF CoMan upper body and the semi-implicit Euler step of
:meth:`SymbolicModel.step` (dt = 0.005), every candidate builds one CasADi
Function ``f(x, u) -> (x_next, fx, fu)`` with dense outputs, ``x = (q, v)``,
``fx = dx'/dx`` (2nv x 2nv) and ``fu = dx'/du`` (2nv x nv). Each is emitted as
C, compiled with ``gcc -O3 -fPIC`` (timed) and timed in a generated C harness;
the outputs of the compiled code are checked against each other and against
Pinocchio's ``computeABADerivatives``, which is timed too (from Python).

Run from ``codegen/``::

    .venv/bin/python -m hddp_codegen.formulations [--out DIR] [--rounds N]
"""

import argparse
import subprocess
import tempfile
import time
import timeit
from functools import partial
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from hddp_codegen.derivatives import step_derivatives
from hddp_codegen.derivatives import euler_jacobians
from hddp_codegen.symbolic import SymbolicModel

DT = 0.005
CFLAGS = ["-O3", "-fPIC"]


# --- Candidate formulations ------------------------------------------------


def ad_of_step(sym, x, u, dt):
    """(A) ``casadi.jacobian`` of the whole step, i.e. AD of ABA."""
    n = sym.nv
    x_next = sym.step(x[:n], x[n:], u, dt)
    return x_next, ca.jacobian(x_next, x), ca.jacobian(x_next, u)


def ad_rnea_partials(sym, q, v, a, jacobian_options=None):
    """(B) ``(dtau/dq, dtau/dv, M)``: RNEA partials by ``casadi.jacobian`` at ``a``, ``M`` by CRBA.

    (C) uses :meth:`SymbolicModel.rnea_derivatives` instead.
    """
    a_sym = ca.SX.sym("a", sym.nv)
    dtau = ca.jacobian(sym.rnea(q, v, a_sym), ca.vertcat(q, v), jacobian_options or {})
    dtau = ca.substitute(dtau, a_sym, a)
    return dtau[:, : sym.nv], dtau[:, sym.nv :], sym.crba(q)


def via_rnea_partials(rnea_partials):
    """Builder of the step Jacobians from ``rnea_partials(sym, q, v, a) -> (dtau/dq, dtau/dv, M)``."""

    def build(sym, x, u, dt):
        n = sym.nv
        return step_derivatives(sym, x[:n], x[n:], u, dt, rnea_partials)

    return build


def _production(sym, x, u, dt):
    """(C) what the generator emits: :func:`hddp_codegen.derivatives.step_derivatives`."""
    n = sym.nv
    return step_derivatives(sym, x[:n], x[n:], u, dt)


ad_rnea_reverse_partials = partial(ad_rnea_partials, jacobian_options={"allow_forward": False})

# name: (builder(sym, x, u, dt) -> (x_next, fx, fu), casadi.Function options)
CANDIDATES = {
    "A_ad_of_aba": (ad_of_step, {}),
    "B_ad_rnea": (via_rnea_partials(ad_rnea_partials), {}),
    "B_ad_rnea_reverse": (via_rnea_partials(ad_rnea_reverse_partials), {}),
    "B_ad_rnea_reverse_cse": (via_rnea_partials(ad_rnea_reverse_partials), {"cse": True}),
    "C_analytic_rnea": (_production, {}),
    "C_analytic_rnea_cse": (_production, {"cse": True}),
    "C_analytic_rnea_no_live": (_production, {"live_variables": False}),
}
RECOMMENDED = "C_analytic_rnea_cse"


def step_function(sym, dt, candidate=RECOMMENDED):
    """CasADi Function ``f(x, u) -> (x_next, fx, fu)``, dense outputs, of one candidate."""
    build, function_options = CANDIDATES[candidate]  # RECOMMENDED is derivatives.step_derivatives
    x, u = ca.SX.sym("x", 2 * sym.nv), ca.SX.sym("u", sym.nv)
    x_next, fx, fu = build(sym, x, u, dt)
    outputs = [x_next, ca.densify(fx), ca.densify(fu)]
    return ca.Function(candidate, [x, u], outputs, ["x", "u"], ["x_next", "fx", "fu"], function_options)


# --- Emitting, compiling and timing ----------------------------------------

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{name}.h"

static double now_ns(void) {{
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return 1e9 * t.tv_sec + t.tv_nsec;
}}

static int compare(const void* a, const void* b) {{
  double d = *(const double*)a - *(const double*)b;
  return (d > 0) - (d < 0);
}}

int main(void) {{
  casadi_int n_arg, n_res, n_iw, n_w;
  {name}_work(&n_arg, &n_res, &n_iw, &n_w);
  const casadi_real** arg = malloc(n_arg * sizeof(*arg));
  casadi_real** res = malloc(n_res * sizeof(*res));
  casadi_int* iw = malloc((n_iw + 1) * sizeof(*iw));
  casadi_real* w = malloc((n_w + 1) * sizeof(*w));
  static casadi_real x[{nx}], u[{nu}], out[{nout}];
  for (int i = 0; i < {nx}; ++i) if (scanf("%lf", &x[i]) != 1) return 1;
  for (int i = 0; i < {nu}; ++i) if (scanf("%lf", &u[i]) != 1) return 1;
  arg[0] = x;
  arg[1] = u;
  res[0] = out;
  res[1] = out + {nx};
  res[2] = out + {nx} + {nx} * {nx};
  {name}(arg, res, iw, w, 0);
  for (int i = 0; i < {nout}; ++i) printf("%.17g\n", out[i]);
  enum {{ REPEATS = {repeats}, CALLS = {calls} }};
  static double per_call[REPEATS];
  for (int r = 0; r < REPEATS; ++r) {{
    double t0 = now_ns();
    for (int c = 0; c < CALLS; ++c) {name}(arg, res, iw, w, 0);
    per_call[r] = (now_ns() - t0) / CALLS;
  }}
  qsort(per_call, REPEATS, sizeof(double), compare);
  printf("%.1f\n", per_call[REPEATS / 2]);
  return 0;
}}
"""


def emit_c(f, out_dir):
    """Write ``f`` as ``<name>.c`` and ``<name>.h`` in ``out_dir``; returns the C path."""
    cg = ca.CodeGenerator(f.name() + ".c", {"with_header": True})
    cg.add(f)
    cg.generate(str(out_dir) + "/")
    return out_dir / (f.name() + ".c")


def compile_c(c_file, nx, nu, repeats=31, calls=2000):
    """Compile ``c_file`` (timed) and link it with its harness; returns (compile s, executable)."""
    name, out_dir = c_file.stem, c_file.parent
    harness = out_dir / f"{name}_bench.c"
    nout = nx * (1 + nx + nu)
    harness.write_text(HARNESS.format(name=name, nx=nx, nu=nu, nout=nout, repeats=repeats, calls=calls))
    obj, exe = out_dir / f"{name}.o", out_dir / f"{name}_bench"
    start = time.perf_counter()
    subprocess.run(["gcc", *CFLAGS, "-c", str(c_file), "-o", str(obj)], check=True)
    compile_s = time.perf_counter() - start
    subprocess.run(["gcc", "-O2", f"-I{out_dir}", str(harness), str(obj), "-lm", "-o", str(exe)], check=True)
    return compile_s, exe


def run_harness(exe, x, u):
    """Outputs (flattened column-major) of the compiled function at (x, u), and its median ns/call."""
    stdin = " ".join(f"{z:.17g}" for z in np.concatenate([x, u]))
    stdout = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, check=True).stdout
    values = np.array(stdout.split(), dtype=float)
    return values[:-1], values[-1]


def pinocchio_reference(model, x, u, dt):
    """``(x_next, fx, fu)``, flattened like the harness output, from computeABADerivatives."""
    n = model.nv
    q, v = x[:n], x[n:]
    data = model.createData()
    da_dq, da_dv, Minv = (np.array(m) for m in pin.computeABADerivatives(model, data, q, v, u))
    Minv = np.triu(Minv) + np.triu(Minv, 1).T
    outputs = euler_jacobians(pin.aba(model, data, q, v, u), da_dq, da_dv, Minv, ca.DM(q), ca.DM(v), dt)
    return np.concatenate([np.asarray(m).ravel(order="F") for m in outputs])


def time_pinocchio(model, x, u, number=20000):
    """Median seconds per call, from Python, of computeABADerivatives and of the trivial pin.neutral."""
    n = model.nv
    data = model.createData()
    q, v = x[:n].copy(), x[n:].copy()

    def median(stmt):
        return np.median(timeit.repeat(stmt, number=number, repeat=7)) / number

    return median(lambda: pin.computeABADerivatives(model, data, q, v, u)), median(lambda: pin.neutral(model))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, help="directory for generated files (default: a new temp dir)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved timing rounds (the best is reported)")
    args = parser.parse_args()
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="hddp_formulations_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    print(f"generated files in {out_dir}")

    # The project's derived CoMan (the model generated/coman is made from): no reference needed.
    model = pin.buildModelFromUrdf(str(Path(__file__).resolve().parents[2] / "models" / "coman.urdf"))
    sym = SymbolicModel(model)
    n = sym.nv
    rng = np.random.default_rng(0)
    q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
    x = np.concatenate([q, rng.uniform(-2, 2, n)])
    u = rng.uniform(-5, 5, n)
    reference = pinocchio_reference(model, x, u, DT)

    built = {}
    for name in CANDIDATES:
        f = step_function(sym, DT, name)
        c_file = emit_c(f, out_dir)
        compile_s, exe = compile_c(c_file, 2 * n, n)
        built[name] = (f.n_instructions(), c_file.stat().st_size, compile_s, exe)

    # Interleaved rounds, so that background load hits every candidate alike.
    ns, outputs, pin_s = {name: [] for name in built}, {}, []
    for _ in range(args.rounds):
        for name, (*_, exe) in built.items():
            outputs[name], t = run_harness(exe, x, u)
            ns[name].append(t)
        pin_s.append(time_pinocchio(model, x, u))
    aba_derivatives_s, neutral_s = (min(t[i] for t in pin_s) for i in (0, 1))
    pin_ns = 1e9 * (aba_derivatives_s - neutral_s)

    columns = ("ns/call", "x pin", "C bytes", "compile s", "instr", "dev pin")
    print(f"{'candidate':24s} " + " ".join(f"{c:>9s}" for c in columns))
    for name, (instructions, size, compile_s, _) in built.items():
        best = min(ns[name])
        deviation = np.max(np.abs(outputs[name] - reference))
        row = (f"{best:9.0f}", f"{best / pin_ns:9.2f}", f"{size:9d}", f"{compile_s:9.1f}", f"{instructions:9d}")
        print(f"{name:24s} " + " ".join(row) + f" {deviation:9.1e}")
    spread = max(np.max(np.abs(outputs[a] - outputs[b])) for a in outputs for b in outputs)
    print(f"max deviation between candidates: {spread:.1e} (max |output| {np.max(np.abs(reference)):.1f})")
    print(
        f"pinocchio computeABADerivatives from Python: {1e9 * aba_derivatives_s:.0f} ns/call, "
        f"pin.neutral {1e9 * neutral_s:.0f} ns/call, so about {pin_ns:.0f} ns/call on the C++ side"
    )


if __name__ == "__main__":
    main()
