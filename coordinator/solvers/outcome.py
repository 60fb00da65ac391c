"""What every backend of the step returns, and the bound that switches a guarantee off.
No cvxpy here: the numpy-only paths import this module alone."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

# Bound used to switch a guarantee constraint off (a vacuous row or LMI).
OFF = -1.0e3
# Set on SIGTERM / Ctrl-C (swarm sim): the iterative solvers check it every iteration (Clarabel
# through its termination callback, the SDP interior point in its loop) and end at once with
# status "stopped"; the planner then holds position, so the step still ends with a plan.
STOP = threading.Event()


def is_on(bound: float) -> bool:
    """Whether a guarantee bound is enforced (anything above OFF / 2)."""
    return bound > 0.5 * OFF


@dataclass(frozen=True)
class SolveOutcome:
    status: str  # "optimal", "optimal_inaccurate", "infeasible", "solver_error", ...
    dx: np.ndarray | None
    t: float | None
    solve_ms: float
    solver_ms: float | None

    @property
    def ok(self) -> bool:
        return self.dx is not None
