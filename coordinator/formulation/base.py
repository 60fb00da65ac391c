"""Shared pieces of every formulation: the context the builders add to, the shift-form LMI,
and the one place where solver outcomes become statuses (no exception escapes a solve).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from coordinator.solvers.outcome import OFF, SolveOutcome  # noqa: F401  (re-exported)


@dataclass
class Context:
    """What a formulation is built from: dimensions, the step variable and the parameters."""

    n: int
    m: int
    d: int
    dx: cp.Variable
    t: cp.Variable
    rho: cp.Parameter
    constraints: list = field(default_factory=list)
    penalties: list = field(default_factory=list)  # convex terms added to the objective
    params: dict[str, cp.Parameter] = field(default_factory=dict)
    neutral: dict[str, object] = field(default_factory=dict)
    cp: Any = cp
    formulation: str = "sdp"  # "sdp" | "socp": what an objective's builder adds (e.g. formulation/trace.py)

    def param(self, name: str, shape: tuple[int, ...] | tuple = (), neutral: float | None = None,
              **kw: Any) -> cp.Parameter:
        """A named Parameter; `neutral` is the value that switches its rows off, used when a
        caller of StepProblem.solve does not give one (optional rows: caps, pushes, ...)."""
        p = cp.Parameter(shape, name=name, **kw)
        self.params[name] = p
        if neutral is not None:
            self.neutral[name] = np.full(shape, neutral) if shape else neutral
        return p

    def column(self, d: int, width: int) -> cp.Expression:
        """dx[:, d] repeated over `width` columns: (n, width), affine in the variable."""
        return cp.reshape(self.dx[:, d], (self.n, 1), order="F") @ np.ones((1, width))


def shift_lmi(lap: cp.Expression, size: int, bound: cp.Expression) -> cp.Constraint:
    """lambda2(L) >= bound  <=>  L + (beta/N) 11^T - bound I >= 0 for beta > bound (DESIGN §4).

    beta = 2N exceeds every lambda2 a graph with weights <= 1 can reach (K_N has N).
    The expression is symmetrised so cvxpy sees a symmetric matrix.
    """
    beta = 2.0 * size
    sym = 0.5 * (lap + lap.T)
    return sym + (beta / size) * np.ones((size, size)) - bound * np.eye(size) >> 0


def laplacian_expr(w: cp.Expression, size: int) -> cp.Expression:
    """diag(W 1) - W for a symmetric (size, size) weight expression with zero diagonal."""
    return cp.diag(cp.sum(w, axis=1)) - w


def solve(problem: cp.Problem, dx: cp.Variable, t: cp.Variable, solver: str, options: dict) -> SolveOutcome:
    """Solve and map every outcome to a status; the step is returned only when it is finite."""
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():  # an inaccurate solve is a status, not a warning
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=solver, **options)
    except (cp.SolverError, ValueError, ArithmeticError) as exc:
        return SolveOutcome(f"solver_error: {type(exc).__name__}", None, None, _ms(start), None)
    status = str(problem.status)
    value = dx.value
    solver_ms = None
    stats = problem.solver_stats
    if stats is not None and stats.solve_time is not None:
        solver_ms = 1e3 * float(stats.solve_time)
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or value is None or not np.all(np.isfinite(value)):
        return SolveOutcome(status, None, None, _ms(start), solver_ms)
    tv = None if t.value is None else float(t.value)
    return SolveOutcome(status, np.array(value, dtype=float), tv, _ms(start), solver_ms)


def _ms(start: float) -> float:
    return 1e3 * (time.perf_counter() - start)


def target_weights_expr(ctx: Context, prefix: str = "at", neutral: float | None = None) -> cp.Expression:
    """The linearised agent-target weights f + g . dx_i as an (n, m) expression (eq. 11).

    Parameters: f_{prefix} (n, m) and g_{prefix}_{k} (n, m), the k-th gradient component.
    """
    expr = ctx.param(f"f_{prefix}", (ctx.n, ctx.m), neutral=neutral)
    for k in range(ctx.d):
        g = ctx.param(f"g_{prefix}_{k}", (ctx.n, ctx.m), neutral=neutral)
        expr = expr + cp.multiply(g, ctx.column(k, ctx.m))
    return expr


def pair_weights_expr(ctx: Context, prefix: str) -> cp.Expression:
    """Linearised agent-agent weights f_ij + g_ij . (dx_i - dx_j) as a symmetric (n, n) expression.

    Parameters: {prefix}_f (n, n) and {prefix}_g_{k} (n, n) with g[i, j] = grad_{x_i} f_ij (so
    g is antisymmetric and the product with the antisymmetric dx_i - dx_j is symmetric).
    """
    expr = ctx.param(f"{prefix}_f", (ctx.n, ctx.n))
    for k in range(ctx.d):
        g = ctx.param(f"{prefix}_g_{k}", (ctx.n, ctx.n))
        col = ctx.column(k, ctx.n)
        expr = expr + cp.multiply(g, col - col.T)
    return expr
