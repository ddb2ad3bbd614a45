"""What calling hddp from Python costs, in one run: ``python benches/python/overhead.py``.

- Per solve: the wall time of ``Problem.solve()`` in Python minus the solve time the library
  measures inside it (building the solver, converting the solution to numpy arrays), beside
  the same problem solved by the binary (``hddp solve``, its reported solve time).
- A task written in Python (``hddp.python_task``) against the same cost built in (a posture on
  three joints): the extra time per iteration, and per call of the Python callbacks.
Medians of ``--repeat`` solves.
"""

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import hddp

ROOT = Path(__file__).resolve().parents[2]


def binary() -> Path:
    return Path(os.environ.get("HDDP_BIN", Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "hddp"))


def python_solve(problem: hddp.Problem, repeat: int) -> tuple[float, float, int]:
    """Median wall ms and library-measured ms of a solve from Python, and its iterations."""
    walls, inner, iterations = [], [], 0
    for _ in range(repeat):
        t = time.perf_counter()
        s = problem.solve()
        walls.append((time.perf_counter() - t) * 1e3)
        inner.append(s.solve_time * 1e3)
        iterations = s.iterations
    return statistics.median(walls), statistics.median(inner), iterations


def binary_solve(path: Path, iterations: int, repeat: int) -> float:
    """Median solve time (ms) that ``hddp solve`` reports for the same file."""
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "s.json"
        for _ in range(repeat):
            subprocess.run([str(binary()), "solve", str(path), "--max-iterations", str(iterations), "--out", str(out)], check=True, capture_output=True)
            times.append(json.loads(out.read_text())["solve_time_s"] * 1e3)
    return statistics.median(times)


class Reach3:
    """r = q[:3] - target, counting its calls."""

    def __init__(self, target):
        self.target, self.calls = np.asarray(target, dtype=float), 0

    def residual(self, x, u):
        self.calls += 1
        return x[:3] - self.target

    def jacobian(self, x, u):
        self.calls += 1
        jx = np.zeros((3, x.size))
        jx[:, :3] = np.eye(3)
        return jx, None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    print(f"# hddp {hddp.__version__} from Python; medians of {args.repeat} solves")
    print("| problem | iterations | Python wall ms | library ms | overhead ms/solve | overhead us/iteration | binary ms |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for test, iterations in ((3, 30), (2, 20)):
        path = ROOT / "examples" / f"test{test}.toml"
        wall, inner, its = python_solve(hddp.load_problem(path, max_iterations=iterations), args.repeat)
        rust = binary_solve(path, iterations, args.repeat)
        print(f"| test{test}.toml | {its} | {wall:.2f} | {inner:.2f} | {wall - inner:.3f} | {(wall - inner) / its * 1e3:.1f} | {rust:.2f} |")

    target = [0.1, -0.2, 0.3]
    ref, weights = np.zeros(22), np.zeros(22)
    ref[:3], weights[:3] = target, 1.0
    settings = {"max_iterations": 10, "tol_abs": 0.0, "tol_rel": 0.0}
    builtin = hddp.problem("coman", [hddp.posture(ref, weights), hddp.effort(1e-3)], horizon=50, settings=settings)
    task = Reach3(target)
    custom = hddp.problem("coman", [hddp.python_task(task), hddp.effort(1e-3)], horizon=50, settings=settings)
    b_wall, _, b_its = python_solve(builtin, args.repeat)
    task.calls = 0
    c_wall, _, c_its = python_solve(custom, args.repeat)
    calls = task.calls / args.repeat
    print(f"\nPython task (final reach of 3 joints) vs the same cost built in, {c_its} iterations: "
          f"{c_wall:.2f} ms vs {b_wall:.2f} ms per solve; {calls:.0f} Python calls per solve, "
          f"{(c_wall - b_wall) / calls * 1e3:.1f} us per call")


if __name__ == "__main__":
    main()
