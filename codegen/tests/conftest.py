"""Shared pytest setup: the codegen package on sys.path, and the reference-data marker."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hddp_codegen.robots import SHARED  # noqa: E402

requires_shared = pytest.mark.skipif(
    not (SHARED / "models" / "coman" / "coman.urdf").is_file(),
    reason=f"reference data {SHARED}/models/coman is not beside this checkout (a user's clone has none)",
)
