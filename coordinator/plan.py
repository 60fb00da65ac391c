"""What the planner returns (Plan, PlanReport) and the state it keeps within and between
steps; input checks. Pure numpy (coordinator.planner re-exports Plan and PlanReport).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coordinator.errors import InputError
from swarm.arrays import as_points
from coordinator.step_rows import NO_PAIRS
from coordinator.weights import Weights


@dataclass(frozen=True)
class PlanReport:
    """Diagnostics of one step. lambda2 values are exact (band weights) unless `_linear`."""

    status: str
    mode: str  # "track" (coverage promised) or "acquire" (coverage not yet held)
    objective: float | None
    objective_linear: float | None
    lambda2_visibility: float | None  # None: not computed (large SOCP or k-coverage teams, graph.visibility_reported)
    lambda2_visibility_linear: float | None
    lambda2_network: float | None
    lambda2_network_linear: float | None
    lambda2_targets: tuple[float, ...]
    observers: tuple[int, ...]
    min_distance: float | None
    solve_ms: float
    solver_ms: float | None  # the solver's own time summed over this step's solves (None: no solve timed)
    backtracks: int
    promised: dict[str, bool] = field(default_factory=dict)
    guarantees: dict[str, bool] = field(default_factory=dict)
    step_scale: float = 1.0  # the fraction of the full step bound the returned step used
    capped_links: int = 0  # radio links held within q_max by a cap in the returned step
    solves: int = 0  # convex solves this step
    trust_scale: float = 1.0  # the step fraction remembered for the next step (trust region)
    network_certificate: str | None = None  # what showed connectivity: lambda2, spanning_tree, two_edge_connected, components


@dataclass(frozen=True)
class Plan:
    waypoints: np.ndarray  # (n, d): where each agent must be at the end of the step
    report: PlanReport


@dataclass(frozen=True)
class _Model:
    """The weights the program is linearised with at this step."""

    at: Weights  # agent-target weights of the coverage guarantee (and of t, unless split)
    obj: Weights  # agent-target weights of the objective's graph (the same object unless split)
    aa: Weights | None  # None where no graph with agent-agent edges is evaluated (SOCP, large)
    net: Weights | None
    info: object | None = None  # information.Expansion at x (min_trace_covariance), else None


@dataclass
class _Memory:
    """What the planner carries between steps for one team shape."""

    scale: float = 1.0  # trust-region fraction of the full step bound
    # links (i, j), i < j, capped at q_max (the network LMI's caps at its cliff)
    capped: tuple[np.ndarray, np.ndarray] = NO_PAIRS
    tree: object | None = None  # step_rows.Tree: the spanning tree kept (network.method "spanning_tree")
    # (positions, their smallest distance) of the last plan: where the next step starts exactly
    # there (a lockstep run), its assessment takes the distance instead of another k-d tree
    spacing: tuple[np.ndarray, float | None] | None = None


@dataclass
class _Ladder:
    """One step's way down the fallback ladder."""

    scale: float
    tracks: np.ndarray  # (n, m) bool: agent-target pairs capped inside the band this step
    backtracks: int = 0
    failures: int = 0
    cap_rounds: int = 0
    solves: int = 0
    solver_ms: float | None = None  # the solver's own time, summed over the solves
    status: str = "hold"
    ratio: float = 1.0  # exact / predicted gain of the last judged candidate
    judged: tuple | None = None  # (new positions, their assessment, band weights f there) of the last judged candidate
    trace: float | None = None  # min_trace_covariance: the exact sum_j tr(P+_j) at the last judged candidate


def _array(name: str, value: object, dim: int) -> np.ndarray:
    """An (n >= 1, dim) array of finite numbers (swarm.arrays.as_points, the one check), a copy."""
    return as_points(value, name, dims=(dim,), min_rows=1, copy=True, error=InputError)
