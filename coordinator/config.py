"""Planner configuration: frozen dataclasses, validated on construction.

Distances are in the scenario's length unit, times in seconds, speeds in length/s.
The scenario file (swarm/scenario.py) is parsed into these; the planner takes nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from coordinator.errors import ConfigError
# One vocabulary with the scenario file: the solver's dataclass (and its default, "auto") and
# the gamma rules are the scenario's own (swarm.scenario, swarm.visibility: pure leaves).
from swarm.measurement import MeasurementModel
from swarm.scenario import EDGE_CONNECTIVITY, SensingSpec
from swarm.scenario import SolverSpec as SolverConfig  # noqa: F401  (re-exported)
from swarm.visibility import GAMMA_RULES, resolve_gamma  # noqa: F401  (re-exported)

FORMULATIONS = ("sdp", "socp")
COVERAGE_METHODS = ("combinations", "sum_smallest")
NETWORK_METHODS = ("lmi", "spanning_tree")


@dataclass(frozen=True)
class SensingConfig:
    """Agent-target visibility f_V^t (eq. 9) and agent-agent visibility f_V^a.

    standoff       r: the desired agent-target distance.
    tolerance_low  eps_l: an agent observes a target when r - eps_l <= d <= r + eps_u.
    tolerance_high eps_u.
    gamma          "paper" (sqrt(7/eps), the paper's rule), "scale_free" (sqrt(7)/eps), or a number.
    agent_agent    f_V^a: a constant in [0, 1] (0: no agent-agent edges, 1: the paper's timing runs)
                   or "potential" (a Gaussian like f_V^t with agent_standoff/agent_tolerance).
    cutoff         True: f_V^t is 0 outside the band in the optimised model (eq. 9 as printed).
                   False: Gaussian tails everywhere (agents that see nothing still feel a pull).
                   The guarantees are always counted with the band.
    acquire_tails  while coverage does not hold yet, the Gaussian outside the band is kept at
                   this fraction (0: none): agents that see nothing feel a weak pull toward the
                   targets without the tails outweighing real, in-band tracks.
    track_tails    while coverage holds (SDP, visibility objective): the objective's visibility
                   graph keeps the Gaussian outside the band at this fraction, so an agent whose
                   tracks are redundant still feels the targets it does not see; the coverage
                   guarantee is a second LMI on the band weights (0: one LMI, band weights).
    """

    standoff: float = 0.1
    tolerance_low: float = 0.04
    tolerance_high: float = 0.04
    gamma: str | float = "paper"
    agent_agent: str | float = 0.0
    agent_standoff: float = 0.1
    agent_tolerance: float = 0.04
    cutoff: bool = True
    acquire_tails: float = SensingSpec.acquire_tails  # the scenario's defaults, held there once
    track_tails: float = SensingSpec.track_tails

    def __post_init__(self) -> None:
        _positive("sensing.standoff", self.standoff)
        for name in ("acquire_tails", "track_tails"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0.0 <= value <= 1.0):
                raise ConfigError(f"sensing.{name}: expected a number in [0, 1], got {value!r}")
        _positive("sensing.tolerance_low", self.tolerance_low)
        _positive("sensing.tolerance_high", self.tolerance_high)
        if isinstance(self.gamma, str):
            if self.gamma not in GAMMA_RULES:
                raise ConfigError(f"sensing.gamma: expected one of {GAMMA_RULES} or a positive number, got {self.gamma!r}")
        else:
            _positive("sensing.gamma", self.gamma)
        if isinstance(self.agent_agent, str):
            if self.agent_agent != "potential":
                raise ConfigError(f"sensing.agent_agent: expected a number in [0, 1] or 'potential', got {self.agent_agent!r}")
        elif not (0.0 <= float(self.agent_agent) <= 1.0):
            raise ConfigError(f"sensing.agent_agent: expected a number in [0, 1] or 'potential', got {self.agent_agent!r}")
        _positive("sensing.agent_standoff", self.agent_standoff)
        _positive("sensing.agent_tolerance", self.agent_tolerance)

    @property
    def gamma_value(self) -> float:
        """gamma as a number: the paper's rule uses eps = mean of the two tolerances."""
        return resolve_gamma(self.gamma, 0.5 * (self.tolerance_low + self.tolerance_high))

    @property
    def agent_gamma_value(self) -> float:
        return resolve_gamma(self.gamma, self.agent_tolerance)


@dataclass(frozen=True)
class NetworkConfig:
    """Radio link quality f_N (eq. 10): 1 below q_min, exponential decay to q_max, 0 beyond.

    method  "lmi": lambda2(L_N) >= margin as an LMI (eq. 7); "spanning_tree": every link of a
            maximum spanning tree of f_N stays within q_max (a second-order cone per link at
            risk: connected by construction, O(n)).
    edge_connectivity  2 (spanning_tree only): the links that cover the tree's edges are
            kept within q_max as well, so the kept links are 2-edge-connected where the links
            allow (the loss of any one link leaves the team connected).
    """

    q_min: float
    q_max: float
    method: str = "lmi"
    edge_connectivity: int = 1

    def __post_init__(self) -> None:
        _positive("network.q_min", self.q_min)
        if self.method not in NETWORK_METHODS:
            raise ConfigError(f"network.method: expected one of {NETWORK_METHODS}, got {self.method!r}")
        if isinstance(self.edge_connectivity, bool) or self.edge_connectivity not in EDGE_CONNECTIVITY:
            raise ConfigError(f"network.edge_connectivity: expected 1 or 2, got {self.edge_connectivity!r}")
        if self.edge_connectivity == 2 and self.method != "spanning_tree":
            raise ConfigError("network.edge_connectivity: 2 needs method = 'spanning_tree', got method "
                              f"{self.method!r}")
        if not self.q_max > self.q_min:
            raise ConfigError(f"network.q_max: expected a number > q_min = {self.q_min}, got {self.q_max!r}")


@dataclass(frozen=True)
class CoverageConfig:
    """k-coverage (section 6): target j must be observed by at least k[j] agents.

    k       one int for every target, or a tuple with one per target.
    method  "sum_smallest" (the default: O(n) per target, the n-k+1 smallest weights sum > 0)
            or "combinations" (eq. 16-17, exact: a star of C(n, n-k+1) leaves per target; the
            same guarantee, >= k observers; second-order cones for k <= 2, an LMI for k >= 3).
    """

    k: int | tuple[int, ...] = 1
    method: str = "sum_smallest"

    def __post_init__(self) -> None:
        ks = (self.k,) if isinstance(self.k, int) else self.k
        for v in ks:
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"coverage.k: expected a positive integer (or one per target), got {self.k!r}")
        if self.method not in COVERAGE_METHODS:
            raise ConfigError(f"coverage.method: expected one of {COVERAGE_METHODS}, got {self.method!r}")

    def k_per_target(self, m: int) -> tuple[int, ...]:
        if isinstance(self.k, int):
            return (self.k,) * m
        if len(self.k) != m:
            raise ConfigError(f"coverage.k: expected {m} values (one per target), got {len(self.k)}")
        return tuple(self.k)


@dataclass(frozen=True)
class CollisionConfig:
    """Agents keep at least d_min apart (section 7, linearised squared distance)."""

    d_min: float

    def __post_init__(self) -> None:
        _positive("collision.d_min", self.d_min)


@dataclass(frozen=True)
class PlannerConfig:
    """Everything the per-step planner needs.

    dim          2 or 3.
    dt           step length in seconds; agent i may move at most speeds[i] * dt per step.
    speeds       one speed (all agents) or one per agent, length/s.
    formulation  "sdp" (eq. 14 / 17) or "socp" (eq. 20).
    objective    a name in coordinator.objectives.OBJECTIVES.
    margin       "> 0" is implemented as ">= margin" in the convex program.
    max_backtracks  how many times a step whose exact check fails is re-solved with the
                 step bound shrunk by `shrink`, before the planner holds position.
    trust_region while coverage (and separation) hold and the objective maximises t, a step is
                 accepted only if the exact metric gains at least `accept_ratio` times the
                 linearised gain; the step fraction is remembered between steps (shrunk by
                 `shrink` on a rejection, grown by 1/shrink on an acceptance that gained at
                 least 0.75 of the prediction, never below `min_scale`). False: every
                 verified step is taken at the full step bound.
    accept_ratio the least exact/predicted gain of an accepted step, in [0, 1).
    min_scale    the smallest step fraction; a step rejected there is a hold
                 ("hold:no_progress"), which the planner repeats while nothing changes.
    link_cap_rounds  how many times a rejected step that lost radio links (past q_max) or
                 tracks (past the band's edge) is re-solved with those pairs capped, before
                 it is shrunk instead.
    measurement  the agents' sensor model (the scenario's [measurement] table); the objective
                 min_trace_covariance needs it (coordinator.information), the others ignore it.
    """

    dim: int = 2
    dt: float = 0.1
    speeds: float | tuple[float, ...] = 0.1
    formulation: str = "sdp"
    objective: str = "max_lambda2_visibility"
    sensing: SensingConfig = field(default_factory=SensingConfig)
    network: NetworkConfig | None = None
    coverage: CoverageConfig | None = None
    collision: CollisionConfig | None = None
    solver: SolverConfig = field(default_factory=SolverConfig)
    margin: float = 1e-4
    max_backtracks: int = 3
    shrink: float = 0.5
    trust_region: bool = True
    accept_ratio: float = 0.1
    min_scale: float = 1.0 / 256.0
    link_cap_rounds: int = 3
    measurement: MeasurementModel | None = None

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ConfigError(f"dim: expected 2 or 3, got {self.dim!r}")
        _positive("dt", self.dt)
        speeds = (self.speeds,) if isinstance(self.speeds, (int, float)) else self.speeds
        for s in speeds:
            _positive("agents.speed", s)
        if self.formulation not in FORMULATIONS:
            raise ConfigError(f"formulation: expected one of {FORMULATIONS}, got {self.formulation!r}")
        _positive("margin", self.margin)
        if not (isinstance(self.max_backtracks, int) and self.max_backtracks >= 0):
            raise ConfigError(f"max_backtracks: expected an integer >= 0, got {self.max_backtracks!r}")
        if not (0.0 < self.shrink < 1.0):
            raise ConfigError(f"shrink: expected a number in (0, 1), got {self.shrink!r}")
        if not (0.0 <= self.accept_ratio < 1.0):
            raise ConfigError(f"accept_ratio: expected a number in [0, 1), got {self.accept_ratio!r}")
        if not (0.0 < self.min_scale <= 1.0):
            raise ConfigError(f"min_scale: expected a number in (0, 1], got {self.min_scale!r}")
        if not (isinstance(self.link_cap_rounds, int) and self.link_cap_rounds >= 0):
            raise ConfigError(f"link_cap_rounds: expected an integer >= 0, got {self.link_cap_rounds!r}")
        from coordinator.objectives import OBJECTIVES  # registry; imported late to avoid a cycle

        if self.objective not in OBJECTIVES:
            raise ConfigError(f"objective: expected one of {sorted(OBJECTIVES)}, got {self.objective!r}")
        if self.objective == "min_trace_covariance" and not isinstance(self.measurement, MeasurementModel):
            raise ConfigError("measurement: objective min_trace_covariance needs a sensor model (a "
                              "swarm.measurement.MeasurementModel, the scenario's [measurement] table), "
                              f"got {self.measurement!r}")

    def speeds_for(self, n: int) -> tuple[float, ...]:
        if isinstance(self.speeds, (int, float)):
            return (float(self.speeds),) * n
        if len(self.speeds) != n:
            raise ConfigError(f"agents.speed: expected 1 or {n} values (one per agent), got {len(self.speeds)}")
        return tuple(float(s) for s in self.speeds)


def _positive(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name}: expected a positive finite number, got {value!r}")
