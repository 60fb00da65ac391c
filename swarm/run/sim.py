"""The whole loop in one process, no zenoh: the reference run.

One step k, exactly as in the distributed lockstep mode (DESIGN §2): the world's targets(k)
and every agent's pose(k) go to the planner; it returns waypoint(k) for every agent and
report(k); each ideal agent moves onto its waypoint (swarm.kinematics.step_toward_all); the
world, on report(k), advances the targets by dt given the waypoints and publishes
targets(k+1). The bus messages of every step can be handed to a `sink` (the recorder).
"""

from __future__ import annotations

import threading

from dataclasses import dataclass
from typing import Callable

import numpy as np

from coordinator.stepper import RunPlanner
from swarm import protocol as P
from swarm.kinematics import step_toward_all
from swarm.run.progress import Progress
from swarm.scenario import Scenario
from worldsim.world import World

Sink = Callable[[str, bytes, int], None]  # (key, msgpack bytes, t_ns)


@dataclass(frozen=True)
class SimResult:
    reports: list[P.StepReport]
    agent_positions: np.ndarray  # (n, d) after the last step
    target_positions: np.ndarray  # (m, d) after the last step


def run_sim(sc: Scenario, *, run: str = "sim", sink: Sink | None = None, on_step: Callable | None = None,
            progress: bool | None = None, stop: threading.Event | None = None) -> SimResult:
    """Run the scenario in one process; ``stop`` (set from a signal handler, say) ends it
    between two steps, so a log being written stays whole."""
    world = World(sc)
    planner = RunPlanner(sc)
    ids = tuple(range(sc.n_agents))
    speeds = sc.agent_speeds()
    x = sc.initial_agent_positions()
    reports: list[P.StepReport] = []
    bar = Progress(sc.steps, sc.name, enabled=progress)
    for k in range(sc.steps):
        if stop is not None and stop.is_set():
            break
        targets, t_ns = world.targets(), world.time_ns
        if sink is not None:
            _emit_inputs(sink, run, k, t_ns, world.dt_ns, ids, x, speeds, targets)
        res = planner.plan(k, t_ns, ids, x, targets)
        if sink is not None:
            _emit_outputs(sink, run, k, t_ns, ids, res)
        x = step_toward_all(x, res.waypoints, speeds * sc.dt)
        world.advance(res.waypoints)
        reports.append(res.report)
        if on_step is not None:
            on_step(k, res, x, targets)
        bar.update(k + 1, res.report.status)
    bar.close()
    return SimResult(reports=reports, agent_positions=x, target_positions=world.targets())


def _emit_inputs(sink: Sink, run, k, t_ns, dt_ns, ids, x, speeds, targets) -> None:
    sink(P.clock_key(run), P.Clock(step=k, t_ns=t_ns, dt_ns=dt_ns, mode="lockstep").encode(), t_ns)
    sink(P.targets_key(run), P.TargetStates(step=k, t_ns=t_ns, positions=_rows(targets)).encode(), t_ns)
    for i, pos in zip(ids, x):
        pose = P.AgentPose(agent_id=i, step=k, t_ns=t_ns, position=tuple(float(v) for v in pos),
                           waypoint_step=k - 1, speed=float(speeds[i]))
        sink(P.pose_key(run, i), pose.encode(), t_ns)


def _emit_outputs(sink: Sink, run, k, t_ns, ids, res) -> None:
    hold = res.plan.status.startswith("hold")
    for i, wp in zip(ids, res.waypoints):
        msg = P.Waypoint(agent_id=i, step=k, t_ns=t_ns, position=tuple(float(v) for v in wp), hold=hold)
        sink(P.waypoint_key(run, i), msg.encode(), t_ns)
    sink(P.report_key(run), res.report.encode(), t_ns)


def _rows(arr: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in arr)
