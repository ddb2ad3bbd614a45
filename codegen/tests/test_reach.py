"""The static reach optimum (hddp_codegen.reach) against Pinocchio's own kinematics."""

import numpy as np
import pinocchio as pin
import pytest

from hddp_codegen.__main__ import main
from hddp_codegen.fixtures import pinocchio_q
from hddp_codegen.reach import reach_optimum
from hddp_codegen.robots import ROOT, RobotError

# Table I's Test 2, trial 58 (seed 2015): the left wrist's target 0.65 m to the side.
FAR = [0.030071738970063846, 0.6496754606324302, 0.2489620302985002]


def _model():
    return pin.buildModelFromUrdf(str(ROOT / "generated" / "coman" / "model.urdf"))


def _gradient(model, q, frame, target):
    """J^T (h - t) at q, by Pinocchio: zero at a stationary posture."""
    data = model.createData()
    qp = pinocchio_q(model, q)
    pin.computeJointJacobians(model, data, qp)
    pin.framesForwardKinematics(model, data, qp)
    fid = model.getFrameId(frame)
    J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    return J.T @ (data.oMf[fid].translation - np.asarray(target))


def test_a_posture_s_own_position_is_reached():
    model = _model()
    data = model.createData()
    q = np.linspace(-0.4, 0.5, model.nv)
    pin.framesForwardKinematics(model, data, pinocchio_q(model, q))
    target = data.oMf[model.getFrameId("l_wrist")].translation.copy()
    assert reach_optimum("coman", "l_wrist", target, starts=5).cost < 1e-20


def test_a_target_beyond_the_arm_is_a_stationary_floor_above_the_tolerance():
    best = reach_optimum("coman", "l_wrist", FAR)
    # Measured 1.1389e-5 m^2 (3.4 mm short); HDDP ends the trial at 1.1394e-5.
    assert 1e-6 < best.cost < 2e-5
    gradient = _gradient(_model(), best.q, "l_wrist", FAR)
    assert np.max(np.abs(gradient)) <= 1e-9, "the best posture is not stationary"
    # Bounded by the URDF's position limits the wrist gets no closer.
    bounded = reach_optimum("coman", "l_wrist", FAR, starts=10, within_limits=True)
    assert bounded.cost >= best.cost * (1 - 1e-9)
    model = _model()
    for j, joint in enumerate(list(model.joints)[1:]):
        lo, hi = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
        assert lo - 1e-9 <= bounded.q[j] <= hi + 1e-9


@pytest.mark.parametrize("robot, frame, target, message", [
    ("atlas", "l_wrist", [0, 0, 0], "robot 'atlas' is not generated"),
    ("coman", "nohand", [0, 0, 0], "no frame named 'nohand'"),
    ("coman", "l_wrist", [0, float("nan"), 0], "give three finite numbers"),
])
def test_bad_requests_are_clear_errors(robot, frame, target, message):
    with pytest.raises(RobotError, match=message):
        reach_optimum(robot, frame, target, starts=1)


def test_the_command_prints_the_floor(capsys):
    assert main(["reach", "coman", "l_wrist", *map(str, FAR), "--starts", "5"]) == 0
    out = capsys.readouterr().out
    assert "min |h(q) - t|^2 = 1.13" in out and "without joint limits" in out
