"""swarm.visibility (eq. 9, 10 as plain formulas) and the viewer built on it agree with the
planner's weights (coordinator.weights), so the recorded picture is what the guarantees count."""

import math

import numpy as np
import pytest

from coordinator.config import resolve_gamma as config_resolve_gamma
from coordinator.from_scenario import planner_config
from coordinator.weights import network_weights, target_weights
from swarm.scenario import load_scenario, shipped_scenarios
from swarm.visibility import band_weight, in_band, link_weight, resolve_gamma, zeros_as
from worldsim.viewer import ViewerModel


@pytest.mark.parametrize("name", shipped_scenarios())
def test_viewer_weights_are_the_planners(name):
    scenario = load_scenario(name)
    config = planner_config(scenario)
    rng = np.random.default_rng(7)
    agents = rng.uniform(-1.0, 1.0, (9, scenario.dim))
    targets = rng.uniform(-1.0, 1.0, (4, scenario.dim))
    s = config.sensing
    # agents on the band's edges and the standoff: the cutoff and the peak are hit exactly
    agents[:3] = targets[0] + np.outer([s.standoff - s.tolerance_low, s.standoff, s.standoff + s.tolerance_high],
                                       np.eye(scenario.dim)[0])
    vis, net = ViewerModel(scenario).weights(agents, targets)
    np.testing.assert_allclose(vis, target_weights(agents, targets, s, outside=0.0).f, rtol=1e-12, atol=0.0)
    assert vis[1, 0] == 1.0 and (vis > 0).any()
    if config.network is None:
        assert net is None
    else:
        np.testing.assert_allclose(net, network_weights(agents, config.network).f, rtol=1e-12, atol=0.0)
        assert np.all(np.diag(net) == 0.0)


def test_viewer_band_is_the_sensing_band():
    scenario = load_scenario("fig3")
    s = scenario.sensing
    assert ViewerModel(scenario).band == (s.standoff - s.tolerance_low, s.standoff + s.tolerance_high)


@pytest.mark.parametrize("gamma,eps", [("paper", 0.04), ("scale_free", 0.04), (12.5, 0.1), ("paper", 1.0)])
def test_gamma_rules(gamma, eps):
    assert resolve_gamma(gamma, eps) == config_resolve_gamma(gamma, eps)
    expected = {"paper": math.sqrt(7.0 / eps), "scale_free": math.sqrt(7.0) / eps}.get(gamma, gamma)
    assert resolve_gamma(gamma, eps) == pytest.approx(expected)


def test_band_weight_is_zero_outside_the_band_and_one_at_the_standoff():
    d = np.array([0.05, 0.07, 0.1, 0.15, 0.1500001])
    f = band_weight(d, 0.1, 0.04, 0.05, gamma=10.0)
    assert f[0] == 0.0 and f[-1] == 0.0 and f[2] == 1.0
    assert f[1] == pytest.approx(math.exp(-0.5 * 100 * 0.03**2))


def test_link_weight_pieces():
    f = link_weight(np.array([0.0, 0.2, 0.2 + 0.18, 2.0, 2.0001]), 0.2, 2.0)
    assert f[0] == f[1] == 1.0 and f[-1] == 0.0
    assert f[2] == pytest.approx(math.exp(-0.5)) and f[3] == pytest.approx(math.exp(-5.0))


def test_band_weight_evaluates_the_band_only_and_keeps_the_layout():
    """band_weight equals the dense formula exp(-gamma^2 (d - r)^2 / 2) times the band, bit for
    bit, on a target-major array (as the coordinator passes it), a C-ordered one and a scalar."""
    rng = np.random.default_rng(3)
    dist = np.abs(rng.normal(0.3, 0.4, (5, 700))).T  # (700, 5) target-major view
    dist[0, 0], dist[1, 1] = 0.2, 0.5  # the band's two edges
    off = dist - 0.3
    dense = np.exp((-0.5 * 26.0**2) * (off * off)) * in_band(dist, 0.3, 0.1, 0.2)
    got = band_weight(dist, 0.3, 0.1, 0.2, 26.0)
    assert np.array_equal(got, dense) and got.strides == dist.strides and got[0, 0] > 0 and got[1, 1] > 0
    assert np.array_equal(band_weight(np.ascontiguousarray(dist), 0.3, 0.1, 0.2, 26.0), dense)
    assert band_weight(0.3, 0.3, 0.1, 0.2, 26.0) == 1.0 and band_weight(0.6, 0.3, 0.1, 0.2, 26.0) == 0.0
    for a in (dist, np.ones((3, 4, 2)).transpose(2, 0, 1), np.ones(4)):
        z = zeros_as(a)
        assert z.shape == a.shape and z.strides == a.strides and not z.any()
