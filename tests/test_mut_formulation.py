"""The formulation's constraint builders solved on their own (issue #18): collision rows
(formulation/collision.py), the k-coverage star LMI and sum_smallest (kcoverage.py) and the
caps at the weights' cliffs (caps.py), each in a tiny problem whose optimum is known in closed
form (Clarabel), so that a weakened or shifted row moves the optimum. The planner's
verify-and-backtrack hides such a row from the planner tests; these are what
`scripts/mutants.sh coordinator/formulation/*.py` is aimed at.
"""

from __future__ import annotations

import itertools

import cvxpy as cp
import numpy as np
import pytest

from coordinator import graph
from coordinator.formulation import caps, collision, kcoverage
from coordinator.formulation.base import Context


def ctx_of(n: int, m: int = 1, d: int = 2) -> Context:
    return Context(n=n, m=m, d=d, dx=cp.Variable((n, d), name="dx"), t=cp.Variable(name="t"),
                   rho=cp.Parameter(n, nonneg=True, name="rho"))


def solve(ctx: Context, objective, box: float = 1.0) -> float:
    """Minimise objective + penalties over |dx_ik| <= box; the optimal value."""
    cons = ctx.constraints + [cp.abs(ctx.dx) <= box]
    prob = cp.Problem(cp.Minimize(objective + sum(ctx.penalties)), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == cp.OPTIMAL, prob.status
    return float(prob.value)


def set_params(ctx: Context, **values) -> None:
    for name, p in ctx.params.items():
        p.value = values[name] if name in values else ctx.neutral[name]


# ----------------------------------------------------------------------------- collision


@pytest.mark.parametrize("n", [2, 3, 5])
def test_pair_incidence_against_a_loop(n):
    inc = collision.pair_incidence(n).toarray()
    pairs = list(itertools.combinations(range(n), 2))
    assert inc.shape == (len(pairs), n)
    for row, (i, j) in enumerate(pairs):
        want = np.zeros(n)
        want[i], want[j] = 1.0, -1.0
        np.testing.assert_array_equal(inc[row], want)


def test_collision_hard_row_is_the_closest_approach():
    """min u . (dx_0 - dx_1) subject to the row: exactly the right-hand side."""
    for rhs in (-0.3, 0.0, 0.4):
        ctx = ctx_of(2)
        collision.add_collision(ctx)
        set_params(ctx, col_u_0=np.array([1.0]), col_u_1=np.array([0.0]), col_rhs=np.array([rhs]))
        d = ctx.dx[0, 0] - ctx.dx[1, 0]
        assert solve(ctx, d) == pytest.approx(rhs, abs=1e-7)
    assert collision.INACTIVE == -1.0


def test_collision_rows_per_pair_and_direction():
    """Three agents: pair (1, 2) pinned along the second axis, the others inactive."""
    ctx = ctx_of(3)
    collision.add_collision(ctx)
    u0, u1, rhs = np.zeros(3), np.zeros(3), np.full(3, -1.0)
    u1[2], rhs[2] = 1.0, 0.25  # pairs (0,1), (0,2), (1,2): row 2 is (1, 2)
    set_params(ctx, col_u_0=u0, col_u_1=u1, col_rhs=rhs)
    assert solve(ctx, ctx.dx[1, 1] - ctx.dx[2, 1]) == pytest.approx(0.25, abs=1e-7)
    assert solve(ctx, ctx.dx[0, 1] - ctx.dx[1, 1]) == pytest.approx(-2.0, abs=1e-7)  # a free pair
    assert solve(ctx, ctx.dx[0, 1] - ctx.dx[2, 1]) == pytest.approx(-1.75, abs=1e-7)  # dx_2 <= dx_1 - 0.25


@pytest.mark.parametrize("w_sep,want", [(0.0, -2.0), (0.5, -2.0 + 0.5 * 2.1), (3.0, 0.1)])
def test_collision_soft_row_pushes_with_its_weight(w_sep, want):
    """min u.D + w_sep s, u.D + s >= 0.1, u.D >= -2: the slack is worth it only at w_sep < 1."""
    ctx = ctx_of(2)
    collision.add_collision(ctx)
    set_params(ctx, col_u_0=np.array([1.0]), col_u_1=np.array([0.0]), col_rhs=np.array([-2.0]),
               col_push=np.array([0.1]), w_sep=w_sep)
    value = solve(ctx, ctx.dx[0, 0] - ctx.dx[1, 0])
    assert value == pytest.approx(want if w_sep < 1 else 0.1, abs=1e-6)


def test_collision_neutral_push_and_one_agent():
    ctx = ctx_of(2)
    collision.add_collision(ctx)
    assert ctx.neutral["col_push"].tolist() == [-1.0] and ctx.neutral["w_sep"] == 0.0
    assert ctx.params["w_sep"].is_nonneg()
    one = ctx_of(1)
    collision.add_collision(one)
    assert one.constraints == [] and one.penalties == [] and one.params == {}


# ----------------------------------------------------------------------------- k-coverage


@pytest.mark.parametrize("leaves", [[0.3], [0.2, 0.5], [0.1, 0.4, 0.4, 0.9]])
def test_star_laplacian_expr_is_the_star(leaves):
    leaf = np.array(leaves)
    expr = kcoverage.star_laplacian_expr(cp.Constant(leaf))
    np.testing.assert_allclose(expr.value, graph.star_laplacian(leaf), rtol=0, atol=1e-15)


@pytest.mark.parametrize("n,ks", [(3, (2,)), (4, (2, 3)), (4, (1, 4)), (5, (3, 2))])
def test_combinations_bound_is_the_smallest_star_lambda2(n, ks):
    """max bound s.t. lambda2(L_{V_j}) >= bound for every j: min_j lambda2 of the combination star."""
    rng = np.random.default_rng(n + sum(ks))
    w_at = rng.uniform(0.05, 1.0, (n, len(ks)))
    ctx = ctx_of(n, len(ks))
    bound = cp.Variable()
    kcoverage.add_combinations(ctx, cp.Constant(w_at), ks, bound)
    prob = cp.Problem(cp.Maximize(bound), ctx.constraints)
    prob.solve(solver=cp.CLARABEL)
    want = min(graph.star_lambda2(graph.combination_matrix(n, k) @ w_at[:, j]) for j, k in enumerate(ks))
    assert prob.value == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("n,ks", [(3, (1,)), (4, (2, 3)), (5, (5, 1, 3))])
def test_smallest_combination_weights_are_the_mean_of_the_smallest(n, ks):
    rng = np.random.default_rng(7 + n)
    w_at = rng.uniform(0.0, 1.0, (n, len(ks)))
    got = kcoverage.smallest_combination_weights(ctx_of(n, len(ks)), cp.Constant(w_at), ks).value
    for j, k in enumerate(ks):
        size = n - k + 1
        assert got[j] == pytest.approx(np.sort(w_at[:, j])[:size].mean(), rel=1e-12)
        assert got[j] == pytest.approx(graph.smallest_combination_weight(w_at[:, j], k), rel=1e-12)


# ----------------------------------------------------------------------------- caps


def test_link_cap_is_the_exact_cone():
    """max (dx_0 - dx_1) . p/|p| with ||p + D|| <= cap: cap - |p|; an uncapped pair is free."""
    ctx = ctx_of(3)
    caps.add_link_caps(ctx)
    p = np.zeros((3, 2))
    p[0] = [0.3, 0.4]  # pair (0, 1), |p| = 0.5
    cap = np.full(3, caps.FREE)
    cap[0] = 0.8
    set_params(ctx, link_p=p, link_cap=cap)
    along = (ctx.dx[0] - ctx.dx[1]) @ np.array([0.6, 0.8])
    assert -solve(ctx, -along) == pytest.approx(0.3, abs=1e-6)
    # pair (1, 2) has the neutral cap (1e3 with p = 0): only the box binds
    assert -solve(ctx, -(ctx.dx[1, 0] - ctx.dx[2, 0])) == pytest.approx(2.0, abs=1e-6)
    assert caps.FREE == 1e3 and ctx.neutral["link_cap"].tolist() == [1e3] * 3
    one = ctx_of(1)
    caps.add_link_caps(one)
    assert one.constraints == []


def test_band_caps_outer_cone_and_inner_row():
    """Agent 1, target 0 (row 1 * m + 0 with m = 2): ||p + dx_1|| <= 0.14, u . dx_1 >= -0.03."""
    n, m = 2, 2
    ctx = ctx_of(n, m)
    caps.add_band_caps(ctx)
    rows = n * m
    p, u = np.zeros((rows, 2)), np.zeros((rows, 2))
    cap, low = np.full(rows, caps.FREE), np.full(rows, -1.0)
    p[2], cap[2] = [0.1, 0.0], 0.14
    u[2], low[2] = [1.0, 0.0], -0.03
    set_params(ctx, band_p=p, band_cap=cap, band_u=u, band_low=low)
    assert -solve(ctx, -ctx.dx[1, 0]) == pytest.approx(0.04, abs=1e-6)   # out to the cap
    assert solve(ctx, ctx.dx[1, 0]) == pytest.approx(-0.03, abs=1e-6)   # in to the inner row
    assert -solve(ctx, -ctx.dx[0, 0]) == pytest.approx(1.0, abs=1e-6)   # agent 0: uncapped
    assert ctx.neutral["band_low"].tolist() == [-1.0] * rows
    assert ctx.neutral["band_cap"].tolist() == [1e3] * rows


def test_band_caps_rows_follow_their_agent():
    """Row a * m + j belongs to agent a: cap agent 0's row of target 1 only."""
    n, m = 3, 2
    ctx = ctx_of(n, m)
    caps.add_band_caps(ctx)
    rows = n * m
    p, cap = np.zeros((rows, 2)), np.full(rows, caps.FREE)
    p[1], cap[1] = [0.0, -0.1], 0.15
    set_params(ctx, band_p=p, band_cap=cap)
    assert -solve(ctx, -ctx.dx[0, 1]) == pytest.approx(0.25, abs=1e-6)
    for a in (1, 2):
        assert -solve(ctx, -ctx.dx[a, 1]) == pytest.approx(1.0, abs=1e-6)


def test_link_cap_of_two_agents_and_pairs_beyond_the_team_size():
    """n = 2: the one pair is capped; n = 4: 6 pairs (more pairs than agents), the last capped."""
    ctx = ctx_of(2)
    caps.add_link_caps(ctx)
    set_params(ctx, link_p=np.array([[0.5, 0.0]]), link_cap=np.array([0.6]))
    assert -solve(ctx, -(ctx.dx[0, 0] - ctx.dx[1, 0])) == pytest.approx(0.1, abs=1e-6)
    ctx = ctx_of(4)
    caps.add_link_caps(ctx)
    p, cap = np.zeros((6, 2)), np.full(6, caps.FREE)
    p[5], cap[5] = [0.0, 0.3], 0.5  # pair (2, 3)
    set_params(ctx, link_p=p, link_cap=cap)
    assert -solve(ctx, -(ctx.dx[2, 1] - ctx.dx[3, 1])) == pytest.approx(0.2, abs=1e-6)
    assert ctx.params["link_p"].shape == (6, 2) and ctx.params["link_cap"].shape == (6,)


def test_neutral_caps_are_centred_cones_of_radius_free():
    """With the neutral values only a step of FREE = 1e3 meets a cone: offsets 0, inner rows 0 >= -1."""
    big = 700.0  # |dx_ik| <= 700: a relative step up to 1400 per axis reaches the neutral radius
    ctx = ctx_of(2)
    caps.add_link_caps(ctx)
    set_params(ctx)
    assert -solve(ctx, -(ctx.dx[0, 0] - ctx.dx[1, 0] + ctx.dx[0, 1] - ctx.dx[1, 1]), big) == \
        pytest.approx(1e3 * 2 ** 0.5, rel=1e-6)  # along the diagonal: the cone of radius 1e3 about 0
    band = ctx_of(1, 1)
    caps.add_band_caps(band)
    set_params(band)
    assert -solve(band, -(band.dx[0, 0] + band.dx[0, 1]), 800.0) == pytest.approx(1e3 * 2 ** 0.5, rel=1e-6)
    assert solve(band, band.dx[0, 0] + band.dx[0, 1]) == pytest.approx(-2.0, abs=1e-6)  # no inner row: the box


def test_band_cap_is_the_euclidean_cone():
    """p = (0.06, 0.08) (|p| = 0.1), cap 0.14: along p the step reaches 0.04, along the other diagonal
    the circle (not a diamond or a square)."""
    ctx = ctx_of(1, 1)
    caps.add_band_caps(ctx)
    set_params(ctx, band_p=np.array([[0.06, 0.08]]), band_cap=np.array([0.14]))
    assert -solve(ctx, -(0.6 * ctx.dx[0, 0] + 0.8 * ctx.dx[0, 1])) == pytest.approx(0.04, abs=1e-6)
    # max dx_x: the circle of radius 0.14 about -p: 0.14 - 0.06
    assert -solve(ctx, -ctx.dx[0, 0]) == pytest.approx(0.08, abs=1e-6)
