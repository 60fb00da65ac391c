"""Assemble the per-step convex program once per team shape and re-solve it with new
Parameter values every step (DPP: cvxpy compiles it once).

    minimise    w_obj * J(dx, t) - w_acq * t
    subject to  ||dx_i|| <= rho_i                                  (step cones, eq. 14)
                t <= coverage metric (lambda2(L_V), per-target lambda2 or weight)
                     (objective_tails: lambda2 of a second L_V built on the objective's
                     weights f_obj, which keep a share of the Gaussian tails)
                coverage guarantee >= b_cov                        (eq. 14 / 17 / 20)
                lambda2(L_N) >= b_net                              (optional, eq. 14)
                linearised distances >= d_min                      (optional, section 7)
                ||x_i - x_j + dx_i - dx_j|| <= cap_ij              (with the network: link caps)
                r - eps_l <= ||x_i - o_j + dx_i|| <= r + eps_u     (band caps, chosen pairs)
                sum_i f_V^t(x_i, o_j)(k+1) >= b_seen_j             (acquiring: seen targets stay seen)

b_cov / b_net are the guarantees' bounds (the margin while a guarantee holds, OFF while it is
being acquired); w_obj / w_acq switch between the scenario's objective and "maximise t" (a
descent objective, min_trace_covariance, has no w_obj: its own Parameters are zero while
acquiring, formulation/trace.py).
"""

from __future__ import annotations

from dataclasses import replace

import cvxpy as cp
import numpy as np

from coordinator.formulation import caps, collision, kcoverage, sdp, socp
from coordinator.formulation.base import OFF, Context, SolveOutcome, solve, target_weights_expr
from coordinator.formulation.values import parameter_values
from coordinator.shape import ProblemShape  # noqa: F401  (re-exported: the shape of a StepProblem)
from coordinator.objectives import OBJECTIVES
from coordinator.solvers.data import StepData


class StepProblem:
    """The convex program of one team shape, built once; `solve(data)` re-solves it."""

    def __init__(self, shape: ProblemShape) -> None:
        self.shape = shape
        n, d = shape.n, shape.d
        ctx = Context(n=n, m=shape.m, d=d, dx=cp.Variable((n, d), name="dx"), t=cp.Variable(name="t"),
                      rho=cp.Parameter(n, nonneg=True, name="rho"), formulation=shape.formulation)
        ctx.params["rho"] = ctx.rho
        ctx.constraints.append(cp.norm(ctx.dx, 2, axis=1) <= ctx.rho)
        self._add_coverage(ctx)
        seen = cp.sum(target_weights_expr(ctx, "seen", neutral=0.0), axis=0)  # (m,) band weight per target
        ctx.constraints.append(seen >= ctx.param("b_seen", (shape.m,), neutral=OFF))
        if shape.network:
            sdp.add_network(ctx)
        if shape.link_cones:
            caps.add_link_caps(ctx)
        if shape.band_caps:
            caps.add_band_caps(ctx)
        if shape.collision:
            collision.add_collision(ctx)
        objective = OBJECTIVES[shape.objective]
        w_acq = ctx.param("w_acq", nonneg=True)
        # a descent objective's cost is switched off by its own Parameters (objectives.py)
        own = objective.build(ctx) if objective.descent else ctx.param("w_obj", nonneg=True) * objective.build(ctx)
        cost = own - w_acq * ctx.t + sum(ctx.penalties)
        self.problem = cp.Problem(cp.Minimize(cost), ctx.constraints)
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
        elif metric == "visibility" and shape.objective_tails:
            sdp.add_visibility(ctx, w_at, shape.agent_agent, b_cov)
            sdp.add_visibility(ctx, target_weights_expr(ctx, "obj"), shape.agent_agent, ctx.t)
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

    def solve(self, data: StepData, solver: str, options: dict) -> SolveOutcome:
        """Solve the step's program for `data` (densified into the Parameters)."""
        return self.solve_values(parameter_values(data, self.shape), solver, options)

    def solve_values(self, values: dict[str, np.ndarray | float], solver: str, options: dict) -> SolveOutcome:
        """Set every Parameter from `values` (optional rows fall back to their neutral value)
        and solve; a missing required value is a KeyError naming it."""
        for name, param in self.ctx.params.items():
            if name not in values and name not in self.ctx.neutral:
                raise KeyError(f"StepProblem.solve: no value for the parameter {name!r}")
            try:
                param.value = values[name] if name in values else self.ctx.neutral[name]
            except ValueError as exc:  # a value of the wrong shape or sign: a failed solve, mapped here
                return SolveOutcome(f"solver_error: parameter {name}: {exc}", None, None, 0.0, None)
        out = solve(self.problem, self.ctx.dx, self.ctx.t, solver, options)
        if out.dx is None:
            return out
        return replace(out, dx=clip_steps(out.dx, self.ctx.rho.value))


def clip_steps(dx: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """dx (n, d) scaled back onto the step cones ||dx_i|| <= rho_i (n,): an interior-point
    solution may exceed them by the solver's tolerance (an agent with speed 0 must not move)."""
    norm = np.linalg.norm(dx, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(norm > rho, rho / norm, 1.0)
    return dx * factor[:, None]
