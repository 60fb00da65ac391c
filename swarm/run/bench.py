"""`swarm bench`: coordinator.bench's random instances, or with `--scenario NAME|FILE` the
steps of a lockstep run of a scenario (swarm.run.sim: moving targets, agents that see several
targets, the trust region and backtracks as the run had them), timed back to back with p99,
max and the planner's overhead over the whole run. Here, not in coordinator.bench, because it
runs the in-process simulation (swarm.run is the top layer).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Sequence

import numpy as np

from coordinator.formulation.baseline import baseline_step
from coordinator.bench import build_parser, checked, p90, print_result, run_bench
from coordinator.from_scenario import planner_config
from coordinator.planner import Planner
from swarm.run.sim import run_sim
from swarm.scenario import load_scenario


def scenario_inputs(sc, progress: bool | None = None) -> list[tuple]:
    """Each step's planner input (agent positions, target positions, and in an estimation run
    the estimates' prior covariances and which targets they are) of a lockstep run of sc
    (swarm.run.sim: ideal agents reach their waypoints, the world moves the targets, the
    coordinator plans from what it has: the truth, or its estimates). Steps with nothing to
    plan for (no target fixed yet) are left out."""
    inputs: list = []
    run_sim(sc, progress=progress, inputs=inputs)
    return [i for i in inputs if len(i[1])]


def run_scenario_bench(ns: argparse.Namespace) -> dict:
    """The steps of a lockstep run of ns.scenario (--steps: how many, default the scenario's):
    the run records each step's input, then a fresh planner plans them back to back (the run's
    own plans: the planner is deterministic), then the baseline at the same inputs."""
    sc = load_scenario(ns.scenario).with_overrides(steps=ns.steps)
    config = planner_config(sc)
    speeds = np.asarray(sc.agent_speeds(), dtype=float)
    inputs = scenario_inputs(sc, progress=False if ns.json else None)
    planner = Planner(config)
    times, solver = [], []
    if len({len(i[1]) for i in inputs}) > 1:  # the targets fixed so far changed: time the full set only
        inputs = [i for i in inputs if len(i[1]) == sc.n_targets]
    for x, o, cov, _ids in inputs:
        t0 = time.perf_counter()
        plan = planner.step(x, o, speeds=speeds, covariances=cov)
        times.append(1e3 * (time.perf_counter() - t0))
        if plan.report.solver_ms is not None:
            solver.append(plan.report.solver_ms)
    first, times = times[0], times[1:] or times
    out = {"scenario": sc.name, "formulation": config.formulation, "agents": sc.n_agents,
           "targets": len(inputs[0][1]), "dim": config.dim, "network": config.network is not None,
           "solver": config.solver.name, "steps": len(times), "interleaved": False, "first_ms": first,
           "median_ms": statistics.median(times), "p90_ms": p90(times),
           "p99_ms": float(np.percentile(times, 99)), "max_ms": max(times),
           "solver_median_ms": statistics.median(solver) if solver else None,
           "overhead_total": (sum(times) - sum(solver)) / sum(solver) if solver else None}
    if ns.baseline and config.coverage is None:
        base = [baseline_step(config, x, o)[1] for x, o, _cov, _ids in inputs[1:] or inputs]
        out["baseline_median_ms"] = statistics.median(base)
        out["speedup"] = out["baseline_median_ms"] / out["median_ms"]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = build_parser()
    p.description = "Time the planner step on random instances, or on the steps of a scenario's lockstep run."
    p.add_argument("--scenario", help="time the steps of a lockstep run of this scenario (a shipped name or "
                                      "a file; --steps: the run's steps, default the scenario's) instead of "
                                      "random instances")
    p.set_defaults(steps=None)  # random instances: 5; a scenario: its own steps
    ns = p.parse_args(argv)
    if ns.scenario is None:
        ns.steps = 5 if ns.steps is None else ns.steps
        return print_result(ns, run_bench(checked(ns)))
    if ns.steps is not None and ns.steps < 1:
        raise ValueError("--steps: expected a positive integer")
    return print_result(ns, run_scenario_bench(ns))
