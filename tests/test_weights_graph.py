"""Closed forms of the Laplacian and lambda2, and the weights' derivatives (eq. 9-11)."""

import itertools
import math

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components

from coordinator import graph
from coordinator.config import NetworkConfig, SensingConfig
from coordinator.weights import agent_weights, network_weights, target_weights


def complete(n):
    return np.ones((n, n)) - np.eye(n)


def path(n):
    w = np.zeros((n, n))
    i = np.arange(n - 1)
    w[i, i + 1] = w[i + 1, i] = 1.0
    return w


def cycle(n):
    w = path(n)
    w[0, n - 1] = w[n - 1, 0] = 1.0
    return w


@pytest.mark.parametrize("n", [2, 3, 5, 10, 17])
def test_closed_forms(n):
    assert graph.lambda2(graph.laplacian(complete(n))) == pytest.approx(n)
    assert graph.lambda2(graph.laplacian(path(n))) == pytest.approx(2 * (1 - math.cos(math.pi / n)))
    if n >= 3:
        assert graph.lambda2(graph.laplacian(cycle(n))) == pytest.approx(2 * (1 - math.cos(2 * math.pi / n)))


def test_laplacian_rows_sum_to_zero_symmetric_psd():
    rng = np.random.default_rng(1)
    for _ in range(50):
        n = rng.integers(2, 15)
        w = rng.random((n, n)) * (rng.random((n, n)) < 0.4)
        w = np.triu(w, 1)
        w = w + w.T
        lap = graph.laplacian(w)
        np.testing.assert_allclose(lap @ np.ones(n), 0.0, atol=1e-12)
        np.testing.assert_array_equal(lap, lap.T)
        assert np.linalg.eigvalsh(lap).min() > -1e-10


def test_lambda2_positive_exactly_when_connected():
    rng = np.random.default_rng(2)
    seen = set()
    for _ in range(300):
        n = int(rng.integers(2, 9))
        w = np.triu(rng.random((n, n)) * (rng.random((n, n)) < 0.35), 1)
        w = w + w.T
        connected = connected_components(w > 0, directed=False)[0] == 1
        seen.add(connected)
        assert (graph.lambda2(graph.laplacian(w)) > 1e-10) == connected
    assert seen == {True, False}


