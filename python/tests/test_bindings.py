"""The Python bindings against the Rust binary: the same problem file gives the same numbers,
bit for bit; bad input is an HddpError naming the field, never a crash; a solve releases the
GIL and stops on Ctrl-C."""

from __future__ import annotations

import _thread
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import hddp

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def binary() -> Path:
    if "HDDP_BIN" in os.environ:
        return Path(os.environ["HDDP_BIN"])
    return Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "debug" / "hddp"


def binary_solution(problem: Path, tmp_path: Path, *flags: str) -> dict:
    out = tmp_path / "solution.json"
    subprocess.run([str(binary()), "solve", str(problem), "--out", str(out), *flags], check=True, capture_output=True)
    return json.loads(out.read_text())


@pytest.mark.parametrize("test,iterations", [(1, 6), (2, 6), (3, 30)])
def test_the_papers_tests_give_the_binarys_numbers_bit_for_bit(test, iterations, tmp_path):
    path = EXAMPLES / f"test{test}.toml"
    reference = binary_solution(path, tmp_path, "--max-iterations", str(iterations))
    s = hddp.load_problem(path, max_iterations=iterations).solve()
    assert s.iterations == reference["iterations"] and s.status == reference["status"]
    assert s.task_names == reference["task_names"]
    # serde_json writes the shortest representation that reads back to the same double.
    assert s.costs.tolist() == reference["costs"]
    assert s.controls.tolist() == reference["controls"]
    assert s.states.tolist() == reference["states"]
    assert s.gains.shape == (50, 11, 22)
    assert s.log_costs.shape == (s.iterations, len(s.task_names)) and s.log_accepted.dtype == bool


def test_a_problem_built_in_python_is_the_file_it_describes(tmp_path):
    coman = hddp.robot("coman")
    assert coman.nv == 11 and coman.nx == 22 and coman.joints[0] == "WaistLat" and "l_wrist" in coman.frames
    p = hddp.problem(coman, [hddp.reach("l_wrist", np.array([0.3, 0.1, 0.35])), hddp.effort(1e-3)], horizon=12, settings={"max_iterations": 4})
    text = p.to_toml()
    again = hddp.Problem.from_toml(text)
    assert again.to_toml() == text and p.horizon == 12 and p.solver == "hddp"
    file = tmp_path / "p.toml"
    file.write_text(text)
    assert p.solve().costs.tolist() == binary_solution(file, tmp_path)["costs"]


def test_a_robot_gives_its_urdf_limits_and_armature():
    coman = hddp.robot("coman")
    limits = coman.limits
    assert sorted(limits) == ["effort", "lower", "upper", "velocity"]
    assert all(a.shape == (coman.nv,) for a in limits.values())
    assert np.all(limits["effort"] == 50.0)  # models/coman.urdf: 50 N m on every joint
    assert np.all(limits["lower"] < limits["upper"])
    assert np.array_equal(coman.armature, np.zeros(coman.nv))


def test_gravity_compensation_holds_the_robot():
    coman = hddp.robot("coman")
    tau = coman.gravity_compensation(np.zeros(coman.nx))
    p = hddp.problem(coman, [hddp.effort(1.0, reference="gravity")], horizon=5, settings={"max_iterations": 1})
    s = p.solve(np.tile(tau, (5, 1)))
    assert np.allclose(s.states, 0.0, atol=1e-12)


