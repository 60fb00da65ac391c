"""Caps at the weights' cliffs: exact convex constraints the planner adds where the
linearised model is blind.

- f_N (eq. 10) jumps from exp(-5) to 0 at q_max; f_V^t (eq. 9, with the cutoff) jumps from
  exp(-gamma^2 eps^2 / 2) to 0 at the band's edges r - eps_l and r + eps_u. Near a jump the
  gradient promises a small loss where the true loss is the whole weight, so the exact check
  finds candidates that lost links or tracks the model never saw.
- When a candidate is rejected and it lost links or tracks, the planner caps those pairs and
  re-solves. A link cap and the outer band cap are exact second-order cones,
      || (x_i - x_j) + (dx_i - dx_j) || <= cap_ij,     || (x_i - o_j) + dx_i || <= r + eps_u;
  the inner band cap is the linearised distance, a lower bound since the norm is convex:
      ||p|| + u . dx_i >= r - eps_l  (u = p / ||p||)  =>  ||p + dx_i|| >= r - eps_l.
  A capped pair therefore keeps its weight > 0: caps are conservative, never optimistic.

Every pair has its rows, built once (DPP); an uncapped pair gets offset 0 and a radius no step
can reach (its cone never binds) and an inner row 0 >= -1.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from coordinator.formulation.base import Context
from coordinator.formulation.collision import INACTIVE, pair_incidence

# A capped pair should end strictly inside its limit, with room for the solver's tolerance;
# a pair already closer to the limit than that is capped where it is (dx = 0 stays feasible,
# so caps never make a step infeasible; the exact check still judges the candidate).
CAP_FRACTION = 1e-4
# The radius of an uncapped cone when the caller gives no values (larger than any step).
FREE = 1e3


def add_link_caps(ctx: Context) -> None:
    """||link_p + inc @ dx||_2 <= link_cap per agent pair (parameters link_p (P, d), link_cap (P,))."""
    if ctx.n < 2:
        return
    inc = pair_incidence(ctx.n)
    offsets = ctx.param("link_p", (inc.shape[0], ctx.d), neutral=0.0)
    cap = ctx.param("link_cap", (inc.shape[0],), neutral=FREE)
    ctx.constraints.append(cp.norm(offsets + inc @ ctx.dx, 2, axis=1) <= cap)


def add_band_caps(ctx: Context) -> None:
    """Per agent-target pair (row i * m + j): ||band_p + dx_i|| <= band_cap and
    band_u . dx_i >= band_low (parameters band_p, band_u (n m, d), band_cap, band_low (n m,))."""
    rows = ctx.n * ctx.m
    pick = sp.kron(sp.eye(ctx.n), np.ones((ctx.m, 1)), format="csr")  # (n m, n): row -> its agent
    moved = pick @ ctx.dx
    offsets = ctx.param("band_p", (rows, ctx.d), neutral=0.0)
    ctx.constraints.append(cp.norm(offsets + moved, 2, axis=1) <= ctx.param("band_cap", (rows,), neutral=FREE))
    inner = cp.sum(cp.multiply(ctx.param("band_u", (rows, ctx.d), neutral=0.0), moved), axis=1)
    ctx.constraints.append(inner >= ctx.param("band_low", (rows,), neutral=INACTIVE))


def link_values(agents: np.ndarray, rho: np.ndarray, capped: np.ndarray, q_max: float) -> dict[str, np.ndarray]:
    """Parameter values: agents (n, d), rho (n,) full step bounds, capped (P,) bool over i < j."""
    i, j = np.triu_indices(agents.shape[0], 1)
    p = agents[i] - agents[j]
    limit = np.maximum((1.0 - CAP_FRACTION) * q_max, np.linalg.norm(p, axis=1))  # dx = 0 stays feasible
    return {"link_p": np.where(capped[:, None], p, 0.0),
            "link_cap": np.where(capped, limit, rho[i] + rho[j] + 1.0)}


def band_values(agents: np.ndarray, targets: np.ndarray, rho: np.ndarray, capped: np.ndarray,
                low: float, high: float) -> dict[str, np.ndarray]:
    """Parameter values: agents (n, d), targets (m, d), rho (n,), capped (n, m) bool; the
    band is low <= ||x_i - o_j|| <= high."""
    n, m, d = agents.shape[0], targets.shape[0], agents.shape[1]
    p = (agents[:, None, :] - targets[None, :, :]).reshape(n * m, d)
    dist = np.linalg.norm(p, axis=1)
    u = np.zeros_like(p)
    np.divide(p, dist[:, None], out=u, where=dist[:, None] > 0.0)
    on = capped.reshape(n * m)
    reach = np.repeat(rho, m) + 1.0
    upper = np.maximum((1.0 - CAP_FRACTION) * high, dist)  # dx = 0 stays feasible
    inner = np.minimum((1.0 + CAP_FRACTION) * low, dist) - dist
    return {"band_p": np.where(on[:, None], p, 0.0), "band_cap": np.where(on, upper, reach),
            "band_u": np.where(on[:, None], u, 0.0), "band_low": np.where(on, inner, INACTIVE)}


def lost_links(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(P,) bool over pairs i < j: linked before (f_N > 0, (n, n)) and not after."""
    i, j = np.triu_indices(before.shape[0], 1)
    return (before[i, j] > 0.0) & (after[i, j] <= 0.0)


def at_risk(agents: np.ndarray, rho: np.ndarray, q_max: float) -> np.ndarray:
    """(P,) bool: linked now and able to pass q_max within one step (a cap worth keeping)."""
    i, j = np.triu_indices(agents.shape[0], 1)
    dist = np.linalg.norm(agents[i] - agents[j], axis=1)
    return (dist <= q_max) & (dist + rho[i] + rho[j] > q_max)
