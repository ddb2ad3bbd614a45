"""The IPOPT reference solutions: the committed ones are consistent (Pinocchio re-simulates their
controls to their states, their costs follow from their controls, they respect the hierarchy,
their problem files still resolve to the problems they solved), a small problem solves and reproduces itself, the command
reproduces a committed reference, and bad problem files are one-line errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hddp_codegen import reference as ref
from hddp_codegen.__main__ import main
from hddp_codegen.robots import ROOT

# The nominal tests and their variants, and Table I's first trials and two rows of Table II
# (`tables/`, problems written by `hddp reproduce --problems`).
TABLES = ROOT / "tests" / "reference" / "tables"
# The cascades started from HDDP's solutions of Tests 1 and 2, of Test 1's trials 1 and 8 and of Test 3's
# trials 6, 7 and 9 (`from_hddp/`, the starts in `starts/`).
FROM_HDDP = ROOT / "tests" / "reference" / "from_hddp"
COMMITTED = (sorted((ROOT / "tests" / "reference").glob("*.json")) + sorted(TABLES.glob("*.json"))
             + sorted(FROM_HDDP.glob("*.json")))
EXPECTED = {"test1", "test2", "test3", "test1_at_rest", "test2_at_rest", "test3_at_rest", "test3_bounded",
            "test1_limits", "test2_limits", "test3_limits", "test1_velocity", "test2_velocity", "test3_velocity"}

SMALL = """
robot = "coman"
horizon = 10
[[tasks]]
kind = "reach"
frame = "l_wrist"
target = [0.25, 0.20, 0.10]
[[tasks]]
kind = "effort"
weight = 1e-3
reference = "gravity"
"""


def _load(path):
    return json.loads(path.read_text())


def test_every_reference_is_committed():
    assert {p.stem for p in COMMITTED} >= EXPECTED
    trials = sorted(p.stem for p in TABLES.glob("*.toml"))
    assert len(trials) >= 32, "Table I's first 10 trials of each test, Table II at w = 10 and 100"
    assert sorted(p.stem for p in TABLES.glob("*.json")) == trials, "a problem of Tables I-II without its reference"


@pytest.mark.parametrize("path", COMMITTED, ids=lambda p: p.stem)
def test_committed_reference_is_consistent(path):
    data = _load(path)
    assert data["format"] == ref.REFERENCE_FORMAT
    assert ref.check(data) == []  # re-simulation to 1e-10, costs from controls, hierarchy
    assert data["resimulation_error"] <= ref.TOL_RESIMULATION * max(1.0, np.abs(data["states"]).max())
    problem = ROOT / data["problem"]["path"]
    assert ref.problem_record(ref.load_problem(problem)) == data["problem"], f"{problem} changed since its reference was made"
    states, controls = np.array(data["states"]), np.array(data["controls"])
    n, nv = data["problem"]["horizon"], len(data["problem"]["x0"]) // 2
    assert states.shape == (n + 1, 2 * nv) and controls.shape == (n, nv)
    assert data["max_abs_tau"] == float(np.abs(controls).max())
    assert len(data["costs"]) == len(data["task_names"]) == len(data["problem"]["tasks"])


@pytest.mark.parametrize("path", [p for p in COMMITTED if _load(p)["solver"] != "ilqr"], ids=lambda p: p.stem)
def test_committed_reference_respects_the_hierarchy(path):
    data = _load(path)
    assert [s["objective"] for s in data["stages"]] == data["task_names"]
    for j, stage in enumerate(data["stages"][:-1]):
        bound = stage["optimum"] + data["tol_abs"]
        margin = ref.TOL_HIERARCHY * max(1.0, bound)
        assert data["costs"][j] <= bound + margin, f"{data['task_names'][j]} above its stage's optimum + tol_abs"
        for later in data["stages"][j + 1:]:  # at every later stage's solution too
            assert later["costs"][j] <= bound + margin
    assert data["costs"][-1] == pytest.approx(data["stages"][-1]["optimum"], rel=1e-9, abs=1e-15)


def test_check_catches_a_tampered_reference():
    data = _load(ROOT / "tests" / "reference" / "test3.json")
    data["controls"][10][3] += 1e-6
    faults = ref.check(data)
    assert any("re-simulation" in f for f in faults) and any("recorded cost" in f for f in faults)
    data = _load(ROOT / "tests" / "reference" / "test3.json")
    data["stages"][0]["optimum"] -= 2 * data["tol_abs"]
    data["hierarchy"][0]["bound"] -= 2 * data["tol_abs"]
    assert any("exceeds its stage's optimum" in f for f in ref.check(data))


def test_render_round_trips_exactly():
    data = _load(ROOT / "tests" / "reference" / "test3.json")
    assert json.loads(ref.render(data)) == data
    assert ref.render(data) == (ROOT / "tests" / "reference" / "test3.json").read_text()


def test_small_problem_solves_and_reproduces_itself(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    problem = ref.load_problem(path)
    first = ref.solve(problem, log=lambda m: None, rho_starts=(1e4,))
    assert ref.check(first) == []
    assert first["resimulation_error"] <= 1e-12
    reach, effort = first["costs"]
    assert first["stages"][0]["optimum"] < 1e-16  # reachable alone
    assert reach <= first["stages"][0]["optimum"] + 1e-8 + ref.TOL_HIERARCHY
    assert reach > 0.5e-8  # the effort uses the slack
    assert effort > 0 and np.all(np.isfinite(first["controls"]))
    assert math.dist(first["final_frame_positions"]["l_wrist"], problem.tasks[0].target) <= 1.0001e-4
    second = ref.solve(ref.load_problem(path), log=lambda m: None, rho_starts=(1e4,))
    assert second["costs"] == first["costs"] and second["controls"] == first["controls"]


def test_torque_limits_bound_every_control_of_the_solution(tmp_path):
    # The small reach's optimum has torques of about 9 N m; 4 N m binds.
    path = tmp_path / "small.toml"
    path.write_text("torque_limits = " + str([4.0] * 11) + "\n" + SMALL)
    problem = ref.load_problem(path)
    assert np.all(problem.torque_limits == 4.0)
    result = ref.solve(problem, log=lambda m: None, rho_starts=(1e4,))
    assert ref.check(result) == []
    tau = np.abs(np.asarray(result["controls"]))
    assert tau.max() <= 4.0 * (1 + 1e-9)
    assert np.sum(tau >= 4.0 * (1 - 1e-6)) > 0, "no bound is active"
    assert result["problem"]["torque_limits"] == [4.0] * 11


def test_joint_limits_are_the_urdfs_and_their_hinge_is_the_rust_tasks():
    # The bounds, read by Pinocchio, against the URDF's own <limit> tags; the cost, in numpy and
    # in CasADi, against the hinge written out, on a state past some bounds.
    import xml.etree.ElementTree as ET

    urdf = ref._robot_dir("coman") / "model.urdf"
    lower, upper = ref.joint_limit_bounds(urdf, velocity=True, margin=0.1)
    joints = [j for j in ET.parse(urdf).getroot().iter("joint") if j.get("type") in ("revolute", "prismatic")]
    nv = len(joints)
    assert lower.shape == (2 * nv,)
    for i, j in enumerate(joints):
        limit = j.find("limit")
        lo, up, vel = (float(limit.get(k)) for k in ("lower", "upper", "velocity"))
        m = min(0.1, 0.5 * (up - lo))
        assert (lower[i], upper[i]) == pytest.approx((lo + m, up - m), abs=1e-15), j.get("name")
        assert (lower[nv + i], upper[nv + i]) == pytest.approx((-(vel - 0.1), vel - 0.1), abs=1e-15)
    no_velocity = ref.joint_limit_bounds(urdf, velocity=False, margin=0.0)
    assert np.all(np.isinf(no_velocity[0][nv:])) and np.all(np.isfinite(no_velocity[0][:nv]))
    rng = np.random.default_rng(3)
    x = rng.uniform(-5.0, 5.0, 2 * nv)
    hinge = np.maximum(0.0, x - upper) + np.minimum(0.0, x - lower)
    expected = 2.0 * float(np.sum(hinge**2))
    assert expected > 1.0  # some coordinates are past their bounds
    task = ref.Task("joint_limits", "joint limits", "both", 2.0, lower=tuple(lower), upper=tuple(upper), velocity=True, margin=0.1)
    assert ref._phi(task, x, None, None) == pytest.approx(expected, rel=1e-14)
    xs = ref.ca.SX.sym("x", 2 * nv)
    symbolic = ref.ca.Function("phi", [xs], [ref._phi(task, xs, None, None)])
    assert float(symbolic(x)) == pytest.approx(expected, rel=1e-14)
    assert ref._phi(task, 0.5 * (np.nan_to_num(lower, neginf=-1.0) + np.nan_to_num(upper, posinf=1.0)), None, None) == 0.0


def test_a_continuous_joint_has_a_velocity_bound_and_no_position_bound(tmp_path):
    # As the Rust JointLimits::from_model: a continuous joint's angle is free, its velocity not.
    link = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    urdf = tmp_path / "two.urdf"
    urdf.write_text(
        '<robot name="two"><link name="base"/>'
        '<joint name="spin" type="continuous"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>'
        '<limit effort="5" velocity="3"/></joint>' + link.format("a") +
        '<joint name="bend" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/>'
        '<limit lower="-1" upper="0.5" effort="5" velocity="2"/></joint>' + link.format("b") + "</robot>")
    lower, upper = ref.joint_limit_bounds(urdf, velocity=True, margin=0.0)
    # Pinocchio's order: spin, bend; state (q_spin, q_bend, v_spin, v_bend).
    assert list(lower) == [-np.inf, -1.0, -3.0, -2.0] and list(upper) == [np.inf, 0.5, 3.0, 2.0]


def test_joint_limits_first_keep_the_solution_within_them(tmp_path):
    # The left elbow cannot extend past 0 rad (its URDF upper limit); the reach below needs it
    # to unless the limits come first, and then every position stays within them.
    text = SMALL.replace("target = [0.25, 0.20, 0.10]", "target = [0.0, 0.45, 0.20]")
    free, limited = tmp_path / "free.toml", tmp_path / "limited.toml"
    free.write_text(text)
    limited.write_text(text.replace("[[tasks]]", "[[tasks]]\nkind = \"joint_limits\"\n\n[[tasks]]", 1))
    urdf = ref._robot_dir("coman") / "model.urdf"
    lower, upper = ref.joint_limit_bounds(urdf, velocity=False, margin=0.0)
    nv = len(lower) // 2

    def violation(result):
        q = np.asarray(result["states"])[:, :nv]
        return float(np.max(np.maximum(q - upper[:nv], lower[:nv] - q)))

    unlimited = ref.solve(ref.load_problem(free), log=lambda m: None, rho_starts=(1e4,))
    assert violation(unlimited) > 0.05
    problem = ref.load_problem(limited)
    assert [t.kind for t in problem.tasks] == ["joint_limits", "reach", "effort"] and problem.tasks[0].timing == "both"
    result = ref.solve(problem, log=lambda m: None, rho_starts=(1e4,))
    assert ref.check(result) == []
    assert result["costs"][0] <= 1e-8 and violation(result) <= 1e-4
    assert result["problem"]["tasks"][0] == {"kind": "joint_limits", "name": "joint limits", "timing": "both", "weight": 1.0,
                                             "velocity": False, "margin": 0.0}


def test_hard_limits_bound_every_state_and_say_so(tmp_path):
    # The reach of the test above, with the velocity limits too (4 rad/s; 10 steps of 5 ms leave
    # the elbow no time to stay within them and meet the target): the hinge lets each coordinate
    # past its bound by up to sqrt(tol_abs), the hard bounds let none past.
    text = SMALL.replace("target = [0.25, 0.20, 0.10]", "target = [0.0, 0.45, 0.20]")
    path = tmp_path / "limited.toml"
    path.write_text(text.replace("[[tasks]]", "[[tasks]]\nkind = \"joint_limits\"\nvelocity = true\n\n[[tasks]]", 1))
    urdf = ref._robot_dir("coman") / "model.urdf"
    lower, upper = ref.joint_limit_bounds(urdf, velocity=True, margin=0.0)
    result = ref.solve(ref.load_problem(path), log=lambda m: None, rho_starts=(1e4,), hard_limits=True)
    assert ref.check(result) == []
    x = np.asarray(result["states"])
    assert float(np.max(np.maximum(x - upper, lower - x))) <= 1e-7
    assert np.any(np.abs(x[:, 11:]) >= 4.0 * (1 - 1e-6)), "no velocity limit is active"
    assert result["costs"][0] <= 1e-14 and result["made_by"].endswith("--hard-limits")


def test_limits_urdf_is_the_torque_limits_and_a_joint_limits_task_first(tmp_path):
    # As hddp solve reads the switch (tests/bounds.rs): the same problem as the explicit file.
    explicit = ROOT / "tests" / "reference" / "problems" / "test3_velocity.toml"
    head, tasks = explicit.read_text().split("[[tasks]]", 1)
    reaches = tasks.split("[[tasks]]", 1)[1]
    switched = tmp_path / "switched.toml"
    switched.write_text(head.replace('torque_limits = "urdf"', "") + '\nlimits = "urdf"\n[[tasks]]' + reaches)
    a, b = ref.load_problem(explicit), ref.load_problem(switched)
    assert a.tasks == b.tasks and [t.kind for t in b.tasks] == ["joint_limits", "reach", "reach", "effort"]
    assert b.tasks[0].velocity and np.all(np.isfinite(b.tasks[0].upper[11:])), "the velocity limits too"
    assert np.array_equal(a.torque_limits, b.torque_limits) and np.all(b.torque_limits == 50.0)


def test_a_start_from_a_solution_finds_that_optimum_again(tmp_path, capsys, monkeypatch):
    # Started from its own solution's controls, the cascade stays at that optimum (a solver's
    # solution that is a local lexicographic optimum is confirmed as one), and the output says
    # how it was made.
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    first = ref.solve(ref.load_problem(path), log=lambda m: None, rho_starts=(1e4,))
    solution = tmp_path / "solution.json"
    solution.write_text(json.dumps({"controls": first["controls"]}))
    rollouts = []
    original = ref.Cascade.rollout
    monkeypatch.setattr(ref.Cascade, "rollout", lambda self, u: rollouts.append(np.array(u)) or original(self, u))
    assert main(["reference", str(path), "--out-dir", str(tmp_path / "out"), "--starts", "1e4", "--start",
                 str(solution)]) == 0
    assert np.array_equal(rollouts[0], np.array(first["controls"])), "the cascade did not start from the solution"
    again = _load(tmp_path / "out" / "small.json")
    assert ref.check(again) == []
    assert again["made_by"].endswith(f"--start {solution} --out-dir {tmp_path / 'out'}")
    assert abs(again["costs"][0] - first["costs"][0]) <= 1e-8 + ref.TOL_HIERARCHY
    assert abs(again["costs"][1] - first["costs"][1]) <= 1e-6 * first["costs"][1]
    assert "from the controls of" in capsys.readouterr().out


BAD_STARTS = [
    ("not json", "not JSON"),
    (b"\xff\xfe\x00", "not a text file"),
    (None, "cannot read it"),
    (json.dumps({"states": []}), 'has no "controls" list'),
    (json.dumps({"controls": [[0.0] * 11] * 9}), '"controls" is 9x11, the problem needs 10x11'),
    (json.dumps({"controls": [[0.0] * 10] * 10}), '"controls" is 10x10'),
    (json.dumps({"controls": [[0.0] * 11] * 9 + [[1e400] * 11]}), "non-finite"),
    (json.dumps({"controls": [["a"] * 11] * 10}), "N lists of nv numbers"),
]


@pytest.mark.parametrize("text, message", BAD_STARTS, ids=[m for _, m in BAD_STARTS])
def test_bad_starts_are_one_line_errors(tmp_path, capsys, text, message):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    start = tmp_path / "start.json"
    if isinstance(text, bytes):
        start.write_bytes(text)
    elif text is not None:
        start.write_text(text)
    assert main(["reference", str(path), "--out-dir", str(tmp_path), "--start", str(start)]) == 2
    err = capsys.readouterr().err
    assert message in err and "--start" in err and err.count("\n") == 1, err
    assert not (tmp_path / "small.json").exists()


def test_a_start_takes_one_good_problem(tmp_path, capsys):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    start = tmp_path / "start.json"
    start.write_text(json.dumps({"controls": [[0.0] * 11] * 10}))
    assert main(["reference", str(path), str(path), "--out-dir", str(tmp_path), "--start", str(start)]) == 2
    assert "starts one problem, not 2" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL.replace("horizon = 10", "horizon = 0"))
    assert main(["reference", str(bad), "--out-dir", str(tmp_path), "--start", str(start)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "horizon" in err and err.count("\n") == 1, err


def test_ipopt_failure_is_a_clear_error(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    with pytest.raises(ref.SolveError, match=r"small.toml: stage 'reach l_wrist': IPOPT returned Maximum_Iterations_Exceeded"):
        ref.solve(ref.load_problem(path), max_iter=2, log=lambda m: None)


def test_command_reproduces_the_committed_test3(tmp_path, capsys):
    # One start of the three (every start finds the same optimum on this compatible test, to
    # ~1e-12), to keep the run near 20 s.
    committed = _load(ROOT / "tests" / "reference" / "test3.json")
    for stage in committed["stages"][1:]:
        found = [c["optimum"] for c in stage["candidates"] if "optimum" in c]
        assert max(found) - min(found) <= 1e-9 * max(1.0, abs(stage["optimum"])) + 1e-16
    assert main(["reference", str(ROOT / "examples" / "test3.toml"), "--out-dir", str(tmp_path), "--starts", "1e1"]) == 0
    fresh = _load(tmp_path / "test3.json")
    for name, a, b in zip(committed["task_names"], fresh["costs"], committed["costs"]):
        assert a == pytest.approx(b, rel=1e-6, abs=1e-13), name
    out = capsys.readouterr().out
    assert "[1/1] test3.toml" in out and "wrote" in out
    assert fresh["made_by"] == committed["made_by"] + f" --starts 10 --out-dir {tmp_path}"


BAD = [
    ("horizon = 10\n[[tasks]]\nkind = 'effort'\n", "robot: missing"),
    ("robot = 'atlas'\nhorizon = 10\n", "robot: 'atlas' is not a generated robot; give one of coman, panda"),
    ("robot = 'coman'\n[[tasks]]\nkind = 'effort'\n", "horizon: missing"),
    ("robot = 'coman'\nhorizon = 0\n", "horizon: 0; N must be an integer in 1..=100000"),
    ("robot = 'coman'\nhorizon = 10\ndt = 0.01\n", "dt: 0.01 s, but robot 'coman' was generated with dt = 0.005 s"),
    ("robot = 'coman'\nhorizon = 10\nx0 = [0.0]\n", "x0: 1 numbers; give 22"),
    ("robot = 'coman'\nhorizon = 10\nsolver = 'ddp'\n", "solver: 'ddp'; give one of hddp, ilqr, poc"),
    ("robot = 'coman'\nhorizon = 10\nspeed = 1\n", "speed: unknown field"),
    ("robot = 'coman'\nhorizon = 10\n[settings]\ntol_abs = -1.0\n", "settings.tol_abs: -1.0; must be finite and >= 0"),
    ("robot = 'coman'\nhorizon = 10\n[settings]\ntolerance = 1.0\n", "settings.tolerance: unknown field"),
    ("robot = 'coman'\nhorizon = 10\n", "tasks: no task"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'jump'\n", "tasks[0].kind: 'jump'; give one of reach, effort, posture, final_velocity"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'reach'\nframe = 'l_wrist'\ntarget = [0.1, 0.2]\n",
     "tasks[0].target: 2 numbers; give 3"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'reach'\nframe = 'l_wrist'\ntarget = [0.1, nan, 0.0]\n",
     "tasks[0].target[1]: nan; every entry must be finite"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'reach'\nframe = 'hand'\ntarget = [0.1, 0.2, 0.3]\n",
     "tasks[0].frame: 'hand' is not a task frame of robot 'coman'; give one of l_wrist, r_wrist, torso"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'reach'\nframe = 'torso'\ntarget = [0, 0, 0]\ntiming = 'always'\n",
     "tasks[0].timing: 'always'; give one of final, running, both"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'effort'\nweight = 0.0\n", "tasks[0].weight: 0.0; a weight must be finite and > 0"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'effort'\nframe = 'torso'\n", "tasks[0].frame: not a field of a effort task"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'posture'\nreference = 'x0'\nweights = " + str([0.0] * 22) + "\n",
     "tasks[0].weights: all zero"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'final_velocity'\ntiming = 'running'\n", "tasks[0].timing: not a field of a final_velocity task"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'joint_limits'\nvelocity = 1\n", "tasks[0].velocity: 1; give true or false"),
    ("robot = 'coman'\nhorizon = 10\nlimits = 'physical'\n", "limits: 'physical'; give \"urdf\""),
    ("robot = 'coman'\nhorizon = 10\nlimits = 'urdf'\ntorque_limits = 'urdf'\n", "limits: \"urdf\" sets the torque limits too"),
    ("robot = 'coman'\nhorizon = 10\nlimits = 'urdf'\n[[tasks]]\nkind = 'joint_limits'\n", "limits: \"urdf\" puts the joint limits first"),
    ("robot = 'coman'\nhorizon = 10\nsolver = 'ilqr'\nlimits = 'urdf'\n[[tasks]]\nkind = 'effort'\n", "limits: given with solver = 'ilqr'"),
    ("robot = 'coman'\nhorizon = 10\n[[tasks]]\nkind = 'joint_limits'\nmargin = -0.1\n", "tasks[0].margin: -0.1; must be finite and >= 0"),
    ("robot = 'coman'\nhorizon = = 10\n", "file: invalid TOML"),
    ("robot = 'coman'\nhorizon = 10\ntorque_limits = 'none'\n", "torque_limits: 'none'; give \"urdf\""),
    ("robot = 'coman'\nhorizon = 10\ntorque_limits = [1.0, 2.0]\n", "torque_limits: 2 numbers; give 11"),
    ("robot = 'coman'\nhorizon = 10\ntorque_limits = " + str([0.0] * 11) + "\n", "torque_limits: every limit must be > 0"),
    ("robot = 'coman'\nhorizon = 10\nsolver = 'ilqr'\ntorque_limits = 'urdf'\n", "torque_limits: given with solver = 'ilqr'"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_problem_files_are_one_line_errors(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ref.ProblemError) as e:
        ref.load_problem(path)
    assert str(e.value).startswith(message)
    assert "\n" not in str(e.value)
    assert main(["reference", str(path), "--out-dir", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {path}: {message}" + err[0].split(message, 1)[1], "error: 1 of the problems failed (see above)"]
    assert not (tmp_path / "bad.json").exists()


def test_missing_file_and_colliding_outputs_are_errors(tmp_path, capsys):
    assert main(["reference", str(tmp_path / "none.toml"), "--out-dir", str(tmp_path)]) == 1
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "p.toml").write_text(SMALL)
    (tmp_path / "b" / "p.toml").write_text(SMALL)
    assert main(["reference", str(tmp_path / "a"), str(tmp_path / "b"), "--out-dir", str(tmp_path)]) == 2
    assert "writes the same output" in capsys.readouterr().err
