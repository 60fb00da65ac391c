"""solve_socp_fast against Clarabel (cvxpy) on random and degenerate instances of eq. 20."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator.formulation.socp_reference import SocpProblem, solve_socp_cvxpy, solve_socp_cvxpy_rebuild
from coordinator.solvers.socp_fast import (
    FastSocpResult,
    solve_socp_fast,
)

def primal_value(f, G, dx):
    """s(dx) = min_j (1/n) sum_i (f_ij + G_ij . dx_i), evaluated directly."""
    return float(np.min((f.sum(axis=0) + np.einsum("ijd,id->j", G, dx)) / f.shape[0]))


TIGHT = dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
KINDS = ("random", "zero_grad", "identical", "rho_zero", "m1", "kink", "twin_targets", "mixed")


def make_instance(rng, kind):
    """One random instance (f, G, rho) of the given kind; n in 1..300, m in 1..6, d in 2..3."""
    n, m, d = int(rng.integers(1, 301)), int(rng.integers(1, 7)), int(rng.integers(2, 4))
    if kind == "m1":
        m = 1
    if kind == "kink":  # few agents pulled opposite ways: best steps interior (u_i = 0)
        n, m = int(rng.integers(1, 6)), int(rng.integers(2, 7))
    f = rng.uniform(0.0, 1.0, (n, m))
    G = rng.normal(size=(n, m, d)) * rng.uniform(0.1, 10.0)
    rho = rng.uniform(0.0, 0.1, n)
    if kind in ("zero_grad", "mixed"):
        G[rng.random(n) < 0.3] = 0.0
    if kind in ("identical", "mixed"):
        G[rng.random(n) < 0.5] = G[0]
    if kind in ("rho_zero", "mixed"):
        rho[rng.random(n) < 0.3] = 0.0
    if kind == "kink":
        f[:] = f[:, :1]
        G[:, 1] = -G[:, 0] * rng.uniform(0.5, 2.0)
    if kind == "twin_targets" and m >= 2:
        f[:, 1], G[:, 1] = f[:, 0], G[:, 0]
    return f, G, rho


def instances(count, seed=20):
    rng = np.random.default_rng(seed)
    return [(KINDS[t % len(KINDS)],) + make_instance(rng, KINDS[t % len(KINDS)])
            for t in range(count)]


def check_against_reference(f, G, rho, fast, ref):
    n = f.shape[0]
    assert fast.status == ref.status == "optimal"
    assert abs(fast.s - ref.s) <= 1e-6 * max(1.0, abs(ref.s))
    norms = np.linalg.norm(fast.dx, axis=1)
    assert np.all(norms <= rho + 1e-9)
    assert abs(primal_value(f, G, fast.dx) - fast.s) <= 1e-9
    assert fast.gap <= 1e-8
    assert np.all(fast.lam >= 0) and abs(fast.lam.sum() - 1.0) <= 1e-12
    # where u_i = G_i^T lam is clearly nonzero the optimal dx_i is unique: rho_i u_i / |u_i|
    u = np.einsum("ijd,j->id", G, fast.lam)
    scale = np.linalg.norm(G.reshape(n, -1), axis=1)
    unique = (np.linalg.norm(u, axis=1) > 0.05 * scale) & (rho > 0)
    assert np.all(np.abs(fast.dx[unique] - ref.dx[unique]) <= 1e-5)
    return bool(unique.all() and (rho > 0).all())


def test_matches_clarabel_on_200_instances():
    unique_count = 0
    for kind, f, G, rho in instances(200):
        fast = solve_socp_fast(f, G, rho)
        ref = solve_socp_cvxpy_rebuild(f, G, rho, **TIGHT)
        unique_count += check_against_reference(f, G, rho, fast, ref)
    assert unique_count >= 40  # the dx comparison covered many fully unique instances


def one_target_instance(rng, n, m, d):
    """Every agent pulls on one target (the planner's usual case with the band cutoff); some
    agents pull on none, some have rho = 0, one pull is a far Gaussian tail (1e-40)."""
    own = rng.integers(0, m, n)
    f = rng.uniform(0.0, 1.0, (n, m)) * (np.arange(m) == own[:, None])
    G = rng.normal(size=(n, m, d)) * (np.arange(m) == own[:, None])[..., None]
    G[rng.random(n) < 0.2] = 0.0
    G[0, own[0]] *= 1e-40
    rho = rng.uniform(0.0, 0.1, n) * (rng.random(n) > 0.1)
    return f, G, rho


def test_one_target_per_agent_matches_clarabel():
    """The closed-form path (every agent pulls on one target): value to 1e-6 against Clarabel,
    each moving agent goes all the way along its pull, gap and feasibility certified."""
    rng = np.random.default_rng(21)
    for trial in range(30):
        n, m, d = int(rng.integers(2, 200)), int(rng.integers(2, 6)), int(rng.integers(2, 4))
        f, G, rho = one_target_instance(rng, n, m, d)
        fast = solve_socp_fast(f, G, rho)
        ref = solve_socp_cvxpy_rebuild(f, G, rho, **TIGHT)
        assert fast.status == ref.status == "optimal"
        assert abs(fast.s - ref.s) <= 1e-6 * max(1.0, abs(ref.s)), trial
        assert abs(primal_value(f, G, fast.dx) - fast.s) <= 1e-9 and fast.gap <= 1e-9
        assert np.all(np.linalg.norm(fast.dx, axis=1) <= rho + 1e-12)
        pull = np.linalg.norm(G.sum(axis=1), axis=1) * rho
        moving = pull > 1e-30
        expect = rho[moving, None] * G.sum(axis=1)[moving] / np.linalg.norm(G.sum(axis=1)[moving], axis=1)[:, None]
        np.testing.assert_allclose(fast.dx[moving], expect, atol=1e-12)
        assert np.all(fast.dx[~moving] == 0.0)
        assert fast.lam.sum() == 1.0 and fast.lam.max() == 1.0


def test_kinked_agents_interior_steps():
    """One agent between opposite pulls (u = 0 at the optimum): it should not move."""
    f = np.array([[0.5, 0.5]])
    G = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    res = solve_socp_fast(f, G, np.array([0.1]))
    assert res.status == "optimal" and abs(res.s - 0.5) <= 1e-9
    assert np.linalg.norm(res.dx) <= 1e-6
    ring = np.array([[np.cos(a), np.sin(a)] for a in (0.0, 2.1, 4.2)])
    res = solve_socp_fast(np.full((1, 3), 0.3), ring[None], np.array([0.05]))
    assert abs(res.s - 0.3) <= 1e-9 and np.linalg.norm(res.dx) <= 1e-6


def test_m1_closed_form():
    rng = np.random.default_rng(3)
    f, G, rho = rng.uniform(size=(40, 1)), rng.normal(size=(40, 1, 2)), rng.uniform(0, 0.1, 40)
    res = solve_socp_fast(f, G, rho)
    expect = (f.sum() + (rho * np.linalg.norm(G[:, 0], axis=1)).sum()) / 40
    assert res.iterations == 0 and abs(res.s - expect) <= 1e-12


def test_no_movable_agent():
    f = np.array([[0.2, 0.7], [0.4, 0.1]])
    res = solve_socp_fast(f, np.zeros((2, 2, 3)), np.array([0.1, 0.0]))
    assert res.status == "optimal" and np.all(res.dx == 0) and abs(res.s - 0.3) <= 1e-15


@pytest.mark.parametrize("n", [1000, 10000])
def test_large_teams_certified(n):
    rng = np.random.default_rng(n)
    f, G, rho = rng.uniform(size=(n, 3)), rng.normal(size=(n, 3, 2)), rng.uniform(0, 0.1, n)
    res = solve_socp_fast(f, G, rho)
    assert res.gap <= 1e-9 and abs(primal_value(f, G, res.dx) - res.s) <= 1e-9
    if n == 1000:
        assert abs(res.s - solve_socp_cvxpy(f, G, rho, **TIGHT).s) <= 1e-6


def test_infeasible_with_enforce_is_reported():
    rng = np.random.default_rng(5)
    f, G, rho = rng.uniform(size=(30, 3)), rng.normal(size=(30, 3, 2)), rng.uniform(0, 0.1, 30)
    free = solve_socp_fast(f, G, rho)
    high = solve_socp_fast(f, G, rho, margin=free.s + 1e-3, enforce=True)
    assert high.status == "infeasible" and abs(high.s - free.s) <= 1e-12
    assert solve_socp_cvxpy(f, G, rho, margin=free.s + 1e-3, enforce=True).status == "infeasible"
    low = solve_socp_fast(f, G, rho, margin=free.s - 1e-3, enforce=True)
    ref = solve_socp_cvxpy(f, G, rho, margin=free.s - 1e-3, enforce=True, **TIGHT)
    assert low.status == ref.status == "optimal" and abs(low.s - ref.s) <= 1e-6
    assert solve_socp_fast(f, G, rho, margin=free.s + 1e-3).status == "optimal"


@pytest.mark.parametrize("arg", ["f", "G", "rho", "margin"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_names_the_argument(arg, bad):
    kw = dict(f=np.full((3, 2), 0.5), G=np.ones((3, 2, 2)), rho=np.full(3, 0.1), margin=0.0)
    if arg == "margin":
        kw["margin"] = bad
    else:
        kw[arg] = kw[arg].copy()
        kw[arg].flat[1] = bad
    with pytest.raises(ValueError, match=arg):
        solve_socp_fast(**kw)


def test_bad_shapes_and_radii_raise():
    f, G, rho = np.full((3, 2), 0.5), np.ones((3, 2, 2)), np.full(3, 0.1)
    for args, name in (((f[0], G, rho), "f"), ((f, G[:2], rho), "G"), ((f, G, rho[:2]), "rho"),
                       ((f, G, -rho), "rho")):
        with pytest.raises(ValueError, match=name):
            solve_socp_fast(*args)


def test_dpp_problem_reused_across_data():
    rng = np.random.default_rng(9)
    prob = SocpProblem(20, 3, 2)
    for _ in range(3):
        f, G, rho = rng.uniform(size=(20, 3)), rng.normal(size=(20, 3, 2)), rng.uniform(0, .1, 20)
        res = prob.solve(f, G, rho, **TIGHT)
        assert isinstance(res, FastSocpResult) and res.status == "optimal"
        assert abs(res.s - solve_socp_fast(f, G, rho).s) <= 1e-6


def test_stalled_newton_hands_over_early():
    """Three steps of a 100-agent run (tests/data/socp_stalls.npz, recorded from the runtime
    benchmark's scenario in lockstep) where the active-set Newton reaches a vertex next to a
    near-kink optimum and crawls: it must give up within _STALL_STEPS of its best gap instead of
    running to _NEWTON_STEPS (it ran the full 40 steps twice per solve, ~60 ms), and the
    interior point it hands over to must still reach Clarabel's optimum."""
    import pathlib

    from coordinator.solvers import socp_fast

    data = np.load(pathlib.Path(__file__).parent / "data" / "socp_stalls.npz")
    steps = []
    newton = socp_fast._newton

    def counted(*args, **kwargs):
        out = newton(*args, **kwargs)
        steps.append(out[1])
        return out

    socp_fast._newton = counted
    try:
        for j, margin in enumerate(data["margin"]):
            f, G, rho = data[f"f_{j}"], data[f"G_{j}"], data[f"rho_{j}"]
            steps.clear()
            fast = solve_socp_fast(f, G, rho, margin=float(margin), enforce=True)
            assert steps and max(steps) < socp_fast._NEWTON_STEPS, (j, steps)
            ref = solve_socp_cvxpy_rebuild(f, G, rho, margin=float(margin), enforce=True, **TIGHT)
            check_against_reference(f, G, rho, fast, ref)
    finally:
        socp_fast._newton = newton
