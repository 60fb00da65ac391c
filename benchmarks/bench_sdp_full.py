"""Time the SDP step's own interior point (coordinator/solvers/sdp_step.SdpStep) with every
constraint a real team needs: the network LMI, collision rows, k-coverage (sum_smallest or
combinations), pair cones. Planner-like instances (coordinator.bench.instance: agents
scattered around the targets at about the standoff 0.2, band tolerance 0.1, gamma
"scale_free"), the step data built as the planner's (coordinator/solvers/sdp_instances.py),
the team moved by each solved step. Reports the first step's time (a fresh SdpStep) and the
median of the later ones, in ms; each step's time includes building the cone data from
StepData.

    PYTHONPATH=. python benchmarks/bench_sdp_full.py --agents 50 --network --collision 0.03 --k 2
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", type=int, default=50)
    p.add_argument("--targets", type=int, default=5)
    p.add_argument("--dim", type=int, default=2, choices=(2, 3))
    p.add_argument("--steps", type=int, default=6, help="steps after the first")
    p.add_argument("--collision", type=float, default=None, metavar="D_MIN", help="d_min (off without)")
    p.add_argument("--push", action="store_true", help="soft separation rows for the pairs closer than d_min")
    p.add_argument("--network", action="store_true", help="network LMI (q_min 0.2)")
    p.add_argument("--q-max", type=float, default=2.0, help="network q_max (tighter: links matter)")
    p.add_argument("--links", action="store_true", help="pair cones on the links at risk (needs --network)")
    p.add_argument("--k", type=int, default=None, help="k-coverage (off without)")
    p.add_argument("--method", choices=("sum_smallest", "combinations"), default="sum_smallest",
                   help="k-coverage method")
    p.add_argument("--acquire", action="store_true", help="coverage being acquired: seen rows, no b_cov")
    p.add_argument("--speed", type=float, default=0.2, help="speed; the step bound is speed * 0.1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    return p


def run(ns: argparse.Namespace) -> dict:
    from coordinator.bench import instance
    from coordinator.solvers.sdp_instances import Spec, shape_of, step_data
    from coordinator.solvers.sdp_step import SdpStep

    rng = np.random.default_rng(ns.seed)
    x, o = instance(ns.agents, ns.targets, ns.dim, ns.seed)
    spec = Spec(network=(0.2, ns.q_max) if ns.network else None, d_min=ns.collision, push=ns.push, k=ns.k,
                method=ns.method,
                links=ns.links and ns.network, acquire=ns.acquire)
    shape = shape_of(ns.agents, ns.targets, ns.dim, spec)
    step, rho = SdpStep(shape), np.full(ns.agents, 0.1 * ns.speed)
    times, iters, statuses = [], [], []
    for _ in range(ns.steps + 1):
        data = step_data(x, o, rho, spec, rng)
        t0 = time.perf_counter()
        out = step.solve(data, "auto", {})
        times.append(1e3 * (time.perf_counter() - t0))
        iters.append(step.iterations)
        statuses.append(out.status)
        if out.dx is not None:
            x = x + out.dx
    later = times[1:] or times
    return {"agents": ns.agents, "targets": ns.targets, "dim": ns.dim, "network": ns.network, "q_max": ns.q_max,
            "links": spec.links, "collision": ns.collision, "push": ns.push, "k": ns.k, "method": ns.method,
            "acquire": ns.acquire,
            "first_ms": times[0],
            "median_ms": statistics.median(later), "iterations": statistics.median(iters),
            "fallbacks": step.fallbacks, "statuses": sorted(set(statuses)), "load": os.getloadavg()[0]}


def main(argv=None) -> int:
    ns = build_parser().parse_args(argv)
    out = run(ns)
    if ns.json:
        print(json.dumps(out))
    else:
        print(f"n={out['agents']} m={out['targets']} d={out['dim']} network={out['network']} links={out['links']} "
              f"collision={out['collision']} push={out['push']} k={out['k']} ({out['method']}) "
              f"acquire={out['acquire']}: "
              f"first {out['first_ms']:.0f} ms, "
              f"median {out['median_ms']:.0f} ms, {out['iterations']:.0f} iterations, fallbacks "
              f"{out['fallbacks']}, {out['statuses']}, load {out['load']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
