"""Pinocchio's analytic ``computeABADerivatives`` timed from Python on the generated robots'
models, at the state of ``benches/derivatives.rs``, beside that bench's criterion results:
``python -m hddp_codegen.bench_pinocchio [--criterion target/criterion]`` (see
``scripts/bench-derivatives``).

The Python figure includes the binding's cost (argument conversion, dispatch, returning the
matrices); timing a trivial binding call, ``pin.neutral(model)``, the same way and subtracting
it estimates the C++-side cost. Every figure is the median over repeats of many calls."""

from __future__ import annotations

import argparse
import json
import statistics
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

from .robots import ROOT


def bench_state(model: pin.Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``q_i = 0.3 sin(1.7 i)``, ``v_i = 0.5 cos(0.9 i)``, ``tau = g(q) + sin(2.3 i)``, as in the Rust bench."""
    i = np.arange(model.nv, dtype=float)
    q, v = 0.3 * np.sin(1.7 * i), 0.5 * np.cos(0.9 * i)
    tau = pin.computeGeneralizedGravity(model, model.createData(), q) + np.sin(2.3 * i)
    return q, v, tau


def per_call_ns(stmt: str, env: dict, number: int, repeat: int) -> float:
    """Median over ``repeat`` runs of the time per call of ``stmt`` (``number`` calls a run), ns."""
    runs = timeit.Timer(stmt, globals=env).repeat(repeat=repeat, number=number)
    return statistics.median(runs) / number * 1e9


def time_pinocchio(robot: str, number: int, repeat: int) -> dict[str, float]:
    """ns per call of ``computeABADerivatives``, of ``pin.neutral`` and their difference for ``generated/<robot>``."""
    generated = ROOT / "generated" / robot
    model = pin.buildModelFromUrdf(str(generated / "model.urdf"))
    joints = json.loads((generated / "manifest.json").read_text())["joints"]
    if list(model.names)[1:] != joints or model.nq != model.nv:
        raise SystemExit(f"error: Pinocchio reads generated/{robot}/model.urdf with other joints than its manifest")
    q, v, tau = bench_state(model)
    env = {"pin": pin, "model": model, "data": model.createData(), "q": q, "v": v, "tau": tau}
    aba = per_call_ns("pin.computeABADerivatives(model, data, q, v, tau)", env, number, repeat)
    trivial = per_call_ns("pin.neutral(model)", env, number, repeat)
    return {"python": aba, "trivial": trivial, "estimate": aba - trivial}


def criterion_ns(root: Path, group: str, bench: str) -> float | None:
    """Median time of a criterion benchmark, ns (None when it has not been run)."""
    path = root / group / bench / "new" / "estimates.json"
    return json.loads(path.read_text())["median"]["point_estimate"] if path.is_file() else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hddp_codegen.bench_pinocchio", description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", nargs="+", default=["coman", "panda"], help="generated robots (default: coman panda)")
    parser.add_argument("--criterion", type=Path, default=ROOT / "target" / "criterion", help="criterion output folder")
    parser.add_argument("--number", type=int, default=20000, help="calls per repeat")
    parser.add_argument("--repeat", type=int, default=15, help="repeats")
    args = parser.parse_args(argv)

    fmt = lambda ns: "n/a" if ns is None else f"{ns / 1e3:.2f}"  # noqa: E731
    print(f"us per call (medians); Pinocchio {pin.__version__} from Python, {args.number} calls x {args.repeat}")
    head = ("robot", "generated fx,fu", "portable build", "generated step", "native FD", "Pinocchio ABA der. (est. C++)", "raw Python", "trivial call", "generated/Pinocchio")
    print(f"{head[0]:<7} {head[1]:>15} {head[2]:>14} {head[3]:>14} {head[4]:>10} {head[5]:>29} {head[6]:>10} {head[7]:>12} {head[8]:>19}")
    for robot in args.robots:
        p = time_pinocchio(robot, args.number, args.repeat)
        gen, portable, step, fd = (
            criterion_ns(args.criterion, f"{robot}_derivatives", b)
            for b in ("generated_step_derivatives", "generated_step_derivatives_portable", "generated_step", "native_fd_derivatives")
        )
        ratio = "n/a" if gen is None else f"{gen / p['estimate']:.2f}"
        print(f"{robot:<7} {fmt(gen):>15} {fmt(portable):>14} {fmt(step):>14} {fmt(fd):>10} {fmt(p['estimate']):>29} {fmt(p['python']):>10} {fmt(p['trivial']):>12} {ratio:>19}")
    print("generated fx,fu: the discrete step's Jacobians (ABA derivatives, M^-1 and the Euler composition),")
    print("  as the solver calls them (the AVX2 build where the CPU has it); portable build: the same function's SSE2 build;")
    print("Pinocchio: ddq/dq, ddq/dv and M^-1 of the continuous dynamics only.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
