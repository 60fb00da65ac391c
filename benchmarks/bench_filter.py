"""The coordinator's filter step: TargetFilter.step for 10 targets, each measured by 10 agents.

    python benchmarks/bench_filter.py [--targets 10] [--agents 10] [--steps 2000] [--rounds 5]

Cases: bearing in R^2 and range_bearing in R^3 (the two costliest linearisations; position
is cheaper). The targets move at constant velocity, the agents sit on a ring around the
area; every agent measures every target every step (k = agents x targets rows, in agent-id
order, as the coordinator gives them). The measurements are drawn before timing; each round
runs a fresh filter over them. median_us is the median of TargetFilter.step over every
round's steps after its first (every target tracked), in microseconds; best_round_us the
lowest of the rounds' medians (the figure least disturbed by other work on a shared
machine; load1 is the load average when the case ended). Prints one JSON line per case; the
goal is <= 100 us per step for 10 targets.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.estimation import TargetFilter  # noqa: E402
from swarm.measurement import MeasurementModel  # noqa: E402
from swarm.scenario import EstimationSpec  # noqa: E402

DT = 0.1


def case(model: str, dim: int, n_targets: int, n_agents: int, steps: int, n_rounds: int = 5,
         seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    mdl = MeasurementModel(model=model)
    start = rng.uniform(-1, 1, (n_targets, dim))
    vel = 0.05 * rng.standard_normal((n_targets, dim))
    ang = 2 * np.pi * np.arange(n_agents) / n_agents
    ring = np.zeros((n_agents, dim))
    ring[:, 0], ring[:, 1] = 3 * np.cos(ang), 3 * np.sin(ang)
    if dim == 3:
        ring[:, 2] = 0.5 * np.sin(3 * ang)
    sensors = np.repeat(ring, n_targets, axis=0)                 # agent-id order
    targets = np.tile(np.arange(n_targets), n_agents)
    zs = [mdl.sample(start[targets] + k * DT * vel[targets] - sensors, rng) for k in range(steps)]
    rounds = []
    for _ in range(n_rounds):
        f = TargetFilter(mdl, EstimationSpec(), dim, n_targets)
        times = []
        for k, z in enumerate(zs):
            t0 = time.perf_counter()
            f.step(k * DT, sensors, targets, z)
            times.append(time.perf_counter() - t0)
        assert f.tracked.all() and np.isfinite(f.cov).all()
        rounds.append(times[1:])
    us = 1e6 * statistics.median([t for r in rounds for t in r])
    best = 1e6 * min(statistics.median(r) for r in rounds)
    return {"bench": "filter_step", "model": model, "dim": dim, "targets": n_targets, "agents": n_agents,
            "rows": len(targets), "steps": steps, "rounds": n_rounds, "median_us": round(us, 1),
            "best_round_us": round(best, 1), "goal_us": 100.0, "met": us <= 100.0,
            "load1": round(os.getloadavg()[0], 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=10)
    ap.add_argument("--agents", type=int, default=10)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    for model, dim in (("bearing", 2), ("range_bearing", 3)):
        print(json.dumps(case(model, dim, a.targets, a.agents, a.steps, a.rounds)))


if __name__ == "__main__":
    main()
