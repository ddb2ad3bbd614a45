"""Benchmark symbolic formulations of CoMan's discrete-step Jacobians in generated C.

For the 11-DoF CoMan upper body and the semi-implicit Euler step of
:meth:`SymbolicModel.step` (dt = 0.005), every candidate builds one CasADi
Function ``f(x, u) -> (x_next, fx, fu)`` with dense outputs, ``x = (q, v)``,
``fx = dx'/dx`` (2nv x 2nv) and ``fu = dx'/du`` (2nv x nv). Each is emitted as
C, compiled with ``gcc -O3 -fPIC`` (timed) and timed in a generated C harness;
the outputs of the compiled code are checked against each other and against
Pinocchio's ``computeABADerivatives``.

Run from ``codegen/``::

    .venv/bin/python -m hddp_codegen.formulations [--out DIR]
"""

import argparse
import subprocess
import tempfile
import time
import timeit
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from hddp_codegen.symbolic import SymbolicModel, symmetric_from_upper

COMAN_URDF = Path(__file__).resolve().parents[3] / "shared/models/coman/coman.urdf"
COMAN_UPPER_BODY = "WaistLat WaistSag WaistYaw LShSag LShLat LShYaw LElbj RShSag RShLat RShYaw RElbj".split()
DT = 0.005
CFLAGS = ["-O3", "-fPIC"]


def coman_upper_body(urdf=COMAN_URDF):
    """CoMan reduced to its 11 upper-body joints, the others locked at neutral."""
    full = pin.buildModelFromUrdf(str(urdf))
    locked = [full.getJointId(name) for name in full.names[1:] if name not in COMAN_UPPER_BODY]
    return pin.buildReducedModel(full, locked, pin.neutral(full))


# --- Linear algebra on the kinematic tree -----------------------------------


def ltdl(M, parents):
    """Featherstone's sparse ``M = L^T D L`` factorization (no fill-in on a tree).

    Returns ``H`` as a list of rows of scalars: ``H[k][k]`` is ``D``'s entry
    and ``H[k][i]``, for ``i`` an ancestor of ``k``, is ``L``'s.
    """
    n = len(parents)
    H = [[M[k, i] for i in range(n)] for k in range(n)]
    for k in reversed(range(n)):
        inv_d = 1 / H[k][k]
        i = parents[k]
        while i >= 0:
            a = H[k][i] * inv_d
            j = i
            while j >= 0:
                H[i][j] = H[i][j] - a * H[k][j]
                j = parents[j]
            H[k][i] = a
            i = parents[i]
    return H


def ltdl_solve(H, parents, B):
    """``M^-1 B`` column by column, from the factor ``H`` of :func:`ltdl`."""
    n = len(parents)
    inv_d = [1 / H[k][k] for k in range(n)]
    columns = []
    for c in range(B.shape[1]):
        b = [B[k, c] for k in range(n)]
        for k in reversed(range(n)):  # L^T y = b
            i = parents[k]
            while i >= 0:
                b[i] = b[i] - H[k][i] * b[k]
                i = parents[i]
        b = [b[k] * inv_d[k] for k in range(n)]  # D z = y
        for k in range(n):  # L x = z
            i = parents[k]
            while i >= 0:
                b[k] = b[k] - H[k][i] * b[i]
                i = parents[i]
        columns.append(ca.vertcat(*b))
    return ca.horzcat(*columns)


# --- Candidate formulations --------------------------------------------------


def euler_jacobians(a, da_dq, da_dv, Minv, q, v):
    """``(x_next, fx, fu)`` of the semi-implicit Euler step from the acceleration partials."""
    n = q.shape[0]
    eye = ca.DM.eye(n)
    v_next = v + DT * a
    dv_dx = ca.horzcat(DT * da_dq, eye + DT * da_dv)
    fx = ca.vertcat(ca.horzcat(eye, ca.DM(n, n)) + DT * dv_dx, dv_dx)
    fu = ca.vertcat(DT**2 * Minv, DT * Minv)
    return ca.vertcat(q + DT * v_next, v_next), fx, fu


def ad_of_step(sym, x, u):
    """(A) CasADi AD of the whole step, i.e. of ABA."""
    n = sym.nv
    x_next = sym.step(x[:n], x[n:], u, DT)
    return x_next, ca.jacobian(x_next, x), ca.jacobian(x_next, u)


def rnea_partials(sym, x, u):
    """(B) ``da/dq, da/dv = -M^-1 dtau/dq, dtau/dv`` with RNEA partials by AD at ``a = aba``.

    ``M = crba`` is factorized by :func:`ltdl`; ``M^-1`` is also ``da/du``.
    """
    n = sym.nv
    q, v = x[:n], x[n:]
    a = sym.aba(q, v, u)
    a_sym = ca.SX.sym("a", n)
    dtau_dx = ca.substitute(ca.jacobian(sym.rnea(q, v, a_sym), x), a_sym, a)
    parents = [j.parent for j in sym.joints]
    H = ltdl(sym.crba(q), parents)
    da = ltdl_solve(H, parents, ca.horzcat(-dtau_dx, ca.DM.eye(n)))
    return euler_jacobians(a, da[:, :n], da[:, n : 2 * n], symmetric_from_upper(da[:, 2 * n :]), q, v)


CANDIDATES = {
    "A_ad_of_aba": (ad_of_step, {}, {}),
    "B_rnea_partials_ltdl": (rnea_partials, {}, {}),
}


# --- Emitting, compiling and timing --------------------------------------------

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

