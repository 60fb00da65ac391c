"""coordinator/weights.py at its edges (issue #18): every weight and gradient against a
per-pair loop of the paper's formulas (eq. 9, 10, 11), the cutoff and the tails' factor, d = 0,
the band's and the link's edges (inclusive / exclusive as documented), the constant agent
weights, the antisymmetry of agent-agent gradients and the linearised prediction. What
`scripts/mutants.sh coordinator/weights.py` is aimed at, with test_weights_graph.py.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from coordinator import weights as W
from coordinator.config import NetworkConfig, SensingConfig

S = SensingConfig(standoff=0.3, tolerance_low=0.1, tolerance_high=0.2, gamma=5.0)


def loop_gauss(x, y, r, gamma, low, high, outside):
    """f and grad_x f of exp(-gamma^2 (d - r)^2 / 2), times `outside` outside [r - low, r + high]."""
    n, m = x.shape[0], y.shape[0]
    f, g = np.zeros((n, m)), np.zeros((n, m, x.shape[1]))
    for a in range(n):
        for b in range(m):
            p = x[a] - y[b]
            d = math.sqrt(float(p @ p))
            val = math.exp(-0.5 * gamma * gamma * (d - r) ** 2)
            scale = 1.0 if r - low <= d <= r + high else outside
            f[a, b] = scale * val
            if d > 0:
                g[a, b] = scale * val * (-gamma * gamma) * (d - r) / d * p
    return f, g


def test_pair_and_target_offsets_against_a_loop():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(4, 3)), rng.normal(size=(2, 3))
    diff, dist = W.pair_offsets(a, b)
    tdiff, tdist = W.target_offsets(a, b)
    for i in range(4):
        for j in range(2):
            np.testing.assert_allclose(diff[i, j], a[i] - b[j], rtol=0, atol=1e-15)
            np.testing.assert_allclose(tdiff[i, j], a[i] - b[j], rtol=0, atol=1e-15)
            assert dist[i, j] == pytest.approx(np.linalg.norm(a[i] - b[j]), rel=1e-14)
            assert tdist[i, j] == pytest.approx(np.linalg.norm(a[i] - b[j]), rel=1e-14)
    assert diff.shape == tdiff.shape == (4, 2, 3) and dist.shape == tdist.shape == (4, 2)


@pytest.mark.parametrize("outside", [0.0, 0.25, 1.0])
def test_target_weights_against_the_formula(outside):
    rng = np.random.default_rng(2)
    o = np.array([[0.0, 0.0], [1.0, 1.0]])
    x = np.concatenate([o[0] + rng.normal(size=(6, 2)) * 0.3, o[1] + rng.normal(size=(4, 2)) * 0.3])
    w = W.target_weights(x, o, S, outside=outside)
    f, g = loop_gauss(x, o, 0.3, 5.0, 0.1, 0.2, outside)
    np.testing.assert_allclose(w.f, f, rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(w.g, g, rtol=1e-12, atol=1e-15)


def test_target_weights_cutoff_from_the_config():
    x, o = np.array([[0.6, 0.0], [0.3, 0.0]]), np.zeros((1, 2))  # 0.6 outside, 0.3 at the standoff
    tails = SensingConfig(standoff=0.3, tolerance_low=0.1, tolerance_high=0.2, gamma=5.0, cutoff=False)
    assert W.target_weights(x, o, S).f[:, 0].tolist() == [0.0, 1.0]
    assert W.target_weights(x, o, tails).f[0, 0] == pytest.approx(math.exp(-0.5 * 25 * 0.09), rel=1e-14)
    assert W.target_weights(x, o, S, outside=1.0).f[0, 0] == pytest.approx(math.exp(-0.5 * 25 * 0.09), rel=1e-14)
    assert W.target_weights(x, o, tails, outside=0.0).f[0, 0] == 0.0


def test_band_edges_are_inclusive_and_on_the_target_the_gradient_is_zero():
    o = np.zeros((1, 2))
    x = np.array([[0.2, 0.0], [0.5, 0.0], [0.0, 0.0], [0.19999999, 0.0], [0.50000001, 0.0]])
    w = W.target_weights(x, o, S, outside=0.0)
    assert w.f[:2, 0].tolist() == pytest.approx([math.exp(-0.5 * 25 * 0.01), math.exp(-0.5 * 25 * 0.04)], rel=1e-13)
    assert w.f[2:, 0].tolist() == [0.0, 0.0, 0.0]
    tails = W.target_weights(x, o, S, outside=1.0)
    assert np.all(np.isfinite(tails.g)) and tails.g[2, 0].tolist() == [0.0, 0.0]
    assert tails.f[2, 0] == pytest.approx(math.exp(-0.5 * 25 * 0.09), rel=1e-14)
    assert W.observed(x, o, S)[:, 0].tolist() == [True, True, False, False, False]


def test_target_band_with_and_without_gradient():
    rng = np.random.default_rng(3)
    o = np.zeros((2, 2)) + [[0.0, 0.0], [0.5, 0.0]]
    x = rng.normal(size=(8, 2)) * 0.4
    (w, band), (c, band2) = W.target_band(x, o, S), W.target_band(x, o, S, gradient=False)
    np.testing.assert_array_equal(band, W.observed(x, o, S))
    np.testing.assert_array_equal(band, band2)
    f, g = loop_gauss(x, o, 0.3, 5.0, 0.1, 0.2, 0.0)
    np.testing.assert_allclose(w.f, f, rtol=1e-13, atol=0)
    np.testing.assert_allclose(c.f, f, rtol=1e-13, atol=0)
    np.testing.assert_allclose(w.g, g, rtol=1e-12, atol=1e-15)
    assert c.g is None
    cut = SensingConfig(standoff=0.3, tolerance_low=0.1, tolerance_high=0.2, gamma=5.0, cutoff=False)
    np.testing.assert_allclose(W.target_band(x, o, cut)[0].f, f, rtol=1e-13, atol=0)  # always the band


def test_constant_agent_weights():
    x = np.zeros((3, 2))
    for value in (0.0, 0.3, 1.0):
        w = W.agent_weights(x, SensingConfig(agent_agent=value))
        assert w.f.tolist() == [[0.0, value, value], [value, 0.0, value], [value, value, 0.0]]
        assert w.g.shape == (3, 3, 2) and not w.g.any()


@pytest.mark.parametrize("outside", [None, 0.0, 0.5, 1.0])
def test_agent_potential_against_the_formula(outside):
    s = SensingConfig(agent_agent="potential", agent_standoff=0.2, agent_tolerance=0.05, gamma=4.0)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(7, 2)) * 0.2
    x[6] = x[5]  # coincident: finite, zero gradient
    w = W.agent_weights(x, s, outside=outside)
    f, g = loop_gauss(x, x, 0.2, 4.0, 0.05, 0.05, 0.0 if outside is None else outside)
    np.fill_diagonal(f, 0.0)
    for a in range(7):
        g[a, a] = 0.0
    np.testing.assert_allclose(w.f, f, rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(w.g, g, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(w.g, -w.g.transpose(1, 0, 2), rtol=0, atol=1e-15)  # g_ji = -g_ij
    assert np.all(np.isfinite(w.g)) and w.g[5, 6].tolist() == [0.0, 0.0]


def test_network_weights_against_eq10():
    net = NetworkConfig(q_min=1.0, q_max=2.0)
    x = np.array([[0.0, 0.0], [1.0, 0.0], [1.5, 0.0], [2.0, 0.0], [3.0000001, 0.0], [0.0, 0.5]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # pairs beyond q_max and at distance 0: no division warning
        w = W.network_weights(x, net)
    n = x.shape[0]
    for a in range(n):
        for b in range(n):
            p = x[a] - x[b]
            d = float(np.linalg.norm(p))
            if a == b:
                want, grad = 0.0, np.zeros(2)
            elif d <= 1.0:
                want, grad = 1.0, np.zeros(2)
            elif d <= 2.0:
                want = math.exp(-5.0 * (d - 1.0))
                grad = -5.0 * want / (1.0 * d) * p
            else:
                want, grad = 0.0, np.zeros(2)
            assert w.f[a, b] == pytest.approx(want, rel=1e-14, abs=0.0), (a, b)
            np.testing.assert_allclose(w.g[a, b], grad, rtol=1e-13, atol=0)
    assert w.f[0, 1] == 1.0 and not w.g[0, 1].any()  # at q_min exactly: flat
    assert w.f[0, 3] == pytest.approx(math.exp(-5.0), rel=1e-14) and w.f[0, 4] == 0.0  # q_max in, beyond out


def test_network_gradient_scales_with_the_span():
    net = NetworkConfig(q_min=0.5, q_max=0.75)
    x = np.array([[0.0, 0.0], [0.6, 0.0]])
    w = W.network_weights(x, net)
    f = math.exp(-5.0 * 0.1 / 0.25)
    assert w.f[0, 1] == pytest.approx(f, rel=1e-14)
    # tau = -5 f / (span d) times x_0 - x_1 = (-0.6, 0): +5 f / span along x
    assert w.g[0, 1].tolist() == pytest.approx([5.0 * f / 0.25, 0.0], rel=1e-13)
    assert w.g[1, 0, 0] == pytest.approx(-w.g[0, 1, 0], rel=1e-15)


def test_linearised_against_a_loop():
    rng = np.random.default_rng(5)
    f, g = rng.normal(size=(3, 4)), rng.normal(size=(3, 4, 2))
    dxa, dxb = rng.normal(size=(3, 2)), rng.normal(size=(4, 2))
    w = W.Weights(f=f, g=g)
    fixed, moved = W.linearised(w, dxa), W.linearised(w, dxa, dxb)
    for i in range(3):
        for j in range(4):
            assert fixed[i, j] == pytest.approx(f[i, j] + g[i, j] @ dxa[i], rel=1e-13, abs=1e-15)
            assert moved[i, j] == pytest.approx(f[i, j] + g[i, j] @ (dxa[i] - dxb[j]), rel=1e-13, abs=1e-15)


def test_agent_potential_tails_from_the_config():
    """cutoff = False keeps the agent potential's tails at factor 1 (outside None: the config)."""
    x = np.array([[0.0, 0.0], [0.5, 0.0]])  # 0.5 apart: outside the band 0.2 +- 0.05
    tails = SensingConfig(agent_agent="potential", agent_standoff=0.2, agent_tolerance=0.05, gamma=4.0, cutoff=False)
    cut = SensingConfig(agent_agent="potential", agent_standoff=0.2, agent_tolerance=0.05, gamma=4.0)
    want = math.exp(-0.5 * 16.0 * 0.09)
    assert W.agent_weights(x, tails).f[0, 1] == pytest.approx(want, rel=1e-14)
    assert W.agent_weights(x, cut).f[0, 1] == 0.0
    g = W.agent_weights(x, tails).g[0, 1, 0]  # d f / d x_0 along x: f * (-16) (0.5 - 0.2) / 0.5 * (-0.5)
    assert g == pytest.approx(want * 16.0 * 0.3, rel=1e-13)


