"""Collision avoidance (section 7), linearised squared distance.

||x_i - x_j||^2 is convex, so its linearisation at step k is a lower bound of the true value:
requiring ||p||^2 + 2 p . (dx_i - dx_j) >= d^2 (p = x_i - x_j at step k) keeps the true
distance >= d. Every pair has a row; pairs that cannot meet within one step get a zero row and
a right-hand side of -1 (inactive), so the problem is built once.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from coordinator.formulation.base import Context


def pair_incidence(n: int) -> sp.csr_matrix:
    """(P, n) with +1 at i and -1 at j for every pair i < j (P = n(n-1)/2)."""
    i, j = np.triu_indices(n, 1)
    rows = np.arange(i.size)
    data = np.concatenate([np.ones(i.size), -np.ones(i.size)])
    return sp.csr_matrix((data, (np.concatenate([rows, rows]), np.concatenate([i, j]))), shape=(i.size, n))


def add_collision(ctx: Context) -> None:
    """2 sum_k a_k * (dx_i - dx_j)_k >= rhs for every pair (parameters col_a_{k}, col_rhs)."""
    if ctx.n < 2:
        return
    inc = pair_incidence(ctx.n)
    pairs = inc.shape[0]
    lhs = 0
    for k in range(ctx.d):
        a = ctx.param(f"col_a_{k}", (pairs,))
        lhs = lhs + cp.multiply(a, inc @ ctx.dx[:, k])
    ctx.constraints.append(2 * lhs >= ctx.param("col_rhs", (pairs,)))


def collision_values(agents: np.ndarray, rho: np.ndarray, d_min: float) -> dict[str, np.ndarray]:
    """Parameter values for the current positions: rows only for pairs that can meet.

    A pair already closer than d_min is asked not to come closer (rhs = current ||p||^2), so
    the problem stays feasible while the team separates.
    """
    n, d = agents.shape
    i, j = np.triu_indices(n, 1)
    p = agents[i] - agents[j]
    dist2 = np.einsum("ij,ij->i", p, p)
    reach = d_min + rho[i] + rho[j]
    active = dist2 <= reach**2
    rhs = np.minimum(d_min**2, dist2) - dist2
    out = {f"col_a_{k}": np.where(active, p[:, k], 0.0) for k in range(d)}
    out["col_rhs"] = np.where(active, rhs, -1.0)
    return out
