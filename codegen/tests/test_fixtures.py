"""The committed Pinocchio fixtures of the Rust tests match what Pinocchio computes now, for
the committed URDFs: they cannot go stale."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hddp_codegen import fixtures
from hddp_codegen.robots import ROOT, sha256_file


def _is_numbers(x) -> bool:
    return isinstance(x, list) and bool(x) and all(isinstance(v, (int, float)) for v in x)


def _compare(committed, fresh, path="fixture"):
    """Same structure and strings; numbers within 1e-12 relative (Pinocchio is deterministic,
    the slack only absorbs a different CPU's last bits)."""
    if isinstance(fresh, dict):
        assert committed.keys() == fresh.keys(), path
        for k in fresh:
            _compare(committed[k], fresh[k], f"{path}.{k}")
    elif _is_numbers(fresh):
        a, b = np.asarray(committed, dtype=float), np.asarray(fresh, dtype=float)
        assert a.shape == b.shape, path
        assert np.abs(a - b).max() <= 1e-12 * max(1.0, np.abs(b).max()), path
    elif isinstance(fresh, list):
        assert len(committed) == len(fresh), path
        for i, (a, b) in enumerate(zip(committed, fresh)):
            _compare(a, b, f"{path}[{i}]")
    else:
        assert committed == fresh, path


@pytest.mark.parametrize("robot", fixtures.FIXTURE_ROBOTS, ids=lambda r: r.name)
def test_committed_fixture_matches_pinocchio_now(robot):
    committed = json.loads(robot.output.read_text())
    assert committed["urdf_sha256"] == sha256_file(ROOT / robot.urdf), "URDF changed: run scripts/codegen fixtures"
    assert len(committed["samples"]) == fixtures.SAMPLES
    _compare(committed, fixtures.compute(robot))
