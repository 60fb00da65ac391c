"""Collision avoidance (section 7), the linearised distance as a conservative lower bound.

||x_i - x_j|| is convex, so at the offset p = x_i - x_j of step k every unit vector u with
u = p / ||p|| (any unit u when p = 0: a subgradient; see _virtual_directions) gives ||p + D|| >= ||p|| + u . D for the
relative step D = dx_i - dx_j. Requiring ||p|| + u . D >= d_min therefore keeps the TRUE
distance >= d_min. (The squared form ||p||^2 + 2 p . D >= d_min^2 is also a lower bound but
it is tighter for pairs farther than d_min and has no direction at p = 0, so coincident agents
could never separate.) Pairs closer than d_min are asked not to come closer (rhs 0); a soft
row with a slack s_ij >= 0 and the objective term w_sep * sum s pushes them apart while
separation is being acquired (w_sep = 0 once it holds).

Every pair has a row; pairs that cannot meet within one step get a zero row and a right-hand
side of -1 (inactive), so the problem is built once.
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


def collision_values(agents: np.ndarray, rho: np.ndarray, d_min: float, push: bool) -> dict[str, object]:
    """Parameter values at the current positions (agents (n, d), rho (n,) the full step bounds).

    Rows only for pairs that can meet within one step (distance <= d_min + rho_i + rho_j).
    push: separation is being acquired; pairs closer than d_min get a soft row asking for
    d_min - distance more, weighted so it dominates the coverage objective (w_sep = 10 / d_min).
    """
    n, d = agents.shape
    i, j = np.triu_indices(n, 1)
    p = agents[i] - agents[j]
    dist = np.sqrt(np.einsum("ij,ij->i", p, p))
    u = _virtual_directions(n, d, i, j)  # any unit vector is a subgradient at p = 0
    np.divide(p, dist[:, None], out=u, where=dist[:, None] > 0.0)
    active = dist <= d_min + rho[i] + rho[j]
    out: dict[str, object] = {f"col_u_{k}": np.where(active, u[:, k], 0.0) for k in range(d)}
    out["col_rhs"] = np.where(active, np.minimum(d_min, dist) - dist, INACTIVE)
    close = active & (dist < d_min)
    out["col_push"] = np.where(close & push, d_min - dist, INACTIVE)
    out["w_sep"] = 10.0 / d_min if push else 0.0
    return out


def _virtual_directions(n: int, d: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(P, d) unit vectors for coincident pairs, as if agent a sat on a tiny circle at angle
    2 pi a / n (first two axes): consistent for any number of agents on one point, and they
    spread in the plane instead of along a line."""
    angle = 2.0 * np.pi * np.arange(n) / max(n, 1)
    ring = np.zeros((n, d))
    ring[:, 0], ring[:, 1] = np.cos(angle), np.sin(angle)
    v = ring[i] - ring[j]
    return v / np.linalg.norm(v, axis=1, keepdims=True)
