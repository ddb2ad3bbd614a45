"""hddp beside Crocoddyl on the same problems, in one run: ``scripts/bench-peers``.

The problem is the paper's Test 2 on CoMan as one weighted cost (Table II: reaches of the left
wrist, right wrist and torso weighted w^3, w^2, w as running and final costs, plus the effort
1e-3 |u|^2 at every step), N = 50 steps of dt = 5 ms from x0 = 0, gravity compensation as the
initial controls, built twice from the same model file (``generated/coman/model.urdf``):

- for ``hddp solve`` as a problem file (``solver = "ilqr"``: the weighted sum, iLQR);
- for Crocoddyl as a shooting problem of ``IntegratedActionModelEuler`` (whose step is the same
  semi-implicit Euler: v' = v + dt a, q' = q + dt v') around ``DifferentialActionModelFreeFwdDynamics``,
  with Crocoddyl's cost convention converted: a cost term there is ``c 1/2 |r|^2``, and a running
  term is multiplied by dt, so the project's running ``w |r|^2`` is ``c = 2 w / dt`` and its final
  ``w |r|^2`` is ``c = 2 w``.

``check_conversion`` proves the conversion before anything is timed: Crocoddyl's rollout of
hddp's controls gives hddp's states, and both report the same total cost for that trajectory.
Timings are per iteration (whole solve divided by iterations, one thread each), and per phase:
derivatives along the trajectory, backward pass, one rollout with costs. The solves are
interleaved (each round solves every problem once with every solver), and a ratio is the median
of the rounds' ratios, so that a shared machine's changing load reaches both sides alike.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

import crocoddyl

ROOT = Path(__file__).resolve().parents[2]
ROBOT = ROOT / "generated" / "coman"
HORIZON = 50
EFFORT_WEIGHT = 1e-3
#: The reaching frames of Test 2 in priority order (their targets come from examples/test2.toml).
TEST2_FRAMES = ["l_wrist", "r_wrist", "torso"]


@dataclass
class Timing:
    """ms per iteration of a solve, its iterations, and ms per phase (None where not measured)."""

    per_iteration: float
    iterations: int
    derivatives: float | None = None
    backward: float | None = None
    rollout: float | None = None


@functools.cache
def manifest() -> dict:
    return json.loads((ROBOT / "manifest.json").read_text())


@functools.cache
def test2_targets() -> tuple[tuple[str, tuple[float, ...]], ...]:
    """Test 2's frames and targets, read from examples/test2.toml (so that they cannot drift)."""
    import tomllib

    spec = tomllib.loads((ROOT / "examples" / "test2.toml").read_text())
    reaches = tuple((t["frame"], tuple(t["target"])) for t in spec["tasks"] if t["kind"] == "reach")
    if [f for f, _ in reaches] != TEST2_FRAMES:
        raise SystemExit(f"error: examples/test2.toml reaches {reaches}, expected the frames {TEST2_FRAMES}")
    return reaches


def weighted_reaches(w: float) -> list[tuple[str, tuple[float, ...], float]]:
    """Table II's weighting: (frame, target, w^(K - k)) for the K reaches of Test 2, k from 0."""
    reaches = test2_targets()
    return [(frame, target, w ** (len(reaches) - k)) for k, (frame, target) in enumerate(reaches)]


def weighted_problem_file(w: float, max_iterations: int, euler_structure: bool = False) -> str:
    """The weighted Test 2 at ``w`` as a problem file for ``hddp solve``; ``euler_structure``:
    with the solver's option of that name (the backward pass's products over the rows of v')."""
    lines = [
        'robot = "coman"',
        f"horizon = {HORIZON}",
        f"dt = {manifest()['dt']}",
        'initial_controls = "gravity"',
        'solver = "ilqr"',
        "[settings]",
        f"max_iterations = {max_iterations}",
        *(["euler_structure = true"] if euler_structure else []),
    ]
    for frame, target, weight in weighted_reaches(w):
        lines += ["[[tasks]]", 'kind = "reach"', f'frame = "{frame}"', f"target = {list(target)}", 'timing = "both"', f"weight = {weight!r}"]
    lines += ["[[tasks]]", 'kind = "effort"', f"weight = {EFFORT_WEIGHT!r}"]
    return "\n".join(lines) + "\n"


