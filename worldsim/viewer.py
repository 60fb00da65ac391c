"""What the viewer channels show for one step: the exact (band) visibility weights, the
network weights and the sensing band, computed from the scenario with the same formulas the
planner's weights use (swarm.visibility), so the picture is what the guarantees measured.

Estimation runs (issue #15): ``estimation`` turns the step's TargetEstimates and Measurements
into the arrays the scene draws (worldsim.foxglove.EstimationScene): the tracked targets'
estimates and position covariance blocks, and every reading as a segment from the pose the
agent measured from (``measurement_segments``)."""

from __future__ import annotations

from typing import Iterable

import numpy as np

from swarm import protocol as P
from swarm.scenario import NetworkSpec, Scenario, SensingSpec
from swarm.visibility import band_weight, distances, network_matrix, resolve_gamma
from worldsim.foxglove import EstimationScene


class ViewerModel:
    def __init__(self, scenario: Scenario) -> None:
        self.sensing: SensingSpec = scenario.sensing
        self.network: NetworkSpec | None = scenario.network
        self.dim = scenario.dim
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

    def estimation(self, estimates: P.TargetEstimates | None,
                   measurements: Iterable[P.Measurement]) -> EstimationScene:
        """The scene's view of an estimation step: ``estimates`` (None: none came) and the
        step's measurements; bearing rays are as long as the band's outer radius."""
        d = self.dim
        if estimates is None or not estimates.tracked:
            tracked, positions, cov = np.zeros(0, dtype=bool), np.zeros((0, d)), np.zeros((0, d, d))
        else:
            m = len(estimates.tracked)
            tracked = np.array(estimates.tracked, dtype=bool)
            positions = np.asarray(estimates.positions, dtype=float).reshape(m, d)
            cov = np.asarray(estimates.covariances, dtype=float).reshape(m, 2 * d, 2 * d)[:, :d, :d]
        starts, ends, points = measurement_segments(measurements, d, self.band[1])
        return EstimationScene(tracked, positions, cov, starts, ends, points)


def _directions(azimuth: np.ndarray, elevation: np.ndarray | None) -> np.ndarray:
    """Unit lines of sight (k, d) from azimuth (and elevation: R^3) in radians."""
    if elevation is None:
        return np.stack([np.cos(azimuth), np.sin(azimuth)], axis=1)
    c = np.cos(elevation)
    return np.stack([c * np.cos(azimuth), c * np.sin(azimuth), np.sin(elevation)], axis=1)


def measurement_segments(measurements: Iterable[P.Measurement], dim: int, ray_length: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every reading of ``measurements`` as a segment from the pose it was measured from:
    (starts (k, d), ends (k, d), measured points (p, d)). position: z is the target's offset,
    the end is pose + z; range_bearing: pose + range * u(azimuth, elevation); bearing: a ray
    pose + ray_length * u. The first two are points too (a bearing has none). Readings of
    another dimension than ``dim`` are left out."""
    origins: dict[str, list[np.ndarray]] = {}
    values: dict[str, list[np.ndarray]] = {}
    for msg in measurements:
        if not msg.values or len(msg.position) != dim:
            continue
        z = np.asarray(msg.values, dtype=float)
        origins.setdefault(msg.model, []).append(np.broadcast_to(np.asarray(msg.position, dtype=float),
                                                                 (len(z), dim)))
        values.setdefault(msg.model, []).append(z)
    starts, ends, points = [np.zeros((0, dim))], [np.zeros((0, dim))], [np.zeros((0, dim))]
    for model, rows in values.items():
        z, o = np.concatenate(rows), np.concatenate(origins[model])
        if model == "position":
            end = o + z
        else:
            angles = z if model == "bearing" else z[:, 1:]
            u = _directions(angles[:, 0], angles[:, 1] if dim == 3 else None)
            end = o + (ray_length if model == "bearing" else z[:, :1]) * u
        starts.append(o)
        ends.append(end)
        if model != "bearing":
            points.append(end)
    return np.concatenate(starts), np.concatenate(ends), np.concatenate(points)
