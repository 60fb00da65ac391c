"""`swarm sim`: the run in one process, on the in-process bus, no zenoh: the reference run.

The very node classes of `swarm up` (worldsim.node.WorldNode, coordinator.node.
CoordinatorNode, one swarm.agent.AgentNode + AgentLink per agent) run in lockstep on a
swarm.bus.LocalBus: the same keys, the same bytes, delivery in a deterministic order. The
order of a step is theirs (DESIGN §2: targets(k) and pose(k) in, waypoint(k) and report(k)
out, the agents move and publish pose(k+1), the world advances on report(k)); this module
only schedules them: deliver every queued message, let the coordinator plan step k once its
snapshot is complete, let the world end step k. The log, written by the world-sim's
recorder path, is the log a distributed lockstep run of the same scenario and seed writes.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from coordinator.node import CoordinatorNode
from coordinator.stepper import StepResult
from swarm import membership
from swarm import protocol as P
from swarm.agent import AgentLink, AgentNode
from swarm.bus import LocalBus, close_all
from swarm.run.progress import Progress
from swarm.scenario import Scenario
from swarm.sensor import Sensor
from worldsim.node import WorldNode
from worldsim.recorder import Recorder

# on_step(k, result, agent positions (n, d) after step k, target positions (m, d) of step k)
StepCallback = Callable[[int, StepResult, np.ndarray, np.ndarray], None]


@dataclass(frozen=True)
class SimResult:
    reports: list[P.StepReport]
    agent_positions: np.ndarray  # (n, d) after the last step
    target_positions: np.ndarray  # (m, d) after the last step
    truths: dict[int, P.TruthReport] = field(default_factory=dict)  # estimation runs, by step


class _Swarm:
    """The run's nodes on one LocalBus. The nodes' own stop event is never set: the run's
    is checked between two steps, so a log being written stays whole."""

    def __init__(self, sc: Scenario, run: str, recorder: Recorder | None, start_ns: int) -> None:
        self.bus = LocalBus()
        never = threading.Event()
        self.world = WorldNode(self.bus, sc, run, "lockstep", never, recorder, start_ns)
        self.coordinator = CoordinatorNode(self.bus, sc, run, "lockstep", never)
        self.agents, self.tokens = [], []
        sensor = Sensor.of(sc)
        for i, (position, speed) in enumerate(zip(sc.initial_agent_positions(), sc.agent_speeds())):
            self.tokens.append(membership.declare_alive(self.bus, run, "agent", i))
            node = AgentNode(i, tuple(float(v) for v in position), float(speed), sc.dt, sensor=sensor)
            self.agents.append(AgentLink(node, self.bus, run))

    def positions(self) -> np.ndarray:
        return np.array([link.node.position for link in self.agents], dtype=float)

    def step(self, k: int) -> tuple[StepResult, np.ndarray]:
        """Step k: plan (the snapshot is complete: every message was delivered), deliver the
        waypoints and the report, let the world end the step, deliver its state."""
        snap = self.coordinator.ready_snapshot(k)
        if snap is None:
            raise RuntimeError(f"step {k}: the coordinator has no complete snapshot after "
                               "every message was delivered")
        res = self.coordinator.step(k, snap)
        self.bus.drain()
        truth = self.world.world.targets()  # the targets of step k (the world's, not the coordinator's)
        if not self.world.poll(k):
            raise RuntimeError(f"step {k}: the world-sim got no report")
        self.bus.drain()
        return res, truth

    def close(self) -> None:
        for link in self.agents:
            link.close()
        self.coordinator.close()
        self.world.close()
        close_all(self.tokens)


def run_sim(sc: Scenario, *, run: str = "sim", log: str | os.PathLike | None = None,
            on_step: StepCallback | None = None, progress: bool | None = None,
            stop: threading.Event | None = None, start_ns: int | None = None,
            inputs: list | None = None) -> SimResult:
    """Run the scenario in one process; ``log``: record it to this MCAP file (the clock is
    simulated: step k at start_ns + k * dt, start_ns default now). ``stop`` (set from a
    signal handler, say) ends the run between two steps, so the log stays whole. ``inputs``: a
    list that gets the planner's input of every step (coordinator.node.CoordinatorNode.inputs)."""
    start_ns = time.time_ns() if start_ns is None else int(start_ns)
    recorder = None
    if log is not None:
        recorder = Recorder(log, scenario_text=sc.text, scenario_name=sc.name, run=run,
                            clock="sim", start_ns=start_ns).open()
    swarm = None
    try:
        swarm = _Swarm(sc, run, recorder, start_ns)
        swarm.coordinator.inputs = inputs
        return _run(swarm, sc, on_step, Progress(sc.steps, sc.name, enabled=progress), stop)
    finally:
        if swarm is not None:
            swarm.close()
        if recorder is not None:
            recorder.close()


def _run(swarm: _Swarm, sc: Scenario, on_step: StepCallback | None, bar: Progress,
         stop: threading.Event | None) -> SimResult:
    swarm.world.publish_state()
    swarm.bus.drain()
    reports: list[P.StepReport] = []
    try:
        for k in range(sc.steps):
            if stop is not None and stop.is_set():
                break
            res, targets = swarm.step(k)
            reports.append(res.report)
            if on_step is not None:
                on_step(k, res, swarm.positions(), targets)
            bar.update(k + 1, res.report.status)
    finally:  # also on an error: the ticker stops before the error is printed
        bar.close()
    swarm.world.finish()
    swarm.bus.drain()
    return SimResult(reports=reports, agent_positions=swarm.positions(),
                     target_positions=swarm.world.world.targets(), truths=dict(swarm.world.truths))
