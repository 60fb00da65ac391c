"""The SDP of eq. 14: the visibility LMI over agents + targets and the network LMI (eq. 12-13),
both in the shift form lambda2(L) >= b <=> L + (beta/N) 11^T - b I >= 0 (DESIGN §4).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from coordinator.formulation.base import Context, laplacian_expr, pair_weights_expr, shift_lmi


def visibility_laplacian_expr(ctx: Context, w_at: cp.Expression, agent_agent: str | float) -> cp.Expression:
    """L_V(k+1) (eq. 12) for agents then targets; f_V^a constant or a linearised potential."""
    n, m = ctx.n, ctx.m
    if isinstance(agent_agent, str):
        w_aa = pair_weights_expr(ctx, "aa")
    else:
        w_aa = float(agent_agent) * (np.ones((n, n)) - np.eye(n))
    deg_agents = cp.sum(w_at, axis=1) + (cp.sum(w_aa, axis=1) if isinstance(w_aa, cp.Expression) else w_aa.sum(axis=1))
    top_left = cp.diag(deg_agents) - w_aa
    bottom_right = cp.diag(cp.sum(w_at, axis=0))
    return cp.bmat([[top_left, -w_at], [-w_at.T, bottom_right]])


def add_visibility(ctx: Context, w_at: cp.Expression, agent_agent: str | float, bound: cp.Expression) -> None:
    """lambda2(L_V(k+1)) >= bound."""
    lap = visibility_laplacian_expr(ctx, w_at, agent_agent)
    ctx.constraints.append(shift_lmi(lap, ctx.n + ctx.m, bound))


def add_network(ctx: Context) -> None:
    """lambda2(L_N(k+1)) >= b_net (eq. 13-14); b_net is a Parameter (OFF switches it off)."""
    bound = ctx.param("b_net")
    lap = laplacian_expr(pair_weights_expr(ctx, "net"), ctx.n)
    ctx.constraints.append(shift_lmi(lap, ctx.n, bound))
