"""The SOCP step (eq. 20) solved by solve_socp_fast instead of cvxpy, behind the interface of
StepProblem (`solve(values, solver, options) -> SolveOutcome`), so the planner's ladder does
not know which one it drives.

It applies to the program StepProblem builds for the SOCP without network, collision or
k-coverage and with an objective that maximises t (`eligible`):

    maximise t  s.t.  t <= mean_i (f_at + g_at . dx_i)_j,  ||dx_i|| <= rho_i,  t >= b_cov,
                      sum_i (f_seen + g_seen . dx_i)_j >= b_seen_j   (acquiring: seen stay seen)

The first three are solve_socp_fast's problem exactly (b_cov = OFF: no bound). The seen rows
are checked at its optimum: if they hold there, it is optimal for the whole program too (a
constraint that holds at the optimum of a relaxation changes nothing); if one fails, the same
data go to the sparse cone program (socp_step.ConicStep, Clarabel's own API).
"""

from __future__ import annotations

import math
import time

import numpy as np

from coordinator.solvers.data import StepData
from coordinator.solvers.outcome import SolveOutcome
from coordinator.solvers.socp_fast import solve_socp_fast
from coordinator.solvers.socp_step import ConicStep

# Names that select a solver: FAST (this module; an error where it does not apply), AUTO (this
# module where it applies, Clarabel through cvxpy elsewhere); any other name goes to cvxpy.
FAST, AUTO = "FAST", "AUTO"
# The fast solver stops on a certified duality gap of this much (absolute, on t).
GAP_TOL = 1e-9
# A seen row may fall short by this much before it counts as violated (rounding of the sum).
SEEN_SLACK = 1e-12


def eligible(formulation: str, network: bool, collision: bool, kcoverage: bool, objective: str) -> bool:
    """Whether the step is solve_socp_fast's problem (see the module docstring)."""
    return (formulation == "socp" and not network and not collision and not kcoverage
            and objective in ("max_lambda2_visibility", "max_min_coverage"))


def cvxpy_solver(name: str) -> str:
    """The solver cvxpy is given for a configured name (FAST and AUTO fall back to Clarabel)."""
    return "CLARABEL" if name.upper() in (FAST, AUTO) else name


class FastSocpStep:
    """The SOCP step of one team shape, solved by solve_socp_fast; the sparse cone program
    (socp_step.ConicStep, Clarabel) only for seen rows that fail at the fast optimum."""

    def __init__(self, shape) -> None:
        self.shape = shape
        self._fallback = None
        self.fallbacks = 0  # solves handed to the cone program (seen rows violated at the fast optimum)

    def solve(self, data: StepData, solver: str, options: dict) -> SolveOutcome:
        start = time.perf_counter()
        # the planner's weights come from checked positions (finite) and rho from checked speeds
        res = solve_socp_fast(data.at.f, data.at.g, data.rho, margin=float(data.b_cov), enforce=data.coverage_on,
                              tol=GAP_TOL, check=False)
        ms = 1e3 * (time.perf_counter() - start)
        if res.status != "optimal" or not math.isfinite(res.s):  # s is a min over sums with every dx_i
            return SolveOutcome(res.status if res.status != "optimal" else "failed", None, None, ms, ms)
        if not seen_hold(data, res.dx):
            self.fallbacks += 1
            if self._fallback is None:
                self._fallback = ConicStep(self.shape)
            return self._fallback.solve(data, solver, options)
        return SolveOutcome("optimal", res.dx, res.s, ms, ms)


def seen_hold(data: StepData, dx: np.ndarray) -> bool:
    """The rows sum_i (seen.f + seen.g . dx_i)_j >= b_seen_j (where on) at the step dx (n, d)."""
    on = data.seen_rows()
    if on.size == 0:
        return True
    total = data.seen.f[:, on].sum(axis=0) + np.einsum("ijk,ik->j", data.seen.g[:, on, :], dx)
    return bool(np.all(total >= np.asarray(data.b_seen)[on] - SEEN_SLACK))
