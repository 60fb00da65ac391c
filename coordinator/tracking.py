"""The coordinator's targets in an estimation run (issue #15): a filter per target
(coordinator.estimation.TargetFilter) fed by the agents' measurements; the planner plans
from its estimates. The coordinator never receives the targets' true states.

Each step: the measurements of step k (one Measurement per live agent, in agent-id order,
each a row per target it saw) are checked against the scenario (its model, its dimension,
target ids that exist; a bad one is dropped and counted, its agent's rows are not used),
stacked, and given to the filter at the step's time. ``plan_inputs`` are what the planner
takes: the tracked targets' positions predicted to the end of the step (x + dt v: the agents
reach their waypoints at time k + 1, when the targets are there) and the prior covariance
of those positions for the next step's measurements (the filter's prediction by dt), which
the objective min_trace_covariance shrinks.
"""

from __future__ import annotations

import numpy as np

from coordinator.estimation import TargetFilter
from swarm import protocol as P
from swarm.inbox import DropCounter
from swarm.scenario import Scenario


class Tracker:
    def __init__(self, scenario: Scenario, drops: DropCounter) -> None:
        if scenario.measurement is None or scenario.estimation is None:
            raise ValueError(f"{scenario.source}: a Tracker needs the scenario's [measurement] table")
        self.sc, self.drops = scenario, drops
        self.model = scenario.measurement
        self.size = self.model.size(scenario.dim)
        self.filter = TargetFilter(scenario.measurement, scenario.estimation, scenario.dim, scenario.n_targets)
        self.t0_ns: int | None = None
        self.last_ns: int | None = None  # the filter's time

    def usable(self, msg: P.Measurement) -> bool:
        """A measurement the filter can take (else it is counted and dropped)."""
        if msg.model != self.model.model:
            self.drops.drop("measurement_model", f"agent {msg.agent_id}: {msg.model}, expected {self.model.model}")
        elif len(msg.position) != self.sc.dim:
            self.drops.drop("bad_dim", f"agent {msg.agent_id}: a {len(msg.position)}-D measurement pose")
        elif any(j >= self.sc.n_targets for j in msg.target_ids):
            self.drops.drop("unknown_target", f"agent {msg.agent_id}: targets {msg.target_ids}")
        else:
            return True
        return False

    def update(self, t_ns: int, measurements: list[P.Measurement]) -> None:
        """The filter at time t_ns after these measurements (agent-id order). A measurement of
        a state older than the filter's (realtime: one that arrived after a newer one was
        used) is dropped and counted; the filter never goes back in time."""
        if self.t0_ns is None:
            self.t0_ns = int(t_ns)
        d = self.sc.dim
        last = self.last_ns
        t_ns = int(t_ns) if last is None else max(int(t_ns), last)
        fresh = []
        for m in measurements:
            if last is not None and m.t_ns < last:
                self.drops.drop("stale_measurement", f"agent {m.agent_id} step {m.step}")
            else:
                fresh.append(m)
        self.last_ns = t_ns
        rows = [m for m in fresh if m.target_ids and self.usable(m)]
        if rows:
            sensors = np.concatenate([np.tile(np.asarray(m.position, dtype=float), (len(m.target_ids), 1))
                                      for m in rows])
            idx = np.concatenate([np.asarray(m.target_ids, dtype=np.int64) for m in rows])
            z = np.concatenate([np.asarray(m.values, dtype=float).reshape(-1, self.size) for m in rows])
        else:
            sensors, idx, z = np.zeros((0, d)), np.zeros(0, dtype=np.int64), np.zeros((0, self.size))
        self.filter.step((int(t_ns) - self.t0_ns) / 1e9, sensors, idx, z)

    def plan_inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tracked target indices, their positions predicted to the next step (m', d), the prior
        covariance of those positions (m', d, d))."""
        f, d, dt = self.filter, self.sc.dim, self.sc.dt
        idx = np.flatnonzero(f.tracked)
        ahead = f.mean[idx, :d] + dt * f.mean[idx, d:]
        return idx, ahead, f.predicted_position_cov(dt)[idx]

    def message(self, step: int, t_ns: int) -> P.TargetEstimates:
        f, d = self.filter, self.sc.dim
        return P.TargetEstimates(
            step=step, t_ns=t_ns, tracked=tuple(bool(b) for b in f.tracked),
            positions=tuple(tuple(float(v) for v in row) for row in f.mean[:, :d]),
            velocities=tuple(tuple(float(v) for v in row) for row in f.mean[:, d:]),
            covariances=tuple(tuple(float(v) for v in c.ravel()) for c in f.cov))
