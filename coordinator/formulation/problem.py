"""Assemble the per-step convex program once per team shape and re-solve it with new
Parameter values every step (DPP: cvxpy compiles it once).

    minimise    w_obj * J(dx, t) - w_acq * t
    subject to  ||dx_i|| <= rho_i                                  (step cones, eq. 14)
                t <= coverage metric (lambda2(L_V), per-target lambda2 or weight)
                coverage guarantee >= b_cov                        (eq. 14 / 17 / 20)
                lambda2(L_N) >= b_net                              (optional, eq. 14)
                linearised squared distances >= d_min^2            (optional, section 7)

b_cov / b_net are the guarantees' bounds (the margin while a guarantee holds, OFF while it is
being acquired); w_obj / w_acq switch between the scenario's objective and "maximise t".
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from coordinator.formulation import collision, kcoverage, sdp, socp
from coordinator.formulation.base import Context, SolveOutcome, solve, target_weights_expr
from coordinator.objectives import OBJECTIVES


@dataclass(frozen=True)
class ProblemShape:
    """Everything that fixes the structure of the program (a new shape means a new build)."""

    n: int
    m: int
    d: int
    formulation: str  # "sdp" | "socp"
    objective: str
    agent_agent: str | float
    network: bool
    coverage_ks: tuple[int, ...] | None
    coverage_method: str
    collision: bool


class StepProblem:
    """The convex program of one team shape, built once; `solve(values)` re-solves it."""

    def __init__(self, shape: ProblemShape) -> None:
        self.shape = shape
        n, d = shape.n, shape.d
        ctx = Context(n=n, m=shape.m, d=d, dx=cp.Variable((n, d), name="dx"), t=cp.Variable(name="t"),
                      rho=cp.Parameter(n, nonneg=True, name="rho"))
        ctx.params["rho"] = ctx.rho
        ctx.constraints.append(cp.norm(ctx.dx, 2, axis=1) <= ctx.rho)
        self._add_coverage(ctx)
        if shape.network:
            sdp.add_network(ctx)
        if shape.collision:
            collision.add_collision(ctx)
        objective = OBJECTIVES[shape.objective]
        w_obj = ctx.param("w_obj", nonneg=True)
        w_acq = ctx.param("w_acq", nonneg=True)
        self.problem = cp.Problem(cp.Minimize(w_obj * objective.build(ctx) - w_acq * ctx.t), ctx.constraints)
        self.ctx = ctx

    def _add_coverage(self, ctx: Context) -> None:
        shape = self.shape
        w_at = target_weights_expr(ctx)
        b_cov = ctx.param("b_cov")
        metric = OBJECTIVES[shape.objective].metric
        if shape.coverage_ks is not None:
            if shape.coverage_method == "combinations":
                kcoverage.add_combinations(ctx, w_at, shape.coverage_ks, ctx.t)
            else:
                ctx.constraints.append(ctx.t <= kcoverage.smallest_combination_weights(ctx, w_at, shape.coverage_ks))
            ctx.constraints.append(ctx.t >= b_cov)
        elif shape.formulation == "socp":
            ctx.constraints += [ctx.t <= socp.binodal_weights(ctx, w_at), ctx.t >= b_cov]
        elif metric == "visibility":
            sdp.add_visibility(ctx, w_at, shape.agent_agent, ctx.t)
            ctx.constraints.append(ctx.t >= b_cov)
        else:
            sdp.add_visibility(ctx, w_at, shape.agent_agent, b_cov)
            ctx.constraints.append(ctx.t <= socp.binodal_weights(ctx, w_at))

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(self.ctx.params)

    def is_dpp(self) -> bool:
        return self.problem.is_dpp()

    def solve(self, values: dict[str, np.ndarray | float], solver: str, options: dict) -> SolveOutcome:
        for name, param in self.ctx.params.items():
            param.value = values[name]
        return solve(self.problem, self.ctx.dx, self.ctx.t, solver, options)
