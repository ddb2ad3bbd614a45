"""Type stubs of the extension module (python/src/lib.rs)."""

from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

class HddpError(Exception):
    """An error of the hddp library: its message says what was wrong and how to fix it."""

class Robot:
    """A robot compiled into this build (generated code)."""

    @property
    def name(self) -> str: ...
    @property
    def joints(self) -> list[str]: ...
    @property
    def frames(self) -> list[str]: ...
    @property
    def nv(self) -> int: ...
    @property
    def nx(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def limits(self) -> dict[str, npt.NDArray[np.float64]]:
        """URDF joint limits by joint: "lower", "upper", "velocity", "effort" (inf where absent)."""
    @property
    def armature(self) -> npt.NDArray[np.float64]:
        """Reflected rotor inertia per joint the code was generated with (zeros if none)."""
    def gravity_compensation(self, x: npt.ArrayLike) -> npt.NDArray[np.float64]: ...

class Solution:
    """A solve's result; arrays in priority order of the tasks where per task."""

    status: str
    states: npt.NDArray[np.float64]
    controls: npt.NDArray[np.float64]
    gains: npt.NDArray[np.float64]
    costs: npt.NDArray[np.float64]
    task_names: list[str]
    iterations: int
    solve_time: float
    log_costs: npt.NDArray[np.float64]
    log_steps: npt.NDArray[np.float64]
    log_lambda: npt.NDArray[np.float64]
    log_accepted: npt.NDArray[np.bool_]

class Problem:
    """A validated problem, as a problem file describes it."""

    @staticmethod
    def from_toml(
        text: str,
        max_iterations: int | None = None,
        threads: int | None = None,
        verbose: bool = False,
        python_tasks: list[tuple[int, Any, str, str, float]] = ...,
    ) -> Problem: ...
    @property
    def robot(self) -> Robot: ...
    @property
    def horizon(self) -> int: ...
    @property
    def solver(self) -> str: ...
    def to_toml(self) -> str: ...
    def solve(self, initial_controls: npt.ArrayLike | None = None) -> Solution: ...

def robots() -> list[str]: ...
def robot(name: str) -> Robot: ...
