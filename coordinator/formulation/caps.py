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

# The caps' values (a limit strictly inside, CAP_FRACTION) come from coordinator.step_rows.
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