def crocoddyl_problem(w: float) -> tuple[crocoddyl.ShootingProblem, np.ndarray, list[np.ndarray]]:
    """The same weighted Test 2 as a Crocoddyl shooting problem, its x0 and initial controls."""
    model = pin.buildModelFromUrdf(str(ROBOT / "model.urdf"))
    if list(model.names)[1:] != manifest()["joints"]:
        raise SystemExit("error: Pinocchio reads generated/coman/model.urdf with other joints than its manifest")
    model.gravity.linear = np.array(manifest()["gravity"])
    dt = manifest()["dt"]
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFull(state)
    running, final = crocoddyl.CostModelSum(state, actuation.nu), crocoddyl.CostModelSum(state, actuation.nu)
    for frame, target, weight in weighted_reaches(w):
        residual = crocoddyl.ResidualModelFrameTranslation(state, model.getFrameId(frame), np.array(target), actuation.nu)
        running.addCost(f"reach {frame}", crocoddyl.CostModelResidual(state, residual), 2.0 * weight / dt)
        final.addCost(f"reach {frame}", crocoddyl.CostModelResidual(state, residual), 2.0 * weight)
    effort = crocoddyl.ResidualModelControl(state, actuation.nu)
    running.addCost("effort", crocoddyl.CostModelResidual(state, effort), 2.0 * EFFORT_WEIGHT / dt)
    step = crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, running), dt)
    end = crocoddyl.IntegratedActionModelEuler(crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, final), 0.0)
    x0 = np.zeros(state.nx)
    problem = crocoddyl.ShootingProblem(x0, [step] * HORIZON, end)
    gravity = pin.computeGeneralizedGravity(model, model.createData(), np.zeros(model.nq))
    return problem, x0, [gravity.copy() for _ in range(HORIZON)]


def hddp_binary() -> Path:
    """The binary to time: ``$HDDP_BIN``, or the release build."""
    if "HDDP_BIN" in os.environ:
        return Path(os.environ["HDDP_BIN"])
    return Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "hddp"


def hddp_solve(problem_file: str, extra: list[str] | None = None) -> dict:
    """Runs ``hddp solve`` on the text of a problem file; returns its JSON output."""
    with tempfile.TemporaryDirectory() as tmp:
        path, out = Path(tmp) / "problem.toml", Path(tmp) / "solution.json"
        path.write_text(problem_file)
        subprocess.run([str(hddp_binary()), "solve", str(path), "--out", str(out), *(extra or [])], check=True, capture_output=True)
        return json.loads(out.read_text())


def check_conversion(w: float, max_iterations: int = 5, rtol: float = 1e-9) -> dict:
    """Crocoddyl on hddp's trajectory: the same states, and the same total cost (relative ``rtol``)."""
    solution = hddp_solve(weighted_problem_file(w, max_iterations))
    problem, _, _ = crocoddyl_problem(w)
    us = [np.array(u) for u in solution["controls"]]
    xs = problem.rollout(us)
    states = np.array(solution["states"])
    state_gap = max(float(np.max(np.abs(np.array(x) - s))) for x, s in zip(xs, states))
    cost = problem.calc(xs, us)
    hddp_cost = float(solution["costs"][0])
    gap = abs(cost - hddp_cost) / abs(hddp_cost)
    if state_gap > 1e-9 or gap > rtol:
        raise AssertionError(f"w = {w}: Crocoddyl's rollout differs from hddp's states by {state_gap:.3e}, its cost {cost!r} from hddp's {hddp_cost!r} (relative {gap:.3e})")
    return {"w": w, "state_gap": state_gap, "cost": cost, "hddp_cost": hddp_cost, "relative_gap": gap}


def median_ms(f, repeat: int) -> float:
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        runs.append((time.perf_counter() - t) * 1e3)
    return statistics.median(runs)


class CrocoddylRun:
    """Crocoddyl's DDP or FDDP on the weighted Test 2: solves of at most ``iterations``."""

    def __init__(self, w: float, kind: str, iterations: int):
        self.problem, _, self.us0 = crocoddyl_problem(w)
        self.make = {"ddp": crocoddyl.SolverDDP, "fddp": crocoddyl.SolverFDDP}[kind]
        self.iterations = iterations
        self.per: list[float] = []
        self.done = 0
        self.once()  # warm up
        self.per.clear()

    def once(self) -> float:
        """One solve; its ms per iteration (also kept)."""
        solver = self.make(self.problem)
        t = time.perf_counter()
        solver.solve(self.problem.rollout(self.us0), self.us0, self.iterations, False)
        ms = (time.perf_counter() - t) * 1e3 / max(solver.iter, 1)
        self.done = solver.iter
        self.per.append(ms)
        return ms

    def timing(self, repeat: int) -> Timing:
        """The median solve and the phases, each timed alone at the initial trajectory."""
        solver = self.make(self.problem)
        solver.setCandidate(self.problem.rollout(self.us0), self.us0, True)
        solver.calcDiff()
        derivatives = median_ms(solver.calcDiff, repeat * 10)
        backward = median_ms(solver.backwardPass, repeat * 10)
        rollout = median_ms(lambda: solver.tryStep(0.0), repeat * 10)  # a replay of the nominal: a full rollout
        return Timing(statistics.median(self.per), self.done, derivatives, backward, rollout)


