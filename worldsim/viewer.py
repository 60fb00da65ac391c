"""What the viewer channels show for one step: the exact (band) visibility weights, the
network weights and the sensing band, computed from the scenario with the planner's own
weight functions (coordinator.weights), so the picture is what the guarantees measured."""

from __future__ import annotations

import numpy as np

from coordinator.from_scenario import planner_config
from coordinator.weights import network_weights, target_weights
from swarm.scenario import Scenario


class ViewerModel:
    def __init__(self, scenario: Scenario) -> None:
        self.config = planner_config(scenario)
        s = self.config.sensing
        self.band = (s.standoff - s.tolerance_low, s.standoff + s.tolerance_high)

    def weights(self, agents: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        vis = target_weights(agents, targets, self.config.sensing, outside=0.0).f
        net = network_weights(agents, self.config.network).f if self.config.network else None
        return vis, net