def test_gaussian_weights_default_is_the_cutoff():
    diff = np.array([[[0.5, 0.0]], [[0.3, 0.0]]])
    dist = np.array([[0.5], [0.3]])
    band = np.array([[False], [True]])
    w = W.gaussian_weights(diff, dist, 0.3, 5.0, band)
    assert w.f[0, 0] == 0.0 and w.f[1, 0] == 1.0 and not w.g[0, 0].any()
    free = W.gaussian_weights(diff, dist, 0.3, 5.0, None)  # no band: the Gaussian everywhere
    assert free.f[0, 0] == pytest.approx(math.exp(-0.5 * 25 * 0.04), rel=1e-14)


def test_weights_are_frozen():
    import dataclasses

    w = W.Weights(f=np.zeros(1), g=np.zeros((1, 2)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.f = np.ones(1)


@pytest.mark.parametrize("dim", [2, 3])
def test_band_only_weights_against_the_formula(dim):
    """A team spread wide, most agent-target pairs out of the band (the band-only evaluation):
    every weight and gradient against the loop, bit for bit against the full evaluation, in
    target_offsets' target-major layout and in a C-ordered copy, with an agent on a target (d = 0
    in the band when the band reaches 0) and agents exactly on the band's edges."""
    rng = np.random.default_rng(7 + dim)
    o = rng.uniform(-3.0, 3.0, (9, dim))
    x = np.concatenate([o[rng.integers(0, 9, 40)] + rng.normal(size=(40, dim)) * 0.25, rng.uniform(-3, 3, (30, dim))])
    x[0] = o[0]  # d = 0
    x[1] = o[1] + np.eye(dim)[0] * 0.2  # d = r - low exactly (in the band)
    x[2] = o[2] + np.eye(dim)[0] * 0.5  # d = r + high exactly
    wide = SensingConfig(standoff=0.3, tolerance_low=0.3, tolerance_high=0.2, gamma=5.0)
    diff, dist = W.target_offsets(x, o)
    band = W.in_band(dist, 0.3, 0.3, 0.2)
    assert 0 < 4 * band.sum() < band.size and band[0, 0] and band[1, 1] and band[2, 2]
    w = W.gaussian_weights(diff, dist, 0.3, 5.0, band, 0.0)
    f, g = loop_gauss(x, o, 0.3, 5.0, 0.3, 0.2, 0.0)
    np.testing.assert_allclose(w.f, f, rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(w.g, g, rtol=1e-12, atol=1e-15)
    assert np.all(w.g[0, 0] == 0.0) and w.f[0, 0] == pytest.approx(math.exp(-0.5 * 25 * 0.09), rel=1e-14)
    off = dist - 0.3
    full_f = np.exp((-0.5 * 25.0) * (off * off)) * band
    full_tau = np.divide(off * full_f, dist, out=np.zeros_like(dist), where=dist > 0.0) * -25.0
    np.testing.assert_array_equal(w.f, full_f)
    np.testing.assert_array_equal(w.g, full_tau[..., None] * diff)
    assert w.f.strides == dist.strides and w.g.strides == diff.strides
    c = W.gaussian_weights(np.ascontiguousarray(diff), np.ascontiguousarray(dist), 0.3, 5.0, np.ascontiguousarray(band))
    np.testing.assert_array_equal(c.f, full_f)
    np.testing.assert_array_equal(c.g, w.g)
    assert np.array_equal(W.target_band(x, o, wide)[0].f, full_f)
    mixed = W.gaussian_weights(np.ascontiguousarray(diff), dist, 0.3, 5.0, band)  # the layouts of its inputs
    np.testing.assert_array_equal(mixed.g, w.g)
    assert mixed.g.flags.c_contiguous and mixed.f.strides == dist.strides


def _band_team(rng, n, m, d, standoff=0.2, tol=0.1):
    """Agents around m targets at about the standoff, some exactly on the band's edges and one
    on a target (distance 0)."""
    o = rng.uniform(-2.0, 2.0, (m, d))
    direction = rng.normal(size=(n, d))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = rng.uniform(0.0, 2.0 * standoff, n)
    radius[:6] = [standoff - tol, standoff + tol, standoff, 0.0, standoff + tol, standoff - tol]
    x = o[np.arange(n) % m] + radius[:, None] * direction
    x[3] = o[3 % m]
    return x, o


@pytest.mark.parametrize("d,gradient,low", [(2, True, 0.1), (2, False, 0.1), (3, True, 0.1), (3, False, 0.1),
                                             (2, True, 0.2), (3, True, 0.2)])
def test_sparse_band_is_the_dense_band_bit_for_bit(monkeypatch, d, gradient, low):
    """target_band from a k-d tree's pairs (a large team) against the n x m offsets: the same
    weights, gradients and mask bit for bit, in the same memory layouts, edges and a zero
    distance included (inside the band when it reaches the target: tolerance_low = standoff)."""
    s = SensingConfig(standoff=0.2, tolerance_low=low, tolerance_high=0.1, gamma="scale_free", agent_agent=0.0)
    x, o = _band_team(np.random.default_rng(d + 10 * gradient), 3000, 40, d, tol=0.1)
    monkeypatch.setattr(W, "SPARSE_BAND", 10**12)
    dense, dense_band = W.target_band(x, o, s, gradient)
    monkeypatch.setattr(W, "SPARSE_BAND", 0)
    sparse, sparse_band = W.target_band(x, o, s, gradient)
    assert dense_band.any() and not dense_band.all()
    assert np.array_equal(sparse_band, dense_band) and sparse_band.strides == dense_band.strides
    assert np.array_equal(sparse.f, dense.f) and sparse.f.strides == dense.f.strides
    if gradient:
        assert np.array_equal(sparse.g, dense.g) and sparse.g.strides == dense.g.strides
        assert np.all(sparse.g[3, 3 % 40] == 0.0)  # on the target: no direction, gradient 0
        assert sparse_band[3, 3 % 40] == (low >= 0.2) and np.all(np.isfinite(sparse.g))
    else:
        assert sparse.g is None and dense.g is None


def test_sparse_band_is_taken_past_the_pair_count(monkeypatch):
    s = SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free", agent_agent=0.0)
    x, o = _band_team(np.random.default_rng(5), 200, 10, 2)
    calls = []
    real = W._sparse_band
    monkeypatch.setattr(W, "_sparse_band", lambda *a: calls.append(a) or real(*a))
    W.target_band(x, o, s)
    assert not calls  # 2,000 pairs: the dense offsets
    monkeypatch.setattr(W, "SPARSE_BAND", 2000)
    W.target_band(x, o, s)
    assert not calls  # exactly the limit: still dense
    monkeypatch.setattr(W, "SPARSE_BAND", 1999)
    W.target_band(x, o, s)
    assert len(calls) == 1


def test_sparse_band_looks_only_at_the_pairs_within_the_outer_radius(monkeypatch):
    """The k-d tree's query is the band's outer radius: the candidates the sparse band checks
    are the pairs within standoff + tolerance_high (as counted densely), not more."""
    s = SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free", agent_agent=0.0)
    x, o = _band_team(np.random.default_rng(8), 3000, 40, 2)
    _, dist = W.target_offsets(x, o)
    within = int(np.count_nonzero(dist <= 0.3 * (1 + 1e-9)))  # the radius with its room for rounding
    assert within > np.count_nonzero(dist <= 0.3)  # agents on the edge: the room matters
    sizes = []
    real = W.in_band
    monkeypatch.setattr(W, "in_band", lambda d, *a: sizes.append(np.size(d)) or real(d, *a))
    monkeypatch.setattr(W, "SPARSE_BAND", 0)
    W.target_band(x, o, s)
    assert sizes == [within] and 0 < within < dist.size // 4