def test_non_contiguous_and_integer_arrays_are_taken_as_numbers():
    coman = hddp.robot("coman")
    x = np.zeros(2 * coman.nx)[::2]  # a strided view
    assert not x.flags["C_CONTIGUOUS"]
    assert np.array_equal(coman.gravity_compensation(np.ascontiguousarray(x)), coman.gravity_compensation(np.zeros(coman.nx)))
    p = hddp.problem("coman", [hddp.reach("l_wrist", [0, 1, 0])], horizon=4, x0=np.zeros(22, dtype=np.int64), settings={"max_iterations": 2})
    u = np.zeros((4, 22))[:, ::2]
    assert p.solve(u).iterations == 2


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: hddp.robot("atlas"), "atlas"),
        (lambda: hddp.problem("coman", [hddp.reach("l_wrist", [0.3, 0.1, float("nan")])], horizon=5), "tasks[0].target[2]"),
        (lambda: hddp.problem("coman", [hddp.reach("nose", [0.3, 0.1, 0.2])], horizon=5), "tasks[0].frame"),
        (lambda: hddp.problem("coman", [hddp.reach("l_wrist", [0.3, 0.1])], horizon=5), "tasks[0].target"),
        (lambda: hddp.problem("coman", [hddp.effort(-1.0)], horizon=5), "tasks[0].weight"),
        (lambda: hddp.problem("coman", [hddp.effort()], horizon=0), "horizon"),
        (lambda: hddp.problem("coman", [hddp.effort()], horizon=5, x0=[0.0] * 3), "x0"),
        (lambda: hddp.problem("coman", [hddp.effort()], horizon=5, x0=np.zeros((2, 11))), "x0"),
        (lambda: hddp.problem("coman", [hddp.effort()], horizon=5, settings={"max_iteration": 3}), "max_iteration"),
        (lambda: hddp.problem("coman", [hddp.effort()], horizon=5, settings={"threads": 0}), "threads"),
        (lambda: hddp.problem("coman", [hddp.effort()], horizon=5, solver="sqp"), "solver"),
        (lambda: hddp.problem("coman", [], horizon=5), "tasks"),
        (lambda: hddp.problem("coman", [hddp.effort()], horizon=5).solve(np.zeros((4, 11))), "initial_controls"),
        (lambda: hddp.problem("coman", [hddp.effort()], horizon=5).solve(np.zeros((5, 11, 1))), "initial_controls"),
        (lambda: hddp.load_problem(EXAMPLES / "missing.toml"), "missing.toml"),
        (lambda: hddp.robot("coman").gravity_compensation(np.zeros(3)), "x"),
        (lambda: hddp.problem("coman", [hddp.python_task(LinearReach([0, 0, 0]), timing="sideways")], horizon=5), "tasks[0].timing"),
        (lambda: hddp.problem("coman", [hddp.python_task(LinearReach([0, 0, 0]), weight=0.0)], horizon=5), "tasks[0].weight"),
    ],
)
def test_bad_input_is_an_hddp_error_naming_what_was_wrong(make, field):
    with pytest.raises((hddp.HddpError, TypeError)) as info:
        make()
    assert field in str(info.value), str(info.value)


def test_a_solve_releases_the_gil_and_stops_on_ctrl_c():
    # A solve of 3000 iterations takes minutes. Another Python thread, started as the solve
    # begins, can only run while the solve has released the GIL; it sends Ctrl-C, which must
    # end the solve with KeyboardInterrupt. Without the GIL released the thread would run only
    # after the solve had returned, and no interrupt would reach it (no timing is measured).
    p = hddp.load_problem(EXAMPLES / "test2.toml", max_iterations=3000)
    started, ticks = threading.Event(), []

    def other():
        started.wait()
        while len(ticks) < 20:
            ticks.append(1)
            time.sleep(0.001)
        _thread.interrupt_main()

    # Ctrl-C must reach Python's handler: a process started in the background by a
    # non-interactive shell inherits SIGINT ignored, and then interrupt_main does nothing.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    worker = threading.Thread(target=other)
    worker.start()
    interrupted, during = False, None
    try:
        started.set()
        solution = p.solve()
        during = len(ticks)  # how far the other thread got while the solve ran
    except KeyboardInterrupt:
        interrupted = True
    finally:
        worker.join()
        signal.signal(signal.SIGINT, previous)
    # On a failure, say which part failed: the other thread never ran during the solve (the
    # GIL was held), or it sent Ctrl-C and the solve did not stop on it.
    assert interrupted, (f"the solve ended without KeyboardInterrupt after {solution.iterations} iterations "
                         f"({solution.status}); the other thread ticked {during} of 20 times while it ran")
    assert len(ticks) == 20


