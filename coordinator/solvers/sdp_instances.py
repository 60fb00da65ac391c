"""Planner-like SDP steps for the tests and benchmarks of the SDP fast path: the planner's
weights (coordinator.weights) at given positions, turned into a ProblemShape and a StepData
the way the planner's StepData will be (sparse pair sets from a k-d tree, never an n x n
Python loop). Not used by the planner itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from coordinator import graph
from coordinator.config import NetworkConfig, SensingConfig
from coordinator.shape import ProblemShape
from coordinator.solvers.data import BandCaps, Linear, NetworkLmi, PairCones, PairLinear, PairRows, StepData
from coordinator.solvers.outcome import OFF

SENSING = SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free", agent_agent=1.0)


@dataclass(frozen=True)
class Spec:
    """What the step holds: network (q_min, q_max) or None; collision d_min or None (push:
    soft rows for the pairs closer than d_min); k for k-coverage (method) or None; links: pair
    cones on the links that can pass q_max within the step and a few random capped pairs;
    band: how many observed pairs get band caps; acquire: coverage not held yet (seen rows);
    objective; tails > 0: the objective's own visibility LMI on weights with that share of the
    Gaussian tails (ProblemShape.objective_tails); share: b_cov = share x the value now."""

    network: tuple[float, float] | None = None
    d_min: float | None = None
    push: bool = False
    k: int | None = None
    method: str = "sum_smallest"
    links: bool = False
    band: int = 0
    acquire: bool = False
    objective: str = "max_lambda2_visibility"
    tails: float = 0.0
    share: float = 0.5  # b_cov = share x the coverage guarantee's value now


def shape_of(n: int, m: int, d: int, spec: Spec) -> ProblemShape:
    return ProblemShape(n=n, m=m, d=d, formulation="sdp", objective=spec.objective, agent_agent=1.0,
                        network=spec.network is not None, coverage_ks=None if spec.k is None else (spec.k,) * m,
                        coverage_method=spec.method, collision=spec.d_min is not None, link_cones=spec.links,
                        objective_tails=spec.tails > 0.0)


def step_data(x: np.ndarray, o: np.ndarray, rho: np.ndarray, spec: Spec, rng) -> StepData:
    """The StepData of one step at agents x (n, d), targets o (m, d), step bounds rho (n,)."""
    from coordinator.weights import network_weights, target_band, target_weights

    band, seen = target_band(x, o, SENSING)
    at = Linear(band.f, band.g)
    if spec.k is not None:
        value = min(graph.smallest_combination_weight(band.f[:, j], spec.k) for j in range(o.shape[0]))
    else:
        value = graph.lambda2(graph.visibility_laplacian(band.f, np.ones((x.shape[0],) * 2) - np.eye(x.shape[0])))
    b_cov = OFF if spec.acquire or value <= 0.0 else spec.share * value
    network = links = None
    if spec.network is not None:
        w = network_weights(x, NetworkConfig(*spec.network))
        lam = graph.lambda2(graph.laplacian(w.f))
        network = NetworkLmi(PairLinear(w.f, w.g), 0.5 * lam if lam > 1e-9 else OFF)
        if spec.links:
            links = _links(x, rho, spec.network[1], rng)
    b_seen = None
    if spec.acquire:
        total = band.f.sum(axis=0)
        b_seen = np.where(total > 0.0, np.minimum(1e-4, 0.5 * total), OFF)
    obj = None
    if spec.tails > 0.0:
        w = target_weights(x, o, SENSING, outside=spec.tails)
        obj = Linear(w.f, w.g)
    return StepData(rho=rho, at=at, b_cov=b_cov, acquire=spec.acquire, obj=obj, seen=at if spec.acquire else None,
                    b_seen=b_seen, network=network, links=links, band=_band(x, o, rho, seen, spec.band, rng),
                    collision=None if spec.d_min is None else _collision(x, rho, spec.d_min, spec.push))


def _pairs(x: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    ij = cKDTree(x).query_pairs(reach, output_type="ndarray")
    return ij[:, 0].astype(int), ij[:, 1].astype(int)


def _links(x: np.ndarray, rho: np.ndarray, q_max: float, rng) -> PairCones:
    """Cones on the links that can pass q_max within the step (cap (1 - 1e-4) q_max) and on a
    few random close pairs (a cap a step can reach)."""
    i, j = _pairs(x, q_max)
    p = x[i] - x[j]
    dist = np.linalg.norm(p, axis=1)
    risky = dist + rho[i] + rho[j] > q_max
    reach = dist + rng.uniform(0.2, 1.0, i.size) * (rho[i] + rho[j])  # a cap the step can reach
    cap = np.where(risky, np.maximum((1 - 1e-4) * q_max, dist), reach)
    on = risky | (rng.random(i.size) < min(1.0, 20.0 / max(i.size, 1)))
    return PairCones(i[on], j[on], p[on], cap[on], np.zeros(int(on.sum()), dtype=bool))


def _collision(x: np.ndarray, rho: np.ndarray, d_min: float, push: bool) -> PairRows:
    """Rows for the pairs that can meet within the step (as coordinator.step_rows.collision_rows)."""
    i, j = _pairs(x, d_min + 2.0 * float(rho.max()))
    p = x[i] - x[j]
    dist = np.linalg.norm(p, axis=1)
    keep = (dist <= d_min + rho[i] + rho[j]) & (dist > 0.0)
    i, j, p, dist = i[keep], j[keep], p[keep], dist[keep]
    rhs = np.minimum(d_min, dist) - dist
    close = dist < d_min
    pushes = np.where(close, d_min - dist, OFF) if push and close.any() else None
    return PairRows(i, j, p / dist[:, None], rhs, pushes, 10.0 / d_min if pushes is not None else 0.0)


def _band(x: np.ndarray, o: np.ndarray, rho: np.ndarray, seen: np.ndarray, count: int, rng) -> BandCaps | None:
    """Band caps on `count` random observed pairs (as coordinator.step_rows.band_caps)."""
    agent, target = np.nonzero(seen)
    if count == 0 or agent.size == 0:
        return None
    pick = rng.choice(agent.size, min(count, agent.size), replace=False)
    a, t = agent[pick], target[pick]
    p = x[a] - o[t]
    dist = np.linalg.norm(p, axis=1)
    r, lo, hi = SENSING.standoff, SENSING.tolerance_low, SENSING.tolerance_high
    return BandCaps(a, t, p, p / dist[:, None], np.maximum((1 - 1e-4) * (r + hi), dist),
                    np.minimum((1 + 1e-4) * (r - lo), dist) - dist)
