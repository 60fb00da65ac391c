"""One planning step of a run: what the coordinator node (coordinator.node, in `swarm sim`
on the in-process bus and in the coordinator process on zenoh alike) calls every step.
The waypoints come back clipped to each agent's reach, so an ideal agent lands on them bit
for bit; nothing downstream clips again.

The team may shrink (a lost agent) or grow again: the planner is called with the live agents
only, in increasing id order, with their own speeds.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from coordinator.solvers.fast_step import cvxpy_solver
from coordinator.from_scenario import planner_config
from coordinator.planner import Planner, PlanReport
from swarm.kinematics import step_toward_all
from swarm.protocol import StepReport
from swarm.scenario import Scenario


@dataclass(frozen=True)
class StepResult:
    waypoints: np.ndarray  # (n, d) rows in the order of `agent_ids`; reachable exactly
    report: StepReport
    plan: PlanReport


class RunPlanner:
    """Plans the steps of one scenario's run."""

    def __init__(self, scenario: Scenario, time_limit_s: float | None = None) -> None:
        """time_limit_s: a budget per solve (realtime: about dt). A solve cut short is judged by
        the same exact verification as any other; one that fails it leads down the planner's
        fallback ladder (shrink, re-solve, hold)."""
        self.scenario = scenario
        self.config = with_time_limit(planner_config(scenario), time_limit_s)
        self.planner = Planner(self.config)
        self._subsets: dict[tuple[int, ...], Planner] = {}  # per-target k on a subset of the targets
        self.speeds = np.asarray(scenario.agent_speeds(), dtype=float)

    def _planner_for(self, target_ids: tuple[int, ...] | None) -> Planner:
        """The planner for these of the scenario's targets (estimation runs plan for the targets
        fixed so far): the run's own, unless k-coverage gives each target its own k and only
        some of them are planned for (then one planner per subset, kept)."""
        cov = self.config.coverage
        if target_ids is None or cov is None or isinstance(cov.k, int) or len(target_ids) == len(cov.k):
            return self.planner
        ks = tuple(cov.k[j] for j in target_ids)
        if ks not in self._subsets:
            self._subsets[ks] = Planner(replace(self.config, coverage=replace(cov, k=ks)))
        return self._subsets[ks]

    def plan(self, step: int, t_ns: int, agent_ids: tuple[int, ...], positions: np.ndarray,
             targets: np.ndarray, *, lost: tuple[int, ...] = (), data_age_ms: float | None = None,
             dropped: tuple[tuple[str, int], ...] = (), covariances: np.ndarray | None = None,
             target_ids: tuple[int, ...] | None = None) -> StepResult:
        """Plan step `step` for the agents `agent_ids` (increasing) at `positions` (n, d).
        covariances (m, d, d): the targets' PRIOR position covariances for the step's
        measurements (the filter's prediction); required by min_trace_covariance, else ignored.
        target_ids: which of the scenario's targets the rows of `targets` are (None: all)."""
        speeds = self.speeds[list(agent_ids)]
        planner = self._planner_for(target_ids)
        plan = planner.step(positions, targets, speeds=speeds, covariances=covariances)
        # clip to the reachable set so an ideal agent lands on the waypoint bit for bit
        waypoints = step_toward_all(positions, plan.waypoints, speeds * self.config.dt)
        report = to_message(step, t_ns, plan.report, agent_ids, waypoints, lost, data_age_ms, dropped)
        return StepResult(waypoints=waypoints, report=report, plan=plan.report)


    def hold(self, step: int, t_ns: int, agent_ids: tuple[int, ...], positions: np.ndarray, why: str, *,
             lost: tuple[int, ...] = (), data_age_ms: float | None = None,
             dropped: tuple[tuple[str, int], ...] = ()) -> StepResult:
        """Every agent holds its position (status "hold:<why>"), without a solve: what a step is
        when there is nothing to plan for (an estimation run before any target's first fix)."""
        plan = PlanReport(status=f"hold:{why}", mode="acquire", objective=None, objective_linear=None,
                          lambda2_visibility=None, lambda2_visibility_linear=None, lambda2_network=None,
                          lambda2_network_linear=None, lambda2_targets=(), observers=(), min_distance=None,
                          solve_ms=0.0, solver_ms=None, backtracks=0)
        waypoints = np.array(positions, dtype=float)
        report = to_message(step, t_ns, plan, agent_ids, waypoints, lost, data_age_ms, dropped)
        return StepResult(waypoints=waypoints, report=report, plan=plan)


def with_time_limit(config, time_limit_s: float | None):
    """Add Clarabel's time_limit (s) to the solver options, unless the scenario set one.
    With "auto"/"FAST" the options go to the Clarabel fallback, so they get it too."""
    solver = config.solver
    if (time_limit_s is None or cvxpy_solver(solver.name).upper() != "CLARABEL"
            or "time_limit" in solver.options_dict()):
        return config
    return replace(config, solver=replace(solver, options=(*solver.options, ("time_limit", float(time_limit_s)))))


def to_message(step: int, t_ns: int, r: PlanReport, agent_ids, waypoints, lost, data_age_ms, dropped) -> StepReport:
    return StepReport(
        step=step, t_ns=t_ns, status=r.status, objective=r.objective,
        lambda2_visibility=r.lambda2_visibility, lambda2_visibility_linear=r.lambda2_visibility_linear,
        lambda2_network=r.lambda2_network, lambda2_network_linear=r.lambda2_network_linear,
        lambda2_targets=tuple(float(v) for v in r.lambda2_targets), observers=tuple(r.observers),
        min_distance=r.min_distance, solve_ms=float(r.solve_ms), backtracks=int(r.backtracks),
        guarantees=tuple(sorted(r.guarantees.items())), agents=tuple(int(i) for i in agent_ids),
        lost=tuple(lost), data_age_ms=data_age_ms, dropped=tuple(dropped),
        waypoints=tuple(tuple(float(v) for v in row) for row in waypoints),
        network_certificate=r.network_certificate or "")