class HddpRun:
    """``hddp solve`` on a problem file: ms per iteration from its reported solve time, phases
    from its log."""

    def __init__(self, problem_file: str):
        self.problem_file = problem_file
        self.per: list[float] = []
        self.phases: dict[str, list[float]] = {"linearize_s": [], "backward_s": []}
        self.iterations = 0

    def once(self) -> float:
        s = hddp_solve(self.problem_file)
        self.iterations = s["iterations"]
        ms = s["solve_time_s"] * 1e3 / self.iterations
        self.per.append(ms)
        for e in s["log"]:
            for key, values in self.phases.items():
                values.append(e["phases"][key] * 1e3)
        return ms

    def timing(self) -> Timing:
        med = {k: statistics.median(v) for k, v in self.phases.items()}
        return Timing(statistics.median(self.per), self.iterations, med["linearize_s"], med["backward_s"])


def fmt(v: float | None) -> str:
    return "" if v is None else f"{v:.3f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/bench-peers", description=__doc__.split("\n\n")[0])
    parser.add_argument("--weights", nargs="+", type=float, default=[10.0, 100.0, 1000.0], help="w of Table II (default 10 100 1000)")
    parser.add_argument("--iterations", type=int, default=50, help="iteration limit of every solve (default 50)")
    parser.add_argument("--repeat", type=int, default=9, help="interleaved rounds, medians reported (default 9)")
    args = parser.parse_args(argv)
    if not hddp_binary().is_file():
        raise SystemExit(f"error: {hddp_binary()} is missing; run `cargo build --release` (or set HDDP_BIN)")
    print(f"# Crocoddyl {crocoddyl.__version__} (pin {pin.__version__}) beside hddp, one thread each; "
          f"{os.uname().machine}, {os.cpu_count()} cores; medians of {args.repeat} interleaved rounds of solves of at most {args.iterations} iterations")
    runs = []
    for w in args.weights:
        check = check_conversion(w)
        print(f"conversion at w = {w:g}: states agree to {check['state_gap']:.1e}, costs to {check['relative_gap']:.1e} (relative)")
        runs.append(
            (
                w,
                HddpRun(weighted_problem_file(w, args.iterations)),
                HddpRun(weighted_problem_file(w, args.iterations, euler_structure=True)),
                CrocoddylRun(w, "ddp", args.iterations),
                CrocoddylRun(w, "fddp", args.iterations),
            )
        )
    strict_file = (ROOT / "examples" / "test2.toml").read_text().replace("# [settings]", f"[settings]\nmax_iterations = {args.iterations}", 1)
    strict = HddpRun(strict_file)
    # Interleaved: every round solves each problem once with each solver, so that a change of
    # load on the machine reaches all of them; a ratio is the median of the rounds' ratios.
    ratios: dict[float, list[float]] = {w: [] for w, *_ in runs}
    euler_ratios: dict[float, list[float]] = {w: [] for w, *_ in runs}
    strict_ratios = []
    for _ in range(args.repeat):
        ddp_round = []
        for w, ilqr, euler, ddp, fddp in runs:
            a = ilqr.once()
            b = ddp.once()
            e = euler.once()
            fddp.once()
            ratios[w].append(a / b)
            euler_ratios[w].append(e / b)
            ddp_round.append(b)
        strict_ratios.append(strict.once() / statistics.median(ddp_round))
    print()
    print("| w | solver | ms/iteration | iterations | derivatives ms | backward ms | rollout ms | vs Crocoddyl DDP |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for w, ilqr, euler, ddp, fddp in runs:
        paired = {"hddp weighted iLQR": statistics.median(ratios[w]), "hddp weighted iLQR, euler_structure": statistics.median(euler_ratios[w])}
        for name, t in (
            ("hddp weighted iLQR", ilqr.timing()),
            ("hddp weighted iLQR, euler_structure", euler.timing()),
            ("Crocoddyl DDP", ddp.timing(args.repeat)),
            ("Crocoddyl FDDP", fddp.timing(args.repeat)),
        ):
            ratio = paired.get(name, t.per_iteration / statistics.median(ddp.per))
            print(f"| {w:g} | {name} | {t.per_iteration:.3f} | {t.iterations} | {fmt(t.derivatives)} | {fmt(t.backward)} | {fmt(t.rollout)} | {ratio:.2f}x |")
    st = strict.timing()
    print(f"| - | hddp HDDP, strict K = 4 (examples/test2.toml) | {st.per_iteration:.3f} | {st.iterations} | {fmt(st.derivatives)} | {fmt(st.backward)} | | {statistics.median(strict_ratios):.2f}x (median DDP) |")
    per_w = [statistics.median(r) for r in ratios.values()]
    per_w_euler = [statistics.median(r) for r in euler_ratios.values()]
    print(
        f"\nweighted iLQR / Crocoddyl DDP per iteration (median over {args.repeat} interleaved rounds, per w): median {statistics.median(per_w):.2f}x; "
        f"with euler_structure {statistics.median(per_w_euler):.2f}x"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