static int cmp(const void* a, const void* b) {{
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
  arg[0] = x; arg[1] = u;
  res[0] = out; res[1] = out + {nx}; res[2] = out + {nx} + {nx} * {nx};
  {name}(arg, res, iw, w, 0);
  for (int i = 0; i < {nout}; ++i) printf("%.17g\n", out[i]);
  enum {{ REPEATS = {repeats}, CALLS = {calls} }};
  static double per_call[REPEATS];
  for (int r = 0; r < REPEATS; ++r) {{
    double t0 = now_ns();
    for (int c = 0; c < CALLS; ++c) {name}(arg, res, iw, w, 0);
    per_call[r] = (now_ns() - t0) / CALLS;
  }}
  qsort(per_call, REPEATS, sizeof(double), cmp);
  printf("%.1f\n", per_call[REPEATS / 2]);
  return 0;
}}
"""


def emit_c(f, out_dir, codegen_options):
    """Write ``f`` as ``<name>.c`` and ``<name>.h`` in ``out_dir``; returns the C path."""
    cg = ca.CodeGenerator(f.name() + ".c", {"with_header": True, **codegen_options})
    cg.add(f)
    cg.generate(str(out_dir) + "/")
    return out_dir / (f.name() + ".c")


def compile_and_time(c_file, x, u, repeats=31, calls=2000):
    """Compile ``c_file`` and its harness; returns (compile s, outputs at (x, u), median ns/call)."""
    name, out_dir = c_file.stem, c_file.parent
    nx, nu = x.size, u.size
    (out_dir / f"{name}_bench.c").write_text(
        HARNESS.format(name=name, nx=nx, nu=nu, nout=nx * (1 + nx + nu), repeats=repeats, calls=calls)
    )
    start = time.perf_counter()
    subprocess.run(["gcc", *CFLAGS, "-c", str(c_file), "-o", str(out_dir / f"{name}.o")], check=True)
    compile_s = time.perf_counter() - start
    exe = out_dir / f"{name}_bench"
    subprocess.run(
        ["gcc", "-O2", f"-I{out_dir}", str(out_dir / f"{name}_bench.c"), str(out_dir / f"{name}.o"), "-lm", "-o", str(exe)],
        check=True,
    )
    run = subprocess.run(
        [str(exe)], input=" ".join(f"{z:.17g}" for z in np.concatenate([x, u])), capture_output=True, text=True, check=True
    )
    values = np.array(run.stdout.split(), dtype=float)
    return compile_s, values[:-1], values[-1]


def pinocchio_reference(model, x, u):
    """(x_next, fx, fu) flattened column-major like CasADi, from computeABADerivatives."""
    n = model.nv
    q, v = x[:n], x[n:]
    data = model.createData()
    da_dq, da_dv, Minv = (np.array(m) for m in pin.computeABADerivatives(model, data, q, v, u))
    x_next, fx, fu = euler_jacobians(pin.aba(model, data, q, v, u), da_dq, da_dv, np.triu(Minv) + np.triu(Minv, 1).T, ca.DM(q), ca.DM(v))
    return np.concatenate([np.asarray(ca.DM(m)).ravel(order="F") for m in (x_next, fx, fu)])


def time_pinocchio(model, x, u, number=20000):
    """Median seconds per call, from Python, of computeABADerivatives and of pin.neutral."""
    n = model.nv
    data = model.createData()
    q, v = x[:n].copy(), x[n:].copy()

    def median(stmt):
        return np.median(timeit.repeat(stmt, number=number, repeat=7)) / number

    return median(lambda: pin.computeABADerivatives(model, data, q, v, u)), median(lambda: pin.neutral(model))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, help="directory for generated files (default: a new temp dir)")
    out_dir = parser.parse_args().out or Path(tempfile.mkdtemp(prefix="hddp_formulations_"))
    out_dir.mkdir(parents=True, exist_ok=True)

    model = coman_upper_body()
    sym = SymbolicModel(model)
    n = sym.nv
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(model.lowerPositionLimit, model.upperPositionLimit), rng.uniform(-2, 2, n)])
    u = rng.uniform(-5, 5, n)
    reference = pinocchio_reference(model, x, u)
    print(f"generated files in {out_dir}")
    print(f"{'candidate':28s} {'ns/call':>8s} {'C bytes':>9s} {'compile s':>9s} {'instr':>7s} {'dev vs pin':>10s}")

    x_sym, u_sym = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
    results = {}
    for name, (build, function_options, codegen_options) in CANDIDATES.items():
        x_next, fx, fu = build(sym, x_sym, u_sym)
        f = ca.Function(name, [x_sym, u_sym], [x_next, ca.densify(fx), ca.densify(fu)], function_options)
        c_file = emit_c(f, out_dir, codegen_options)
        compile_s, values, ns = compile_and_time(c_file, x, u)
        results[name] = values
        deviation = np.max(np.abs(values - reference))
        print(
            f"{name:28s} {ns:8.0f} {c_file.stat().st_size:9d} {compile_s:9.1f} {f.n_instructions():7d} {deviation:10.1e}"
        )

    names = list(results)
    spread = max(np.max(np.abs(results[a] - results[b])) for a in names for b in names)
    print(f"max deviation between candidates: {spread:.1e} (max |value| {np.max(np.abs(reference)):.1f})")
    t_aba_derivatives, t_neutral = time_pinocchio(model, x, u)
    print(
        f"pinocchio computeABADerivatives from Python: {1e9 * t_aba_derivatives:.0f} ns/call; "
        f"pin.neutral: {1e9 * t_neutral:.0f} ns/call; C++-side estimate {1e9 * (t_aba_derivatives - t_neutral):.0f} ns"
    )


if __name__ == "__main__":
    main()
