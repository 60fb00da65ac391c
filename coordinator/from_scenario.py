"""Scenario (swarm.scenario) -> PlannerConfig. The one place the two vocabularies meet."""

from __future__ import annotations

from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig,
                                SensingConfig, SolverConfig)
from coordinator.errors import ConfigError
from swarm.scenario import Scenario


def planner_config(sc: Scenario) -> PlannerConfig:
    s = sc.sensing
    sensing = SensingConfig(standoff=s.standoff, tolerance_low=s.tolerance_low, tolerance_high=s.tolerance_high,
                            gamma=s.gamma, agent_agent=s.agent_agent, agent_standoff=s.agent_standoff,
                            agent_tolerance=s.agent_tolerance, cutoff=s.cutoff,
                            acquire_tails=s.acquire_tails, track_tails=s.track_tails)
    network = (NetworkConfig(sc.network.q_min, sc.network.q_max, sc.network.method, sc.network.edge_connectivity)
               if sc.network else None)
    coverage = None
    if sc.coverage:  # one k for every target stays one number: it then holds for any subset of them
        ks = tuple(sc.coverage.k)
        coverage = CoverageConfig(k=ks[0] if len(set(ks)) == 1 else ks, method=sc.coverage.method)
    collision = CollisionConfig(sc.collision.d_min) if sc.collision else None
    config = PlannerConfig(dim=sc.dim, dt=sc.dt, speeds=tuple(sc.agent_speeds()), formulation=sc.formulation,
                         objective=sc.objective, sensing=sensing, network=network, coverage=coverage,
                         collision=collision, solver=SolverConfig(sc.solver.name, tuple(sc.solver.options)),
                         margin=sc.margin, max_backtracks=sc.max_backtracks, measurement=sc.measurement)
    from coordinator.planner import Planner  # the size guard asks the planner which backend it would build

    try:
        Planner(config).check_size(sc.n_agents, len(sc.targets), sc.initial_agent_positions())
    except ConfigError as exc:
        raise ConfigError(f"{sc.source}: {exc}") from None
    return config
