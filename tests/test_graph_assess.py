"""coordinator/graph.py's exact checks on their own (issue #18): assess() per formulation and
guarantee, the metric t is bounded by, the per-target lambda2 of the coverage graphs, the
smallest distance, the network certificate, and the edges of the closed forms -- each
against an independent computation (dense eigensolves, brute-force pairs, counts in the
band). The planner's verify-and-backtrack hides a weakened check from the planner tests;
these are what the mutation run of scripts/mutants.sh coordinator/graph.py is aimed at.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from coordinator import graph
from coordinator.config import CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig
from coordinator.step_rows import Tree, max_spanning_tree
from coordinator.weights import agent_weights, network_weights, target_band

SENSING = SensingConfig(standoff=0.1, tolerance_low=0.04, tolerance_high=0.04, gamma="paper", agent_agent=0.3)


def cfg(**kw) -> PlannerConfig:
    return PlannerConfig(dim=2, sensing=SENSING, **kw)


def eig2(lap: np.ndarray) -> float:
    return float(np.sort(np.linalg.eigvalsh(lap))[1])


def lap_of(w: np.ndarray) -> np.ndarray:
    return np.diag(w.sum(axis=1)) - w


def star_eig(leaves: np.ndarray) -> float:
    q = leaves.size
    w = np.zeros((q + 1, q + 1))
    w[:q, q] = w[q, :q] = leaves
    return eig2(lap_of(w))


def combos(col: np.ndarray, k: int) -> np.ndarray:
    n = col.size
    return np.array([col[list(c)].mean() for c in itertools.combinations(range(n), n - k + 1)])


def ring(targets: np.ndarray, per: int, radius: float = 0.1, rng=None) -> np.ndarray:
    """`per` agents on a circle of `radius` about each target (0.1: in the band)."""
    out = []
    for o in targets:
        for a in range(per):
            ang = 2 * math.pi * a / per + (0.0 if rng is None else rng.uniform(0, 0.3))
            out.append(o + radius * np.array([math.cos(ang), math.sin(ang)]))
    return np.array(out)


TARGETS = np.array([[0.0, 0.0], [1.0, 0.0]])


# ----------------------------------------------------------------------------- closed forms

def test_lambda2_small_matrices():
    assert graph.lambda2(np.zeros((1, 1))) == 0.0
    assert graph.lambda2(np.zeros((0, 0))) == 0.0
    assert graph.lambda2(lap_of(np.array([[0.0, 2.0], [2.0, 0.0]]))) == pytest.approx(4.0)
    # the symmetric part is used: an asymmetric perturbation is averaged out
    lap = lap_of(np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]]))
    skew = np.array([[0.0, 0.5, 0.0], [-0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert graph.lambda2(lap + skew) == pytest.approx(3.0)


def test_visibility_weight_matrix_layout():
    w_at = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    w_aa = np.array([[0.0, 0.7, 0.8], [0.7, 0.0, 0.9], [0.8, 0.9, 0.0]])
    w = graph.visibility_weight_matrix(w_at, w_aa)
    assert w.shape == (5, 5)
    np.testing.assert_array_equal(w[:3, :3], w_aa)
    np.testing.assert_array_equal(w[:3, 3:], w_at)
    np.testing.assert_array_equal(w[3:, :3], w_at.T)
    np.testing.assert_array_equal(w[3:, 3:], 0.0)
    np.testing.assert_allclose(graph.visibility_laplacian(w_at, w_aa), lap_of(w))


def test_star_laplacian_layout():
    lap = graph.star_laplacian(np.array([1.0, 2.0, 3.0]))
    want = lap_of(np.array([[0, 0, 0, 1], [0, 0, 0, 2], [0, 0, 0, 3], [1, 2, 3, 0]], dtype=float))
    np.testing.assert_array_equal(lap, want)


@pytest.mark.parametrize("leaves", [[0.3], [0.2, 0.2], [0.2, 0.5], [0.5, 0.2, 0.9], [0.1, 0.1, 0.4],
                                    [1e-9, 1.0, 1.0], [0.3, 0.3, 0.3, 0.3], [0.7, 0.2, 0.2, 0.9, 0.4]])
def test_star_lambda2_against_the_eigensolve(leaves):
    leaves = np.array(leaves)
    assert graph.star_lambda2(leaves) == pytest.approx(star_eig(leaves), rel=1e-12, abs=1e-15)


def test_star_lambda2_edges():
    assert graph.star_lambda2(np.array([0.0, 0.5, 0.7])) == 0.0  # a leaf cut off
    assert graph.star_lambda2(np.array([-0.1, 0.5])) == 0.0
    assert graph.star_lambda2(np.array([0.4])) == pytest.approx(0.8)  # one leaf: 2 w
    assert graph.star_lambda2(np.array([-0.4])) == 0.0
    assert graph.star_lambda2(np.array([0.5, 0.2]), np.array([0.0, 0.0])) == 0.0  # no leaves at all
    # counts: a weight held by c leaves is c leaves
    w, c = np.array([0.2, 0.5]), np.array([1.0, 3.0])
    assert graph.star_lambda2(w, c) == pytest.approx(star_eig(np.array([0.2, 0.5, 0.5, 0.5])), rel=1e-12)
    w, c = np.array([0.5, 0.2]), np.array([1.0, 2.0])  # the smallest held twice: lambda2 = it
    assert graph.star_lambda2(w, c) == pytest.approx(0.2, rel=1e-14)
    assert graph.star_lambda2(np.array([0.3]), np.array([2.0])) == pytest.approx(0.3)
    assert graph.star_lambda2(np.array([0.3]), np.array([1.0])) == pytest.approx(0.6)
    # the root to the last bit inside a narrow bracket
    w = np.array([0.3, 0.3 + 1e-12, 0.9])
    assert graph.star_lambda2(w) == pytest.approx(star_eig(w), rel=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_kcoverage_lambda2_against_the_combination_star(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 8))
    col = rng.uniform(0, 1, n) * (rng.random(n) < 0.7)  # some agents see nothing (exact 0)
    for k in range(2, n + 1):
        want = star_eig(combos(col, k)) if len(combos(col, k)) > 1 else 2 * combos(col, k)[0]
        assert graph.kcoverage_lambda2(col, k) == pytest.approx(want, rel=1e-9, abs=1e-14), (n, k)
        assert graph.smallest_combination_weight(col, k) == pytest.approx(combos(col, k).min(), rel=1e-12)


def test_kcoverage_lambda2_too_large_and_k2_with_two_agents():
    n = 70  # C(70, 68) = 2415 combinations for k = 3
    assert graph.kcoverage_lambda2(np.full(n, 0.5), 3) is None
    assert graph.kcoverage_lambda2(np.full(n, 0.5), 2) == pytest.approx(0.5)  # k = 2: the closed form
    col = np.array([0.3, 0.0])
    assert graph.kcoverage_lambda2(col, 2) == pytest.approx(star_eig(combos(col, 2)))
    assert graph.kcoverage_lambda2(np.zeros(3), 2) == 0.0


def test_combination_matrix():
    mat = graph.combination_matrix(4, 2)
    assert mat.shape == (4, 4) and not mat.flags.writeable
    np.testing.assert_allclose(mat.sum(axis=1), 1.0)
    assert {tuple(np.flatnonzero(r)) for r in mat} == set(itertools.combinations(range(4), 3))
    np.testing.assert_allclose(graph.combination_matrix(3, 3), np.eye(3))
    np.testing.assert_allclose(graph.combination_matrix(3, 1), np.full((1, 3), 1 / 3))
    for n, k in ((3, 0), (3, 4)):
        with pytest.raises(ValueError, match="^k: expected 1 <= k <= n"):
            graph.combination_matrix(n, k)
    with pytest.raises(ValueError, match="combinations exceed 2000"):
        graph.combination_matrix(20, 10)
    assert graph.combination_matrix(65, 2).shape == (65, 65)  # C(65, 64) = 65 <= 2000


# ----------------------------------------------------------------------------- metrics

def test_target_lambda2s():
    rng = np.random.default_rng(3)
    w = rng.uniform(0, 1, (5, 3))
    np.testing.assert_allclose(graph.target_lambda2s(w, (1, 1, 1)), 2 * w.mean(axis=0), rtol=1e-14)
    got = graph.target_lambda2s(w, (1, 2, 3))
    assert got[0] == pytest.approx(2 * w[:, 0].mean(), rel=1e-14)
    assert got[1] == pytest.approx(star_eig(combos(w[:, 1], 2)), rel=1e-9)
    assert got[2] == pytest.approx(star_eig(combos(w[:, 2], 3)), rel=1e-9)
    big = np.full((70, 1), 0.25)  # too many combinations: the smallest combination weight
    assert graph.target_lambda2s(big, (3,)) == (pytest.approx(0.25),)


@pytest.mark.parametrize("seed", range(4))
def test_t_metric_per_formulation(seed):
    rng = np.random.default_rng(seed)
    n, m = 5, 3
    w_at, w_aa = rng.uniform(0, 1, (n, m)), rng.uniform(0, 1, (n, n))
    w_aa = np.triu(w_aa, 1) + np.triu(w_aa, 1).T
    sdp_lam = eig2(lap_of(graph.visibility_weight_matrix(w_at, w_aa)))
    assert graph.t_metric(cfg(), w_at, w_aa) == pytest.approx(sdp_lam, rel=1e-12)
    assert graph.t_metric(cfg(formulation="socp", objective="max_min_coverage"), w_at, w_aa) == pytest.approx(
        w_at.mean(axis=0).min(), rel=1e-14)
    assert graph.t_metric(cfg(objective="max_min_coverage"), w_at, w_aa) == pytest.approx(
        w_at.mean(axis=0).min(), rel=1e-14)  # the SDP with the coverage metric
    comb = cfg(coverage=CoverageConfig(k=(2, 1, 3), method="combinations"))
    want = min(star_eig(combos(w_at[:, 0], 2)), star_eig(combos(w_at[:, 1], 1)) if False else 2 * w_at[:, 1].mean(),
               star_eig(combos(w_at[:, 2], 3)))
    assert graph.t_metric(comb, w_at, w_aa) == pytest.approx(want, rel=1e-9)
    small = cfg(coverage=CoverageConfig(k=(2, 1, 3), method="sum_smallest"))
    want = min(combos(w_at[:, 0], 2).min(), w_at[:, 1].mean(), combos(w_at[:, 2], 3).min())
    assert graph.t_metric(small, w_at, w_aa) == pytest.approx(want, rel=1e-12)


def test_visibility_reported_and_diagnostics_extra():
    sdp, socp = cfg(), cfg(formulation="socp", objective="max_min_coverage")
    limit = graph.VISIBILITY_EIG_MAX
    assert graph.visibility_reported(sdp, 500, 10)
    kcov = cfg(coverage=CoverageConfig(k=2, method="sum_smallest"))  # per-target guarantees: a diagnostic
    assert graph.visibility_reported(kcov, limit - 1, 1) and not graph.visibility_reported(kcov, limit, 1)
    assert graph.visibility_reported(socp, limit - 1, 1) and not graph.visibility_reported(socp, limit, 1)
    assert graph.visibility_reported(socp, 2, 1)
    # the SDP's lambda2(L_V) is the guarantee; without collision the distance is a diagnostic
    assert graph.diagnostics_extra(sdp, 5, 2)  # distance
    assert not graph.diagnostics_extra(sdp, graph.PAIRWISE_MAX + 1, 2)
    assert not graph.diagnostics_extra(cfg(collision=CollisionConfig(0.01)), 5, 2)
    assert graph.diagnostics_extra(socp, graph.PAIRWISE_MAX + 1, 2) is False  # n + m > limit too
    assert graph.diagnostics_extra(cfg(formulation="socp", objective="max_min_coverage",
                                       collision=CollisionConfig(0.01)), 5, 2)  # lambda2(L_V) reported
    assert graph.diagnostics_extra(cfg(coverage=CoverageConfig(k=1), collision=CollisionConfig(0.01)), 5, 2)
    assert not graph.diagnostics_extra(sdp, 1, 2)  # one agent: no distance


# ----------------------------------------------------------------------------- distances

@pytest.mark.parametrize("n", [0, 1, 2, 3, graph.PAIRWISE_MAX, graph.PAIRWISE_MAX + 1, 100])
def test_min_distance_against_all_pairs(n):
    rng = np.random.default_rng(n)
    x = rng.uniform(0, 1, (n, 2))
    if n < 2:
        assert graph.min_distance(x) is None
        return
    want = min(np.linalg.norm(x[i] - x[j]) for i, j in itertools.combinations(range(n), 2))
    assert graph.min_distance(x) == pytest.approx(want, rel=1e-12)


# ----------------------------------------------------------------------------- assess

def observers_brute(agents, targets, s=SENSING):
    d = np.linalg.norm(agents[:, None] - targets[None], axis=2)
    return tuple(((d >= s.standoff - s.tolerance_low) & (d <= s.standoff + s.tolerance_high)).sum(axis=0).tolist())


def test_assess_sdp_visibility_guarantee():
    agents = ring(TARGETS, 2)
    out = graph.assess(cfg(), agents, TARGETS)
    at, _ = target_band(agents, TARGETS, SENSING)
    want = eig2(lap_of(graph.visibility_weight_matrix(at.f, agent_weights(agents, SENSING, outside=0.0).f)))
    assert out.lambda2_visibility == pytest.approx(want, rel=1e-12) and want > 0
    assert out.coverage is True and out.observers == observers_brute(agents, TARGETS) == (2, 2)
    assert out.connectivity is None and out.separation is None and out.lambda2_network is None
    assert out.network_certificate is None
    assert out.min_distance == pytest.approx(graph.min_distance(agents))  # a diagnostic (n <= PAIRWISE_MAX)
    assert out.lambda2_targets == pytest.approx(tuple(2 * at.f.mean(axis=0)))
    assert out.guarantees() == {"coverage": True}
    # a target nobody sees: lambda2(L_V) = 0, not covered, whatever tol
    far = np.array([[0.0, 0.0], [5.0, 5.0]])
    lost = graph.assess(cfg(), agents[:2], far)
    assert lost.coverage is False and lost.lambda2_visibility == pytest.approx(0.0, abs=1e-12)
    assert lost.observers == (2, 0)
    # the tolerance: lambda2 must exceed it
    assert graph.assess(cfg(), agents, TARGETS, tol=want * 1.01).coverage is False
    assert graph.assess(cfg(), agents, TARGETS, tol=want * 0.99).coverage is True


def test_assess_diagnostics_off():
    agents = ring(TARGETS, 2)
    sdp = graph.assess(cfg(), agents, TARGETS, diagnostics=False)
    assert sdp.lambda2_visibility is not None  # the guarantee
    assert sdp.min_distance is None  # a diagnostic only
    socp = graph.assess(cfg(formulation="socp", objective="max_min_coverage"), agents, TARGETS, diagnostics=False)
    assert socp.lambda2_visibility is None and socp.min_distance is None
    socp_diag = graph.assess(cfg(formulation="socp", objective="max_min_coverage"), agents, TARGETS)
    assert socp_diag.lambda2_visibility is not None and socp_diag.min_distance is not None
    kcov = graph.assess(cfg(coverage=CoverageConfig(k=1)), agents, TARGETS, diagnostics=False)
    assert kcov.lambda2_visibility is None
    col = graph.assess(cfg(collision=CollisionConfig(0.01)), agents, TARGETS, diagnostics=False)
    assert col.min_distance == pytest.approx(graph.min_distance(agents))


def test_assess_large_socp_team_leaves_the_diagnostics_out():
    n = graph.PAIRWISE_MAX + 2
    agents = ring(TARGETS[:1], n)
    c = cfg(formulation="socp", objective="max_min_coverage")
    out = graph.assess(c, agents, TARGETS[:1])
    assert out.lambda2_visibility is None and out.min_distance is None
    assert out.coverage is True and out.observers == (n,)
    out = graph.assess(cfg(formulation="socp", objective="max_min_coverage", collision=CollisionConfig(1e-3)),
                       agents, TARGETS[:1])
    assert out.min_distance == pytest.approx(graph.min_distance(agents)) and out.separation is True


@pytest.mark.parametrize("counts,want", [((1, 1), True), ((2, 1), True), ((1, 0), False), ((0, 0), False)])
def test_assess_socp_coverage_is_every_target_observed(counts, want):
    agents = []
    for o, c in zip(TARGETS, counts):
        agents += list(ring(o[None], c)) if c else []
    agents.append(np.array([3.0, 3.0]))  # one agent that sees nothing
    agents = np.array(agents)
    out = graph.assess(cfg(formulation="socp", objective="max_min_coverage"), agents, TARGETS)
    assert out.observers == counts and out.coverage is want


@pytest.mark.parametrize("method", ["combinations", "sum_smallest"])
@pytest.mark.parametrize("counts,k,want", [((2, 2), (2, 2), True), ((3, 2), (2, 2), True), ((2, 1), (2, 2), False),
                                           ((2, 1), (2, 1), True), ((1, 3), (2, 3), False), ((2, 3), (2, 3), True),
                                           ((3, 3), (3, 2), True)])
def test_assess_k_coverage_counts_observers(method, counts, k, want):
    agents = np.concatenate([ring(o[None], c) for o, c in zip(TARGETS, counts)] + [np.array([[4.0, 4.0]] * 2)])
    c = cfg(coverage=CoverageConfig(k=k, method=method))
    out = graph.assess(c, agents, TARGETS)
    assert out.observers == counts and out.coverage is want
    at, _ = target_band(agents, TARGETS, SENSING)
    want_l2 = [2 * at.f[:, j].mean() if kj == 1 else star_eig(combos(at.f[:, j], kj)) for j, kj in enumerate(k)]
    assert out.lambda2_targets == pytest.approx(tuple(want_l2), rel=1e-9, abs=1e-15)


def test_assess_network_lmi():
    agents = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]])
    targets = np.array([[0.1, 0.1]])
    net = NetworkConfig(q_min=0.08, q_max=0.15, method="lmi")
    out = graph.assess(cfg(network=net), agents, targets)
    want = eig2(lap_of(network_weights(agents, net).f))
    assert out.lambda2_network == pytest.approx(want, rel=1e-12) and want > 0
    assert out.connectivity is True and out.network_certificate == "lambda2"
    assert out.guarantees()["connectivity"] is True
    assert graph.assess(cfg(network=net), agents, targets, tol=want * 1.01).connectivity is False
    apart = np.array([[0.0, 0.0], [0.1, 0.0], [0.5, 0.0]])
    out = graph.assess(cfg(network=net), apart, targets)
    assert out.connectivity is False and out.lambda2_network == pytest.approx(0.0, abs=1e-12)


def test_assess_network_spanning_tree_and_components():
    net = NetworkConfig(q_min=0.08, q_max=0.15, method="spanning_tree")
    c = cfg(formulation="socp", objective="max_min_coverage", network=net)
    agents = np.array([[0.0, 0.0], [0.12, 0.0], [0.24, 0.0]])
    targets = np.array([[0.1, 0.1]])
    tree = max_spanning_tree(agents, net.q_min, net.q_max)
    out = graph.assess(c, agents, targets, tree=tree)
    assert out.connectivity is True and out.network_certificate == "spanning_tree"
    assert out.lambda2_network == pytest.approx(eig2(lap_of(network_weights(agents, net).f)), rel=1e-12)
    out = graph.assess(c, agents, targets)  # no tree: the links' components
    assert out.connectivity is True and out.network_certificate == "components"
    # a tree whose link broke: the components decide (here: still connected another way? no)
    moved = agents.copy()
    moved[2, 0] = 0.5
    out = graph.assess(c, moved, targets, tree=tree)
    assert out.connectivity is False and out.network_certificate == "components"
    # a tree of another team size is not used
    other = Tree(n=2, i=np.array([0]), j=np.array([1]))
    assert graph.assess(c, agents, targets, tree=other).network_certificate == "components"
    # a forest that is not spanning certifies nothing
    forest = Tree(n=3, i=np.array([0]), j=np.array([1]))
    assert graph.assess(c, agents, targets, tree=forest).network_certificate == "components"
    # one agent is connected; a large team has no eigensolve
    assert graph.assess(c, agents[:1], targets).connectivity is True
    many = np.stack([np.arange(graph.NETWORK_EIG_MAX + 1) * 0.1, np.zeros(graph.NETWORK_EIG_MAX + 1)], axis=1)
    out = graph.assess(c, many, targets)
    assert out.lambda2_network is None and out.connectivity is True


def test_assess_takes_the_callers_band_and_network_weights():
    agents = ring(TARGETS, 2)
    band = target_band(agents, TARGETS, SENSING)
    same = graph.assess(cfg(), agents, TARGETS, band=band)
    assert same == graph.assess(cfg(), agents, TARGETS)
    net = NetworkConfig(q_min=0.08, q_max=3.0)
    zero = network_weights(agents, net)
    zero = type(zero)(f=np.zeros_like(zero.f), g=None)
    assert graph.assess(cfg(network=net), agents, TARGETS, net=zero).connectivity is False
    assert graph.assess(cfg(network=net), agents, TARGETS).connectivity is True


# ----------------------------------------------------------------------------- mutation survivors
# Written against the survivors of scripts/mutants.sh coordinator/graph.py (docs/testing.md).
# The thresholds are literals here: a test that reads graph.PAIRWISE_MAX cannot see it change.

def test_assessment_is_frozen():
    out = graph.assess(cfg(), ring(TARGETS, 2), TARGETS)
    with pytest.raises(AttributeError):
        out.coverage = False


def test_network_lmi_large_team_still_computes_lambda2():
    n = 70  # above the spanning tree's eigensolve limit (64): the LMI's guarantee is lambda2
    agents = np.stack([np.arange(n) * 0.1, np.zeros(n)], axis=1)
    net = NetworkConfig(q_min=0.08, q_max=0.15, method="lmi")
    out = graph.assess(cfg(network=net), agents, np.array([[0.0, 0.1]]))
    assert out.lambda2_network == pytest.approx(eig2(lap_of(network_weights(agents, net).f)), rel=1e-9)
    assert out.connectivity is True and out.network_certificate == "lambda2"


@pytest.mark.parametrize("n,computed", [(64, True), (65, False)])
def test_network_eigensolve_limit_of_the_spanning_tree(n, computed):
    agents = np.stack([np.arange(n) * 0.1, np.zeros(n)], axis=1)
    net = NetworkConfig(q_min=0.08, q_max=0.15, method="spanning_tree")
    out = graph.assess(cfg(formulation="socp", objective="max_min_coverage", network=net), agents,
                       np.array([[0.0, 0.1]]))
    assert (out.lambda2_network is not None) is computed and out.connectivity is True


def test_a_tree_of_a_larger_team_is_not_used():
    net = NetworkConfig(q_min=0.08, q_max=0.15, method="spanning_tree")
    c = cfg(formulation="socp", objective="max_min_coverage", network=net)
    agents = np.array([[0.0, 0.0], [0.12, 0.0], [0.6, 0.0]])  # agent 2 out of range: not connected
    bigger = Tree(n=4, i=np.array([0, 0, 1]), j=np.array([1, 1, 1]))  # spanning for 4, links within range here
    out = graph.assess(c, agents, np.array([[0.1, 0.1]]), tree=bigger)
    assert out.network_certificate == "components" and out.connectivity is False


@pytest.mark.parametrize("n,want", [(2, True), (63, True), (64, True), (65, False)])
def test_diagnostics_extra_distance_limits(n, want):
    assert graph.diagnostics_extra(cfg(), n, 1) is want  # the SDP: lambda2(L_V) is the guarantee


def test_visibility_limit_is_32():
    socp = cfg(formulation="socp", objective="max_min_coverage")
    assert graph.visibility_reported(socp, 30, 2) and not graph.visibility_reported(socp, 31, 2)


def test_kcoverage_k2_closed_form_for_large_teams():
    n = 2100  # C(2100, 2099) = 2100 combinations: only the closed form answers
    col = np.linspace(0.1, 0.9, n)
    got = graph.kcoverage_lambda2(col, 2)
    leaves = (col.sum() - col) / (n - 1)
    assert got is not None and got == pytest.approx(graph.star_lambda2(leaves), rel=1e-12)
    assert graph.target_lambda2s(col[:, None], (2,))[0] == pytest.approx(got)


@pytest.mark.parametrize("n,computed", [(64, True), (65, False)])
def test_distance_diagnostic_limit(n, computed):
    agents = ring(TARGETS[:1], n)
    out = graph.assess(cfg(formulation="socp", objective="max_min_coverage"), agents, TARGETS[:1])
    assert (out.min_distance is not None) is computed


def test_visibility_limit_counts_targets_not_dimensions():
    socp = cfg(formulation="socp", objective="max_min_coverage")
    targets = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])  # m = 3 targets in R^2
    agents = ring(targets, 10)  # n + m = 33
    assert graph.assess(socp, agents, targets).lambda2_visibility is None
    assert graph.assess(socp, agents[:29], targets).lambda2_visibility is not None  # 32


def test_tolerances_are_strict_at_their_edge():
    agents = ring(TARGETS, 2)
    lam_v = graph.assess(cfg(), agents, TARGETS).lambda2_visibility
    assert graph.assess(cfg(), agents, TARGETS, tol=lam_v).coverage is False  # lambda2 > tol, not >=
    net = NetworkConfig(q_min=0.08, q_max=3.0, method="lmi")
    lam_n = graph.assess(cfg(network=net), agents, TARGETS).lambda2_network
    assert graph.assess(cfg(network=net), agents, TARGETS, tol=lam_n).connectivity is False
    # separation: exactly d_min (1 - 1e-9) apart is separated (>=)
    d = 0.05 * (1 - 1e-9)
    out = graph.assess(cfg(collision=CollisionConfig(0.05)), np.array([[0.0, 0.0], [d, 0.0]]), TARGETS)
    assert out.min_distance == d and out.separation is True


def test_two_agents_out_of_range_are_not_connected():
    net = NetworkConfig(q_min=0.08, q_max=0.15, method="spanning_tree")
    c = cfg(formulation="socp", objective="max_min_coverage", network=net)
    out = graph.assess(c, np.array([[0.0, 0.0], [0.5, 0.0]]), TARGETS)
    assert out.connectivity is False and out.network_certificate == "components"
    assert graph.assess(c, np.array([[0.0, 0.0], [0.1, 0.0]]), TARGETS).connectivity is True


def test_agent_potential_counts_inside_its_band_only():
    s = SensingConfig(standoff=0.1, tolerance_low=0.04, tolerance_high=0.04, agent_agent="potential",
                      agent_standoff=0.1, agent_tolerance=0.02)
    c = PlannerConfig(dim=2, sensing=s)
    agents = np.array([[0.1, 0.0], [-0.1, 0.0], [0.0, 0.1], [0.0, -0.1]])  # pairs at 0.14 and 0.2: outside
    targets = np.array([[0.0, 0.0]])
    at, _ = target_band(agents, targets, s)
    want = eig2(lap_of(graph.visibility_weight_matrix(at.f, agent_weights(agents, s, outside=0.0).f)))
    assert graph.assess(c, agents, targets).lambda2_visibility == pytest.approx(want, rel=1e-12)
    assert np.all(agent_weights(agents, s, outside=0.0).f[0] == 0.0)  # no agent-agent weight here


def test_kcoverage_lambda2_combination_limit():
    col = np.linspace(0.1, 0.9, 14)
    assert graph.kcoverage_lambda2(col, 10) is None  # C(14, 5) = 2002 > 2000
    got = graph.kcoverage_lambda2(col, 11)  # C(14, 4) = 1001
    assert got == pytest.approx(star_eig(combos(col, 11)), rel=1e-9)
    # exactly MAX_COMBINATIONS combinations are materialised
    col = np.linspace(0.1, 0.9, 2000)
    assert graph.combination_matrix(2000, 2000).shape == (2000, 2000)
    assert graph.kcoverage_lambda2(col, 2000) == pytest.approx(graph.star_lambda2(col), rel=1e-12)


def _two_leaf(a: float, b: float) -> float:
    """The root in (a, b) of a/(l - a) + b/(l - b) = 1: l^2 - 2(a + b) l + 3ab = 0 (stable form)."""
    s = a + b
    return 3 * a * b / (s + math.sqrt(s * s - 3 * a * b))


@pytest.mark.parametrize("a,b", [(1e-17, 1.0), (1e-300, 1.0), (0.3, 0.3 + 1e-13), (2.0, 1e6)])
def test_star_lambda2_two_leaves_closed_form(a, b):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert graph.star_lambda2(np.array([a, b])) == pytest.approx(_two_leaf(a, b), rel=1e-12, abs=0.0)
        assert graph.star_lambda2(np.array([0.2, 0.2, 0.5])) == 0.2  # equal smallest: no division by 0


def test_star_lambda2_many_random_stars():
    rng = np.random.default_rng(11)
    for _ in range(300):
        q = int(rng.integers(2, 12))
        w = rng.uniform(0.01, 1.0, q) * 10.0 ** rng.uniform(-3, 3)
        assert graph.star_lambda2(w) == pytest.approx(star_eig(w), rel=1e-9)


def test_socp_metric_with_a_visibility_objective_if_allowed():
    try:
        c = cfg(formulation="socp", objective="max_lambda2_visibility")
    except Exception:  # noqa: BLE001 - the SOCP may refuse it; then its metric is always coverage
        pytest.skip("the SOCP takes no visibility objective")
    rng = np.random.default_rng(5)
    w_at, w_aa = rng.uniform(0, 1, (4, 2)), np.zeros((4, 4))
    assert graph.t_metric(c, w_at, w_aa) == pytest.approx(w_at.mean(axis=0).min(), rel=1e-14)


def test_assessment_without_the_target_lambdas_and_filled_in():
    """assess(lambdas=False) leaves the per-target lambda2s out (the planner's assessment before
    the step: coverage counts observers); with_target_lambdas fills in the same values."""
    from coordinator.config import CoverageConfig, PlannerConfig, SensingConfig
    from coordinator.weights import target_band

    cfg = PlannerConfig(dim=2, dt=0.1, speeds=0.2, formulation="socp",
                        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1,
                                              gamma="scale_free", agent_agent=0.0),
                        coverage=CoverageConfig(k=2, method="sum_smallest"))
    rng = np.random.default_rng(2)
    o = np.array([[0.0, 0.0], [1.0, 0.0]])
    x = o[np.arange(12) % 2] + 0.2 * np.stack([np.cos(a := rng.uniform(0, 6.3, 12)), np.sin(a)], axis=1)
    band = target_band(x, o, cfg.sensing)
    full = graph.assess(cfg, x, o, band=band)
    part = graph.assess(cfg, x, o, band=band, lambdas=False)
    assert part.lambda2_targets is None and full.lambda2_targets and min(full.lambda2_targets) > 0.0
    assert graph.with_target_lambdas(cfg, part, band[0].f) == full
    assert graph.with_target_lambdas(cfg, full, band[0].f) is full


def test_a_held_step_reports_the_target_lambdas_at_its_positions(monkeypatch):
    """The planner's assessment before the step has no per-target lambda2s; a step that holds
    position reports them, exact, at x."""
    from coordinator.config import CoverageConfig, PlannerConfig, SensingConfig, SolverConfig
    from coordinator.planner import Planner
    from coordinator.solvers.outcome import SolveOutcome
    from coordinator.solvers.socp_step import ConicStep
    from coordinator.weights import target_band

    cfg = PlannerConfig(dim=2, dt=0.1, speeds=0.2, formulation="socp",
                        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1,
                                              gamma="scale_free", agent_agent=0.0),
                        coverage=CoverageConfig(k=2, method="sum_smallest"), solver=SolverConfig("auto"))
    o = np.array([[0.0, 0.0], [1.0, 0.0]])
    a = np.linspace(0.0, 6.0, 12)
    x = o[np.arange(12) % 2] + 0.2 * np.stack([np.cos(a), np.sin(a)], axis=1)
    monkeypatch.setattr(ConicStep, "solve", lambda self, data, solver, options: SolveOutcome("solver_error", None, None, 0.1, 0.1))
    plan = Planner(cfg).step(x, o)
    assert np.array_equal(plan.waypoints, x)
    want = graph.assess(cfg, x, o, band=target_band(x, o, cfg.sensing)).lambda2_targets
    assert plan.report.lambda2_targets == want and len(want) == 2


def test_an_accepted_step_reports_the_per_target_lambda2s_at_its_waypoints():
    """The candidates are judged without the per-target lambda2s (a report, not a guarantee);
    the accepted one's are computed at its waypoints: the exact values there, on every step of
    a run that moves (k = 2, so each is a secular root, and k = 1 targets: 2 x the mean)."""
    from coordinator.config import CoverageConfig, PlannerConfig, SensingConfig, SolverConfig
    from coordinator.planner import Planner
    from coordinator.weights import target_band

    for k in (2, (2, 1)):
        cfg = PlannerConfig(dim=2, dt=0.1, speeds=0.2, formulation="socp",
                            sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1,
                                                  gamma="scale_free", agent_agent=0.0),
                            coverage=CoverageConfig(k=k, method="sum_smallest"), solver=SolverConfig("auto"))
        o = np.array([[0.0, 0.0], [1.0, 0.0]])
        a = np.linspace(0.0, 6.0, 12)
        x = o[np.arange(12) % 2] + 0.27 * np.stack([np.cos(a), np.sin(a)], axis=1)
        planner, moved = Planner(cfg), 0
        for _ in range(4):
            plan = planner.step(x, o)
            moved += not np.array_equal(plan.waypoints, x)
            x = plan.waypoints
            want = graph.assess(cfg, x, o, band=target_band(x, o, cfg.sensing)).lambda2_targets
            assert plan.report.lambda2_targets == want and len(want) == 2
        assert moved >= 3


def test_known_spacing_is_taken_only_at_exactly_those_positions():
    """assess(spacing=(positions, d)): d is the smallest distance where the agents are exactly
    those positions (the planner's last plan, in a lockstep run), else it is computed."""
    rng = np.random.default_rng(3)
    agents = rng.uniform(-1.0, 1.0, (90, 2))  # past PAIRWISE_MAX: the k-d tree's path
    c = cfg(collision=CollisionConfig(0.01))
    exact = graph.min_distance(agents)
    assert graph.assess(c, agents, TARGETS, diagnostics=False).min_distance == exact
    assert graph.assess(c, agents, TARGETS, diagnostics=False, spacing=(agents.copy(), 123.0)).min_distance == 123.0
    moved = agents.copy()
    moved[5, 0] += 1e-12
    got = graph.assess(c, moved, TARGETS, diagnostics=False, spacing=(agents, 123.0))
    assert got.min_distance == graph.min_distance(moved) and got.min_distance != 123.0
    fewer = graph.assess(c, agents[:-1], TARGETS, diagnostics=False, spacing=(agents, 123.0))
    assert fewer.min_distance == graph.min_distance(agents[:-1])


def test_a_lockstep_step_measures_the_spacing_once(monkeypatch):
    """The planner takes its last plan's distance for the next step's assessment where the step
    starts exactly at that plan: one k-d tree a step instead of two, the same plans as a planner
    that measures both (its memory wiped before every step), and every report's distance exact."""
    from coordinator.planner import Planner

    rng = np.random.default_rng(4)
    c = cfg(collision=CollisionConfig(0.05), formulation="socp")
    x0 = rng.normal(0.0, 0.15, (70, 2)) + 0.06 * np.arange(70)[:, None] * np.array([[1.0, 0.0]])
    calls = []
    real = graph.min_distance
    monkeypatch.setattr(graph, "min_distance", lambda a: calls.append(a.shape[0]) or real(a))
    cached, fresh = Planner(c), Planner(c)
    x = y = x0
    for step in range(4):
        before = len(calls)
        plan = cached.step(x, TARGETS)
        assert len(calls) - before == (2 if step == 0 else 1)
        for memory in fresh._memory.values():
            memory.spacing = None
        other = fresh.step(y, TARGETS)
        np.testing.assert_array_equal(plan.waypoints, other.waypoints)
        assert plan.report.min_distance == real(plan.waypoints)
        x, y = plan.waypoints, other.waypoints
