"""The backstops and certificates on their own (issue #18), where the planner's
verify-and-backtrack would otherwise hide a weakened check:

- the exact separation check at its edge (0.995 d_min refused, d_min accepted);
- the collision rows' pair selection against a brute-force O(n^2) reference of the pairs
  that can meet within one step (dist <= d_min + rho_i + rho_j, rho = speed * dt);
- the SOCP's reported duality gap recomputed from the dual function Phi(lam)/n, not only
  bounded (`gap <= 1e-8` holds for a gap reported as 0 too);
- the SDP interior point's exit criterion (optimal only when primal AND dual residuals and
  the gap are small) as a unit test, and the answer checked in the cone directly (h - G x)
  with the gap tolerances switched off.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from coordinator import graph, step_rows
from coordinator.config import CollisionConfig, PlannerConfig, SensingConfig
from coordinator.solvers import sdp_ipm, socp_fast
from coordinator.solvers.outcome import OFF
from coordinator.solvers.socp_fast import solve_socp_fast

# ----------------------------------------------------------------------------- separation

D_MIN = 0.05


def _sep_config(formulation: str = "socp") -> PlannerConfig:
    return PlannerConfig(dim=2, formulation=formulation, sensing=SensingConfig(),
                         collision=CollisionConfig(D_MIN))


def _pair_at(distance: float, n: int = 2) -> np.ndarray:
    """n agents on a line, the first two `distance` apart, the others far away."""
    agents = np.zeros((n, 2))
    agents[1, 0] = distance
    agents[2:, 1] = 10.0 + np.arange(n - 2)
    return agents


TARGETS = np.array([[0.0, 0.1]])


@pytest.mark.parametrize("n", [2, 5, graph.PAIRWISE_MAX + 6])  # all pairs and the k-d tree
@pytest.mark.parametrize("factor,holds", [(1.0, True), (1.0 + 1e-12, True), (1.0 - 1e-12, True),
                                          (0.9999, False), (0.999, False), (0.995, False),
                                          (0.99, False), (0.5, False), (0.0, False)])
def test_separation_check_at_its_edge(n, factor, holds):
    """d_min (and d_min less rounding) is separated, 0.995 d_min and anything below is not."""
    out = graph.assess(_sep_config(), _pair_at(factor * D_MIN, n), TARGETS)
    assert out.min_distance == pytest.approx(factor * D_MIN, abs=1e-15)
    assert out.separation is holds
    assert out.guarantees()["separation"] is holds


def test_separation_unset_without_collision_and_one_agent_is_separated():
    cfg = PlannerConfig(dim=2, formulation="socp", sensing=SensingConfig())
    assert graph.assess(cfg, _pair_at(0.0), TARGETS).separation is None
    assert "separation" not in graph.assess(cfg, _pair_at(0.0), TARGETS).guarantees()
    assert graph.assess(_sep_config(), np.zeros((1, 2)), TARGETS).separation is True


# ----------------------------------------------------------------------------- collision rows


def _brute_meeting_pairs(x: np.ndarray, rho: np.ndarray, d_min: float) -> set[tuple[int, int]]:
    """Every pair i < j that can come within d_min in one step: ||x_i - x_j|| <= d_min + rho_i + rho_j."""
    return {(i, j) for i, j in itertools.combinations(range(x.shape[0]), 2)
            if np.linalg.norm(x[i] - x[j]) <= d_min + rho[i] + rho[j]}


@pytest.mark.parametrize("seed", range(12))
def test_collision_rows_cover_every_pair_that_can_meet(seed):
    """Random teams (2-D and 3-D), speeds differing by up to 100x: the rows' pairs are exactly
    the brute-force pairs, with u = p / |p| and rhs = min(d_min, |p|) - |p|."""
    rng = np.random.default_rng(seed)
    n, d = int(rng.integers(2, 60)), int(rng.integers(2, 4))
    x = rng.uniform(0.0, 1.0, (n, d))
    speeds = rng.uniform(0.01, 1.0, n) * (rng.random(n) < 0.9)  # some agents hold (speed 0)
    dt = float(rng.uniform(0.05, 0.3))
    rho, d_min = speeds * dt, float(rng.uniform(0.01, 0.1))
    rows = step_rows.collision_rows(x, rho, d_min, push=bool(seed % 2))
    got = set(zip(rows.i.tolist(), rows.j.tolist()))
    want = _brute_meeting_pairs(x, rho, d_min)
    assert got == want
    assert len(rows.i) == len(got)  # no pair twice
    p = x[rows.i] - x[rows.j]
    dist = np.linalg.norm(p, axis=1)
    np.testing.assert_allclose(rows.u, p / dist[:, None], rtol=1e-12)
    np.testing.assert_allclose(rows.rhs, np.minimum(d_min, dist) - dist, atol=1e-15)


def test_collision_rows_pair_selection_edges():
    """Exact distances on a line: a pair at d_min + rho_i + rho_j can meet (row), a hair
    farther cannot; the pair's two own radii count, not twice the smaller or the larger one
    alone; a pair closer than d_min gets rhs 0 and, when pushing, a soft row of d_min - dist."""
    d_min = 1.0
    rho = np.array([0.5, 0.25, 0.0, 0.0])
    x = np.array([[0.0, 0.0], [1.75, 0.0], [1.75 + 1.0 + 0.25 + 1e-9, 0.0], [-0.75, 0.0]])
    # pairs: (0, 1) at 1.75 = d_min + .5 + .25 (meets); (1, 2) just beyond 1.25; (0, 3) at 0.75 < d_min
    rows = step_rows.collision_rows(x, rho, d_min, push=True)
    got = {(i, j): k for k, (i, j) in enumerate(zip(rows.i.tolist(), rows.j.tolist()))}
    assert set(got) == {(0, 1), (0, 3)} == _brute_meeting_pairs(x, rho, d_min)
    assert rows.rhs[got[(0, 1)]] == -0.75 and rows.rhs[got[(0, 3)]] == 0.0  # d_min - dist below 0; 0: no closer
    assert rows.push[got[(0, 3)]] == pytest.approx(0.25) and rows.push[got[(0, 1)]] == OFF
    assert rows.w_sep == pytest.approx(10.0 / d_min)
    # one agent fast, one still: 1.5 = d_min + 0.5 + 0 meets; a pair of two still agents 1.0 apart meets
    x2 = np.array([[0.0, 0.0], [1.5, 0.0], [1.5, 1.0]])
    rho2 = np.array([0.5, 0.0, 0.0])
    rows2 = step_rows.collision_rows(x2, rho2, d_min, push=False)
    assert set(zip(rows2.i.tolist(), rows2.j.tolist())) == {(0, 1), (1, 2)} == _brute_meeting_pairs(x2, rho2, d_min)
    assert rows2.push is None and rows2.w_sep == 0.0


def test_coincident_agents_get_a_unit_direction():
    x = np.zeros((3, 2))
    rows = step_rows.collision_rows(x, np.full(3, 0.1), 0.5, push=True)
    assert len(rows.i) == 3
    np.testing.assert_allclose(np.linalg.norm(rows.u, axis=1), 1.0)
    np.testing.assert_allclose(rows.push, 0.5)


# ----------------------------------------------------------------------------- SOCP gap


def _dual_function(f, G, rho, lam) -> float:
    """Phi(lam) / n = (sum_j lam_j sum_i f_ij + sum_i rho_i |sum_j lam_j G_ij|) / n, from the
    problem data alone: an upper bound on the optimum for every lam in the simplex."""
    n = f.shape[0]
    u = np.einsum("ijd,j->id", G, lam)
    return float(f.sum(axis=0) @ lam + rho @ np.linalg.norm(u, axis=1)) / n


def _primal_value(f, G, dx) -> float:
    return float(np.min((f.sum(axis=0) + np.einsum("ijd,id->j", G, dx)) / f.shape[0]))


def _instance(rng, n, m, d):
    return rng.uniform(0, 1, (n, m)), rng.normal(size=(n, m, d)), rng.uniform(0.0, 0.1, n)


@pytest.mark.parametrize("seed", range(6))
def test_socp_certificate_is_the_dual_function_less_the_primal_value(seed):
    """_finish at lam on the simplex that is NOT optimal: its gap is Phi(lam)/n - s(dx(lam)),
    recomputed here from f, G, rho, and clearly positive (a sign flip reports 0)."""
    rng = np.random.default_rng(seed)
    n, m, d = int(rng.integers(3, 30)), int(rng.integers(2, 6)), int(rng.integers(2, 4))
    f, G, rho = _instance(rng, n, m, d)
    keep, Gc, _, _ = socp_fast._prepare(G, rho)
    F = f.sum(axis=0)
    for lam in (np.full(m, 1.0 / m), rng.dirichlet(np.ones(m)), np.eye(m)[int(rng.integers(m))]):
        dx, s, gap = socp_fast._finish(F, n, rho, keep, Gc, lam)
        assert s == pytest.approx(_primal_value(f, G, dx), abs=1e-12)
        want = _dual_function(f, G, rho, lam) - _primal_value(f, G, dx)
        assert want > 1e-6  # the instance makes the certificate matter
        assert gap == pytest.approx(want, rel=1e-9, abs=1e-13)
        assert np.all(np.linalg.norm(dx, axis=1) <= rho * (1 + 1e-12))


@pytest.mark.parametrize("seed", range(4))
def test_socp_reported_gap_bounds_the_distance_to_the_optimum(seed):
    """At the solver's answer: the gap is Phi(lam)/n - s recomputed (to rounding), s + gap is
    above the optimum the cvxpy reference finds, and the reference is above s."""
    from coordinator.formulation.socp_reference import solve_socp_cvxpy_rebuild

    rng = np.random.default_rng(100 + seed)
    for _ in range(5):
        n, m, d = int(rng.integers(2, 40)), int(rng.integers(2, 6)), int(rng.integers(2, 4))
        f, G, rho = _instance(rng, n, m, d)
        res = solve_socp_fast(f, G, rho)
        recomputed = _dual_function(f, G, rho, res.lam) - _primal_value(f, G, res.dx)
        assert res.gap >= 0.0
        assert abs(res.gap - max(recomputed, 0.0)) <= 1e-12
        ref = solve_socp_cvxpy_rebuild(f, G, rho, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
        assert res.s - 1e-8 <= ref.s <= res.s + res.gap + 1e-8


def test_a_large_gap_sends_the_solve_to_the_interior_point(monkeypatch):
    """The fallback is decided by the reported gap: when the active-set path hands back a
    non-optimal lam, the gap it reports must be large and the interior point must run."""
    rng = np.random.default_rng(7)
    f, G, rho = _instance(rng, 12, 4, 2)
    calls = []
    real_interior = socp_fast._interior

    def bad_faces(Gc, pull, count, F, gap_tol):
        return np.full(F.shape[0], 1.0 / F.shape[0]), None, 1  # uniform lam: far from optimal

    def spy(*args):
        calls.append(1)
        return real_interior(*args)

    monkeypatch.setattr(socp_fast, "_faces", bad_faces)
    monkeypatch.setattr(socp_fast, "_interior", spy)
    res = solve_socp_fast(f, G, rho)
    assert calls, "a non-optimal answer was taken without the interior point"
    assert res.gap <= 1e-9
    assert abs(res.gap - max(_dual_function(f, G, rho, res.lam) - _primal_value(f, G, res.dx), 0.0)) <= 1e-12


# ----------------------------------------------------------------------------- SDP exit


def _res(pres=0.0, dres=0.0, gap=0.0, relgap=0.0, dcost=-1.0, rd=None):
    """A _Res of a linear cost (G^T z = rd - c, -h z = dcost)."""
    rd = np.zeros(3) if rd is None else rd
    return sdp_ipm._Res(rd=rd, rp=None, gap=gap, pcost=-1.0, dcost=dcost, pres=pres, dres=dres, relgap=relgap,
                        gtz=rd - B_STUB.c, hz=dcost)


B_STUB = SimpleNamespace(c=np.array([0.0, 0.0, -1.0]))
TOL = 1e-8


@pytest.mark.parametrize("kw,want", [
    ({}, "optimal"),
    ({"pres": TOL, "dres": TOL, "gap": TOL, "relgap": 1.0}, "optimal"),  # every tolerance at its edge
    ({"gap": 1.0, "relgap": TOL}, "optimal"),  # the relative gap alone
    ({"pres": 1.01 * TOL}, None),  # primal infeasible: never optimal, however small the gap
    ({"pres": 1e-3}, None),
    ({"dres": 1.01 * TOL}, None),
    ({"gap": 1.01 * TOL, "relgap": 1.01 * TOL}, None),
    ({"gap": np.nan}, "error"),
    ({"pres": np.inf}, "error"),
    ({"dres": np.nan}, "error"),
])
def test_sdp_exit_criterion(kw, want):
    assert sdp_ipm._verdict(B_STUB, _res(**kw), TOL, TOL, TOL) == want


def test_sdp_infeasibility_certificate_edge():
    """dcost > 0 and |G^T z| <= feastol * dcost: infeasible; a residual above it: iterate on."""
    big = {"pres": 1.0, "gap": 1.0, "relgap": 1.0, "dcost": 2.0}
    on_edge = B_STUB.c + np.array([0.0, TOL * 2.0, 0.0])  # |rd - c| = feastol * dcost
    assert sdp_ipm._verdict(B_STUB, _res(rd=on_edge, **big), TOL, TOL, TOL) == "infeasible"
    beyond = B_STUB.c + np.array([0.0, TOL * 2.0 * 1.01, 0.0])
    assert sdp_ipm._verdict(B_STUB, _res(rd=beyond, **big), TOL, TOL, TOL) is None
    assert sdp_ipm._verdict(B_STUB, _res(rd=B_STUB.c, **{**big, "dcost": 0.0}), TOL, TOL, TOL) is None


def _cone_violation(B, x) -> float:
    """How far h - G x is outside the cone R+ x Q x S+ (0: inside), relative to max(1, |h|)."""
    h = sdp_ipm._h(B)
    gx = sdp_ipm._g(B, x)
    s = sdp_ipm._comb(h, 1.0, gx, -1.0)
    worst = [0.0]
    if s.l.size:
        worst.append(float(-s.l.min()))
    if s.q.shape[0]:
        worst.append(float(np.max(np.linalg.norm(s.q[:, 1:], axis=1) - s.q[:, 0])))
    worst += [float(-np.linalg.eigvalsh(0.5 * (m + m.T))[0]) for m in s.s]
    return max(worst) / max(1.0, np.sqrt(sdp_ipm._dot(h, h)))


@pytest.mark.parametrize("seed", [3, 4])
def test_sdp_answer_is_primal_feasible_even_when_the_gap_test_is_switched_off(seed):
    """With abstol = reltol = inf only the residuals can stop the interior point: its answer
    must still lie in the cone (checked here from h - G x, not from the solver's residual).
    (On these instances the dual residual is the last to fall, so a missing primal check is
    caught by test_sdp_exit_criterion, not here: this is the independent recomputation.)"""
    from test_sdp_ipm_full import combo_step

    from coordinator.solvers.sdp_rows import blocks_from_data

    shape, data = combo_step(np.random.default_rng(seed), True, "hard", "off", False, 2)
    B = blocks_from_data(shape, data)
    x, status, its = sdp_ipm.solve(B, abstol=np.inf, reltol=np.inf)
    assert status == "optimal" and its >= 1
    assert _cone_violation(B, x) <= 1e-7
    x, status, _ = sdp_ipm.solve(B)
    assert status == "optimal" and _cone_violation(B, x) <= 1e-7


def test_pairs_within_edges():
    """Empty teams, no pair in range, exactly one pair, radius 0: (i, j, dist) of length 0 or
    the pair, with int64 indices."""
    from coordinator.solvers.pairs import meeting_pairs, pairs_within

    def check_empty(out):
        i, j, dist = out
        assert i.shape == j.shape == dist.shape == (0,) and i.dtype == j.dtype == np.int64

    check_empty(pairs_within(np.zeros((0, 2)), 1.0))
    check_empty(pairs_within(np.zeros((1, 2)), 1.0))
    check_empty(pairs_within(np.array([[0.0, 0.0], [5.0, 0.0]]), 1.0))  # no pair in range
    check_empty(pairs_within(np.zeros((3, 2)), 0.0))  # radius 0: nothing, even for coincident agents
    check_empty(pairs_within(np.zeros((3, 2)), -1.0))
    i, j, dist = pairs_within(np.array([[0.0, 0.0], [0.5, 0.0], [5.0, 0.0]]), 1.0)  # exactly one pair
    assert (i.tolist(), j.tolist(), dist.tolist()) == ([0], [1], [0.5]) and i.dtype == np.int64
    i, j, dist = pairs_within(np.array([[0.0, 0.0], [0.0, 0.3]]), 1.0)  # two agents
    assert (i.tolist(), j.tolist(), dist.tolist()) == ([0], [1], [0.3])
    check_empty(meeting_pairs(np.zeros((0, 2)), np.zeros(0), 0.1))
    i, j, dist = meeting_pairs(np.array([[0.0, 0.0], [0.15, 0.0]]), np.array([0.03, 0.02]), 0.1)
    assert (i.tolist(), j.tolist()) == ([0], [1])  # 0.15 = 0.1 + 0.03 + 0.02


@pytest.mark.parametrize("scale", [1e-3, 0.7, 5.0, 100.0])
def test_collision_rows_at_every_scale_of_reach(scale):
    """Steps far longer (or shorter) than d_min: the pairs are still exactly the brute-force ones."""
    rng = np.random.default_rng(int(scale * 1000))
    n = 40
    x = rng.uniform(0.0, 10.0 * scale, (n, 2))
    rho = rng.uniform(0.0, scale, n)
    rows = step_rows.collision_rows(x, rho, 0.05, push=False)
    assert set(zip(rows.i.tolist(), rows.j.tolist())) == _brute_meeting_pairs(x, rho, 0.05)


@pytest.mark.parametrize("d", [2, 3])
def test_coincident_agents_directions_are_the_documented_circle(d):
    """Agent a of n on one point sits, for its direction, at angle 2 pi a / n on a circle in
    the first two axes: pair (i, j) gets the unit vector from j's point to i's, so the one
    motion 'everybody out along its circle point' separates every pair at once."""
    n = 4
    x = np.zeros((n, d))
    rows = step_rows.collision_rows(x, np.full(n, 0.1), 0.5, push=False)
    ang = 2 * np.pi * np.arange(n) / n
    ring = np.zeros((n, d))
    ring[:, 0], ring[:, 1] = np.cos(ang), np.sin(ang)
    want = ring[rows.i] - ring[rows.j]
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    np.testing.assert_allclose(rows.u, want, atol=1e-12)
    out = np.einsum("pd,pd->p", rows.u, ring[rows.i] - ring[rows.j])
    assert np.all(out > 0.5)
    if d == 3:
        assert np.all(rows.u[:, 2] == 0.0)


def test_soft_rows_only_below_d_min_and_their_weight():
    x = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.3]])  # (0, 1) at exactly d_min, (0, 2) below it
    rows = step_rows.collision_rows(x, np.full(3, 0.1), 0.5, push=True)
    got = {(i, j): k for k, (i, j) in enumerate(zip(rows.i.tolist(), rows.j.tolist()))}
    assert rows.push[got[(0, 1)]] == OFF and rows.push[got[(0, 2)]] == pytest.approx(0.2)
    assert rows.w_sep == pytest.approx(20.0)  # 10 / d_min


@pytest.mark.parametrize("scale", [0.05, 1.0, 30.0])  # |u_i| below and above 1
def test_socp_finish_steps_are_the_best_response_to_lam(scale):
    """_finish at any lam: dx_i = rho_i u_i / |u_i| with u_i = rho_i G_i^T lam (0 where u_i = 0),
    recomputed here; its s and gap follow from that step."""
    rng = np.random.default_rng(int(scale * 100))
    n, m, d = 9, 3, 2
    f, G, rho = _instance(rng, n, m, d)
    G *= scale
    rho[0] = 0.0
    keep, Gc, _, _ = socp_fast._prepare(G, rho)
    lam = rng.dirichlet(np.ones(m))
    dx, s, gap = socp_fast._finish(f.sum(axis=0), n, rho, keep, Gc, lam)
    u = np.einsum("ijd,j->id", G, lam)
    want = rho[:, None] * u / np.linalg.norm(u, axis=1, keepdims=True)
    np.testing.assert_allclose(dx, want, rtol=1e-10, atol=1e-15)
    assert s == pytest.approx(_primal_value(f, G, dx), rel=1e-12)
    assert gap == pytest.approx(_dual_function(f, G, rho, lam) - s, rel=1e-9, abs=1e-13)


@pytest.mark.parametrize("seed", range(4))
def test_socp_one_target_per_agent_certificate(seed):
    """Every agent pulls on one target (the closed form, _single): the optimum against cvxpy,
    each moving agent all the way along its pull, the gap recomputed from the dual function."""
    from coordinator.formulation.socp_reference import solve_socp_cvxpy_rebuild

    rng = np.random.default_rng(200 + seed)
    n, m, d = int(rng.integers(3, 30)), int(rng.integers(2, 5)), 2
    own = np.arange(n) % m
    mask = np.arange(m) == own[:, None]
    f = rng.uniform(0.0, 1.0, (n, m)) * mask
    G = rng.normal(size=(n, m, d)) * mask[..., None] * [0.05, 3.0, 100.0, 1000.0][seed]
    rho = rng.uniform(0.01, 0.1, n)
    res = solve_socp_fast(f, G, rho)
    ref = solve_socp_cvxpy_rebuild(f, G, rho, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert res.s == pytest.approx(ref.s, abs=1e-7) and res.s == pytest.approx(_primal_value(f, G, res.dx), abs=1e-12)
    pull = G[np.arange(n), own]
    np.testing.assert_allclose(res.dx, rho[:, None] * pull / np.linalg.norm(pull, axis=1, keepdims=True), rtol=1e-9)
    assert np.all(res.lam >= 0) and res.lam.sum() == pytest.approx(1.0)
    assert res.lam[np.argmin(_target_values := f.sum(axis=0) + np.array(
        [rho[own == j] @ np.linalg.norm(pull[own == j], axis=1) for j in range(m)]))] == 1.0
    assert abs(res.gap - max(_dual_function(f, G, rho, res.lam) - res.s, 0.0)) <= 1e-12


def test_socp_finish_agents_without_pull_hold_and_given_steps_stay_in_reach():
    """At a vertex lam = e_0 an agent pulling only on another target has u_i = 0: it holds (0,
    not NaN); a given step y of norm > 1 (the interior point's) is scaled back to the reach."""
    f = np.array([[0.5, 0.2], [0.1, 0.6]])
    G = np.zeros((2, 2, 2))
    G[0, 0] = [1.0, 0.0]
    G[1, 1] = [0.0, 2.0]  # agent 1 pulls on target 1 only
    rho = np.array([0.1, 0.2])
    keep, Gc, _, _ = socp_fast._prepare(G, rho)
    dx, s, gap = socp_fast._finish(f.sum(axis=0), 2, rho, keep, Gc, np.array([1.0, 0.0]))
    np.testing.assert_array_equal(dx[1], 0.0)
    np.testing.assert_allclose(dx[0], [0.1, 0.0])
    y = np.array([[2.0, 0.0], [0.0, 3.0]])  # (d, k): columns are agents, norms 2 and 3
    dx, s, gap = socp_fast._finish(f.sum(axis=0), 2, rho, keep, Gc, np.array([0.5, 0.5]), y)
    np.testing.assert_allclose(np.linalg.norm(dx, axis=1), rho)
