"""Collision avoidance (section 7), the linearised distance as a conservative lower bound.

||x_i - x_j|| is convex, so at the offset p = x_i - x_j of step k every unit vector u with
u = p / ||p|| (any unit u when p = 0: a subgradient; see step_rows.virtual_directions) gives ||p + D|| >= ||p|| + u . D for the
relative step D = dx_i - dx_j. Requiring ||p|| + u . D >= d_min therefore keeps the TRUE
distance >= d_min. (The squared form ||p||^2 + 2 p . D >= d_min^2 is also a lower bound but
it is tighter for pairs farther than d_min and has no direction at p = 0, so coincident agents
could never separate.) Pairs closer than d_min are asked not to come closer (rhs 0); a soft
row with a slack s_ij >= 0 and the objective term w_sep * sum s pushes them apart while
separation is being acquired (w_sep = 0 once it holds).

Every pair has a row; pairs that cannot meet within one step get a zero row and a right-hand
side of -1 (inactive), so the problem is built once. The rows' values come from
coordinator.step_rows.collision_rows (sparse), densified by formulation/values.py.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from coordinator.formulation.base import Context

INACTIVE = -1.0


def pair_incidence(n: int) -> sp.csr_matrix:
    """(P, n) with +1 at i and -1 at j for every pair i < j (P = n(n-1)/2)."""
    i, j = np.triu_indices(n, 1)
    rows = np.arange(i.size)
    data = np.concatenate([np.ones(i.size), -np.ones(i.size)])
    return sp.csr_matrix((data, (np.concatenate([rows, rows]), np.concatenate([i, j]))), shape=(i.size, n))


def add_collision(ctx: Context) -> None:
    """u . (dx_i - dx_j) >= col_rhs (hard) and u . (dx_i - dx_j) + s >= col_push (soft).

    Parameters col_u_{k} (P,), col_rhs (P,), col_push (P,), w_sep (scalar, >= 0).
    """
    if ctx.n < 2:
        return
    inc = pair_incidence(ctx.n)
    pairs = inc.shape[0]
    lhs = 0
    for k in range(ctx.d):
        u = ctx.param(f"col_u_{k}", (pairs,))
        lhs = lhs + cp.multiply(u, inc @ ctx.dx[:, k])
    slack = cp.Variable(pairs, nonneg=True, name="sep_slack")
    push = ctx.param("col_push", (pairs,), neutral=INACTIVE)
    ctx.constraints += [lhs >= ctx.param("col_rhs", (pairs,)), lhs + slack >= push]
    ctx.penalties.append(ctx.param("w_sep", nonneg=True, neutral=0.0) * cp.sum(slack))