def _fd_check(weight_fn, x, eps=1e-6):
    """Compare the analytic gradient w.r.t. each agent with central differences."""
    w = weight_fn(x)
    n, d = x.shape
    for i, k in itertools.product(range(n), range(d)):
        xp, xm = x.copy(), x.copy()
        xp[i, k] += eps
        xm[i, k] -= eps
        fd = (weight_fn(xp).f - weight_fn(xm).f) / (2 * eps)
        # the weight of edge (i, j) depends on x_i through the analytic g[i, j, k]
        np.testing.assert_allclose(fd[i], w.g[i, :, k], atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("gamma", ["paper", "scale_free", 12.0])
@pytest.mark.parametrize("d", [2, 3])
def test_target_weight_gradient_matches_finite_differences(gamma, d):
    sensing = SensingConfig(standoff=0.3, tolerance_low=0.15, tolerance_high=0.15, gamma=gamma)
    rng = np.random.default_rng(3)
    targets = rng.normal(0, 0.3, (3, d))
    x = targets[rng.integers(0, 3, 6)] + rng.normal(0, 0.2, (6, d))
    for outside in (0.0, 0.1, 1.0):
        # stay away from the band edges where the cutoff makes f jump
        _, dist = _dist(x, targets)
        edge = np.minimum(np.abs(dist - 0.15), np.abs(dist - 0.45)).min()
        assert edge > 1e-4
        _fd_check(lambda y: target_weights(y, targets, sensing, outside=outside), x)


def test_agent_potential_and_network_gradients():
    rng = np.random.default_rng(4)
    x = rng.normal(0, 0.2, (7, 2))
    sensing = SensingConfig(agent_agent="potential", agent_standoff=0.2, agent_tolerance=0.1, cutoff=False)
    _fd_check(lambda y: agent_weights(y, sensing), x)
    net = NetworkConfig(q_min=0.05, q_max=0.6)
    _, dist = _dist(x, x)
    assert np.min(np.abs(dist[np.triu_indices(7, 1)] - 0.05)) > 1e-4
    _fd_check(lambda y: network_weights(y, net), x)


def test_network_weight_shape_eq10():
    net = NetworkConfig(q_min=1.0, q_max=2.0)
    x = np.array([[0.0, 0.0], [0.5, 0.0], [1.5, 0.0], [4.0, 0.0]])
    f = network_weights(x, net).f
    assert f[0, 1] == 1.0
    assert f[0, 2] == pytest.approx(math.exp(-5 * 0.5))
    assert f[0, 3] == 0.0
    np.testing.assert_array_equal(np.diag(f), 0.0)
    np.testing.assert_array_equal(f, f.T)


def test_target_weight_eq9_band_and_value():
    s = SensingConfig(standoff=10.0, tolerance_low=4.0, tolerance_high=4.0, gamma="paper")
    t = np.zeros((1, 2))
    x = np.array([[10.0, 0.0], [13.0, 0.0], [14.5, 0.0], [5.0, 0.0]])
    f = target_weights(x, t, s).f[:, 0]
    assert f[0] == 1.0
    assert f[1] == pytest.approx(math.exp(-0.5 * (7 / 4) * 9))
    assert f[2] == 0.0 and f[3] == 0.0


def _dist(a, b):
    diff = a[:, None] - b[None]
    return diff, np.linalg.norm(diff, axis=2)


def test_theorem1_on_random_configurations():
    """All combination weights > 0 (G_Vj connected) <=> >= k observers; the smallest
    combination weight (sum_smallest) is the same test."""
    rng = np.random.default_rng(5)
    outcomes = set()
    for _ in range(400):
        n = int(rng.integers(2, 8))
        k = int(rng.integers(1, n + 1))
        w = np.where(rng.random(n) < 0.5, rng.random(n), 0.0)
        lam = graph.kcoverage_lambda2(w, k)
        observers = int((w > 0).sum())
        outcomes.add(observers >= k)
        assert (lam > 1e-12) == (observers >= k)
        assert (graph.smallest_combination_weight(w, k) > 0) == (observers >= k)
    assert outcomes == {True, False}


def test_kcoverage_paper_value_one_third():
    """Fig. 6: two of four agents at the standoff, k = 2 -> lambda2(G_V1) = 1/3."""
    assert graph.kcoverage_lambda2(np.array([1.0, 1.0, 0.0, 0.0]), 2) == pytest.approx(1 / 3)


def test_combination_matrix_counts():
    mat = graph.combination_matrix(5, 2)
    assert mat.shape == (math.comb(5, 4), 5)
    np.testing.assert_allclose(mat.sum(axis=1), 1.0)
    with pytest.raises(ValueError, match="k"):
        graph.combination_matrix(3, 4)


def test_star_lambda2_by_its_secular_equation_matches_the_eigensolve():
    """graph.star_lambda2 (no eigensolve; counts for repeated leaves) and the k = 2 leaves in
    closed form against lambda2 of the materialised star Laplacian."""
    from coordinator.graph import combination_matrix, kcoverage_lambda2, lambda2, star_lambda2, star_laplacian

    rng = np.random.default_rng(7)
    for trial in range(200):
        q = int(rng.integers(1, 30))
        w = rng.uniform(0.0, 1.0, q) * (rng.random(q) < 0.85)
        if trial % 4 == 0:
            w[: min(2, q)] = w[0]
        assert star_lambda2(w) == pytest.approx(lambda2(star_laplacian(w)), abs=1e-12)
        reps = rng.integers(1, 4, q)
        assert star_lambda2(w, reps) == pytest.approx(lambda2(star_laplacian(np.repeat(w, reps))), abs=1e-12)
        n = int(rng.integers(2, 12))
        col = rng.uniform(0.0, 1.0, n) * (rng.random(n) < 0.4)
        assert kcoverage_lambda2(col, 2) == pytest.approx(lambda2(star_laplacian(combination_matrix(n, 2) @ col)),
                                                          abs=1e-12)
