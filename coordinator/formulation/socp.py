"""The SOCP relaxation of eq. 18-20: per target a bi-nodal graph whose one weight is the
team's mean f_V^t; lambda2 of a two-node graph > 0 <=> that weight > 0 (P = [1, -1]^T).
With the step cones this is n second-order cones and m linear inequalities.
"""

from __future__ import annotations

import cvxpy as cp

from coordinator.formulation.base import Context


def binodal_weights(ctx: Context, w_at: cp.Expression) -> cp.Expression:
    """f_{V_j}(k+1) = (1/n) sum_i (f_ij + g_ij . dx_i), an (m,) expression (eq. 18)."""
    return cp.sum(w_at, axis=0) / ctx.n


def add_metric_bound(ctx: Context, metric: cp.Expression, bound: cp.Expression) -> None:
    """metric_j >= bound for every target j (a vector of linear or concave expressions)."""
    ctx.constraints.append(metric >= bound)