class LinearReach:
    """A final reach of the first joints in Python: r = q[:3] - target (its Jacobian is exact)."""

    def __init__(self, target):
        self.target = np.asarray(target, dtype=float)

    def residual(self, x, u):
        return x[:3] - self.target

    def jacobian(self, x, u):
        jx = np.zeros((3, x.size))
        jx[:, :3] = np.eye(3)
        return jx, None


def test_a_python_task_matches_the_same_task_built_in():
    # posture on q[:3] with unit weights is the same cost: sum_j (x_j - ref_j)^2 over j < 3.
    target = [0.1, -0.2, 0.3]
    ref, weights = np.zeros(22), np.zeros(22)
    ref[:3], weights[:3] = target, 1.0
    builtin = hddp.problem("coman", [hddp.posture(ref, weights), hddp.effort(1e-3)], horizon=10, settings={"max_iterations": 5})
    python = hddp.problem("coman", [hddp.python_task(LinearReach(target)), hddp.effort(1e-3)], horizon=10, settings={"max_iterations": 5})
    a, b = builtin.solve(), python.solve()
    assert b.task_names[0] == "LinearReach"
    assert np.allclose(a.costs, b.costs, rtol=1e-10, atol=1e-14), (a.costs, b.costs)
    assert np.allclose(a.controls, b.controls, rtol=1e-9, atol=1e-12)
    with pytest.raises(hddp.HddpError, match="Python"):
        python.to_toml()


class Broken:
    def residual(self, x, u):
        return np.zeros(2)

    def jacobian(self, x, u):
        return np.zeros((3, x.size)), None  # the wrong number of rows


def test_a_broken_python_task_is_an_error_naming_it():
    p = hddp.problem("coman", [hddp.python_task(Broken(), name="broken"), hddp.effort(1e-3)], horizon=5)
    with pytest.raises(hddp.HddpError, match="broken.*dr/dx has shape"):
        p.solve()
    with pytest.raises(hddp.HddpError, match="no method"):
        hddp.python_task(object())


def test_a_weighted_level_is_the_files_weighted_task(tmp_path):
    level = hddp.weighted([hddp.final_velocity(2.0), hddp.effort(1e-3)], name="rest and effort")
    p = hddp.problem("coman", [hddp.reach("l_wrist", [0.3, 0.1, 0.35]), level], horizon=10, settings={"max_iterations": 3})
    s = p.solve()
    assert s.task_names == ["reach l_wrist", "rest and effort"]
    file = tmp_path / "weighted.toml"
    file.write_text(p.to_toml())
    assert s.costs.tolist() == binary_solution(file, tmp_path)["costs"]
    with pytest.raises(hddp.HddpError, match=r"tasks\[1\].terms\[0\].weight"):
        hddp.problem("coman", [hddp.effort(), hddp.weighted([hddp.effort(-1.0)])], horizon=5)


def test_limits_are_the_files_torque_limits_and_joint_limits_task(tmp_path):
    tasks = [hddp.joint_limits(margin=0.01), hddp.reach("l_wrist", [0.0, 0.6, 0.2]), hddp.effort(1e-3)]
    p = hddp.problem("coman", tasks, horizon=20, torque_limits="urdf", settings={"max_iterations": 6})
    text = p.to_toml()
    assert 'torque_limits = [50.0, 50.0' in text and 'kind = "joint_limits"' in text  # resolved: the URDF's numbers
    s = p.solve()
    assert s.task_names[0] == "joint limits"
    assert np.abs(s.controls).max() <= 50.0
    file = tmp_path / "limits.toml"
    file.write_text(text)
    assert s.costs.tolist() == binary_solution(file, tmp_path)["costs"]
    with pytest.raises(hddp.HddpError, match=r"torque_limits"):
        hddp.problem("coman", [hddp.effort()], horizon=5, torque_limits=[1.0, 2.0])
    with pytest.raises(hddp.HddpError, match=r"torque_limits.*only \"hddp\""):
        hddp.problem("coman", [hddp.effort()], horizon=5, solver="ilqr", torque_limits="urdf")
