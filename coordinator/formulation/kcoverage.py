"""k-coverage (section 6): target j must be observed by at least k_j agents.

- "combinations" (eq. 16-17, exact): per target a star over the q = C(n, n-k+1) agent
  combinations, combination weight = mean f_V^t of its members; lambda2(star) >= bound.
  Theorem 1: the star is connected => >= k_j observers.
- "sum_smallest" (DESIGN §4): every (n-k+1)-subset holds an observer <=> the mean of the
  n-k+1 smallest f_V^t(., o_j) is > 0 (it is the smallest combination weight); sum_smallest of
  affine functions is concave, so this is one convex constraint of O(n) size per target.
"""

from __future__ import annotations

import cvxpy as cp

from coordinator.formulation.base import Context, shift_lmi
from coordinator.graph import combination_matrix


def star_laplacian_expr(leaf: cp.Expression) -> cp.Expression:
    q = leaf.shape[0]
    col = cp.reshape(leaf, (q, 1), order="F")
    return cp.bmat([[cp.diag(leaf), -col], [-col.T, cp.reshape(cp.sum(leaf), (1, 1), order="F")]])


def add_combinations(ctx: Context, w_at: cp.Expression, ks: tuple[int, ...], bound: cp.Expression) -> None:
    """lambda2(L_{V_j}(k+1)) >= bound for every target j (eq. 17)."""
    for j, k in enumerate(ks):
        mat = combination_matrix(ctx.n, k)
        leaf = mat @ w_at[:, j]
        ctx.constraints.append(shift_lmi(star_laplacian_expr(leaf), mat.shape[0] + 1, bound))


def smallest_combination_weights(ctx: Context, w_at: cp.Expression, ks: tuple[int, ...]) -> cp.Expression:
    """(m,) concave expression: mean of the n-k_j+1 smallest linearised weights of target j."""
    rows = []
    for j, k in enumerate(ks):
        size = ctx.n - k + 1
        rows.append(cp.sum_smallest(w_at[:, j], size) / size)
    return cp.hstack(rows)
