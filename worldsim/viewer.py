"""What the viewer channels show for one step: the exact (band) visibility weights, the
network weights and the sensing band, computed from the scenario with the same formulas the
planner's weights use (swarm.visibility), so the picture is what the guarantees measured."""

from __future__ import annotations

import numpy as np

from swarm.scenario import NetworkSpec, Scenario, SensingSpec
from swarm.visibility import band_weight, distances, network_matrix, resolve_gamma


class ViewerModel:
    def __init__(self, scenario: Scenario) -> None:
        self.sensing: SensingSpec = scenario.sensing
        self.network: NetworkSpec | None = scenario.network
        s = self.sensing
        self.gamma = resolve_gamma(s.gamma, 0.5 * (s.tolerance_low + s.tolerance_high))
        self.band = (s.standoff - s.tolerance_low, s.standoff + s.tolerance_high)

    def weights(self, agents: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """f_V^t in the band (n, m) and f_N (n, n; None without a network) for agents (n, d)
        and targets (m, d)."""
        s = self.sensing
        vis = band_weight(distances(agents, targets), s.standoff, s.tolerance_low, s.tolerance_high, self.gamma)
        net = network_matrix(agents, self.network.q_min, self.network.q_max) if self.network else None
        return vis, net
