"""The conversion of scripts/bench-peers is exact: Crocoddyl's rollout of hddp's controls gives
hddp's states, and Crocoddyl's cost of that trajectory is hddp's (relative 1e-9), at every
weight of Table II; and the check fails on a problem that is not the same (another time step)."""

import numpy as np
import pytest

import peers


@pytest.mark.parametrize("w", [10.0, 100.0, 1000.0])
def test_crocoddyl_and_hddp_report_the_same_cost_for_the_same_trajectory(w):
    check = peers.check_conversion(w)
    assert check["state_gap"] < 1e-9 and check["relative_gap"] < 1e-9


def test_the_check_fails_on_a_wrong_conversion(monkeypatch):
    build = peers.crocoddyl_problem

    def without_dt(w):
        problem, x0, us = build(w)
        # The same problem with the running models' time step doubled: costs and states change.
        dt = problem.runningModels[0].dt
        for m in problem.runningModels:
            m.dt = 2 * dt
        return problem, x0, us

    monkeypatch.setattr(peers, "crocoddyl_problem", without_dt)
    with pytest.raises(AssertionError, match="differs"):
        peers.check_conversion(100.0)


def test_the_problem_file_has_the_weights_of_table_ii():
    text = peers.weighted_problem_file(10.0, 5)
    weights = [float(line.split("=")[1]) for line in text.splitlines() if line.startswith("weight")]
    assert np.allclose(weights, [1000.0, 100.0, 10.0, 1e-3])
    assert 'solver = "ilqr"' in text and text.count('timing = "both"') == 3
