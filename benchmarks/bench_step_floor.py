"""What bounds the SOCP planner step on the bench instances: the step against the same numpy
work with none of the planner's bookkeeping, and against the solver alone.

    python benchmarks/bench_step_floor.py [--agents 150 1000 10000] [--rounds 200]

For each team size, on the positions of `swarm bench --formulation socp`'s trajectory
(coordinator.bench.instance, the planner's own steps), three things are timed in turn, one
call each per position and round, so the machine's drift falls on all three alike:

- step: Planner.step (what `swarm bench` times);
- floor: the calls a step cannot do without, in a straight line: the band weights and
  gradients at x, coverage and the metric there, solve_socp_fast, the band weights at
  x + dx, coverage and the metric there (no input checks, no ladder, no report);
- solver: solve_socp_fast on the step's values (what the planner reports as solver time).

The "floor overhead" (floor - solver) / solver is what any planner making those exact checks
with numpy pays; the planner's overhead can only come down to it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.bench import bench_config, instance  # noqa: E402
from coordinator.solvers.socp_fast import solve_socp_fast  # noqa: E402
from coordinator.planner import Planner  # noqa: E402
from coordinator.weights import target_band  # noqa: E402


def trajectory(n: int, steps: int = 30):
    """The planner, its config and the positions (x, o) of its first `steps` bench steps."""
    ns = argparse.Namespace(formulation="socp", solver="auto", dim=2, network=True, k=2,
                            method="combinations", agents=n)
    config = bench_config(ns)
    planner = Planner(config)
    x, o = instance(n, 3, 2, seed=0)
    xs = []
    for _ in range(steps + 1):
        xs.append(x)
        x = planner.step(x, o).waypoints
    return planner, config, xs[1:], o


def floor_step(x, o, sensing, rho):
    """The exact checks and the solve of one step, nothing else: (new x, covered there, metric gain)."""
    band, seen = target_band(x, o, sensing)
    covered = seen.sum(axis=0).min() >= 1
    t0 = float(band.f.sum(axis=0).min()) / x.shape[0]
    res = solve_socp_fast(band.f, band.g, rho, margin=0.5 * t0, enforce=covered, check=False)
    new_x = x + res.dx
    new_band, new_seen = target_band(new_x, o, sensing, gradient=False)
    covered = covered and new_seen.sum(axis=0).min() >= 1
    return new_x, covered, float(new_band.f.sum(axis=0).min()) / x.shape[0] - t0


def measure(n: int, rounds: int) -> dict:
    planner, config, xs, o = trajectory(n)
    rho = np.asarray(config.speeds_for(n), dtype=float) * config.dt
    bands = [target_band(x, o, config.sensing) for x in xs]
    times = {"step": [], "floor": [], "solver": []}
    for _ in range(rounds):
        for x, (band, _) in zip(xs, bands):
            t0 = time.perf_counter()
            planner.step(x, o)
            t1 = time.perf_counter()
            floor_step(x, o, config.sensing, rho)
            t2 = time.perf_counter()
            solve_socp_fast(band.f, band.g, rho, check=False)
            t3 = time.perf_counter()
            times["step"].append(t1 - t0)
            times["floor"].append(t2 - t1)
            times["solver"].append(t3 - t2)
    return {k: 1e3 * statistics.median(v) for k, v in times.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[150, 1000, 10000])
    ap.add_argument("--rounds", type=int, default=200, help="passes over the 30 positions (default 200)")
    args = ap.parse_args(argv)
    print("| n | step ms | floor ms | solver ms | step overhead | floor overhead |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in args.agents:
        rounds = max(1, args.rounds * 150 // max(n, 150))  # about the same time per size
        r = measure(n, rounds)
        over = {k: 100.0 * (r[k] - r["solver"]) / r["solver"] for k in ("step", "floor")}
        print(f"| {n} | {r['step']:.3f} | {r['floor']:.3f} | {r['solver']:.3f} | "
              f"{over['step']:.0f} % | {over['floor']:.0f} % |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
