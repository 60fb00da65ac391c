"""Measure the SDP step (eq. 14, network LMI, R^2, 3 targets, f_V^a = 1, `swarm bench`'s
instances) by formulation and solver: the plain transcription rebuilt per step with the P form
(the paper's) or the shift form, with Clarabel, SCS and CVXOPT (where installed), and the
planner's DPP problem (shift form, built once) with Clarabel and CVXOPT.

    python benchmarks/sdp_solvers.py [--sizes 10 25 50] [--steps 2] [--limit-s 60] [--solvers CLARABEL CVXOPT]

Prints each cell as it is measured, then one markdown table (medians, ms); a cell whose single solve took longer than --limit-s
is not repeated at larger sizes (marked "skipped"). Progress on stderr.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import cvxpy as cp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.baseline import baseline_step  # noqa: E402
from coordinator.bench import bench_config, build_parser, instance  # noqa: E402
from coordinator.config import SolverConfig  # noqa: E402
from coordinator.planner import Planner  # noqa: E402

CELLS = [("rebuild", "P", "CLARABEL"), ("rebuild", "shift", "CLARABEL"), ("rebuild", "P", "SCS"),
         ("rebuild", "shift", "SCS"), ("rebuild", "P", "CVXOPT"), ("rebuild", "shift", "CVXOPT"),
         ("planner DPP", "shift", "CLARABEL"), ("planner DPP", "shift", "CVXOPT")]


def time_cell(kind: str, form: str, solver: str, n: int, steps: int) -> float:
    """Median ms of `steps` steps (after one untimed first step for the planner's compile)."""
    config = bench_config(build_parser().parse_args(["--formulation", "sdp", "--agents", str(n)]))
    x, o = instance(n, 3, 2, 0)
    if kind == "rebuild":
        return statistics.median(baseline_step(config, x, o, solver, form)[1] for _ in range(steps))
    from dataclasses import replace

    planner = Planner(replace(config, solver=SolverConfig(solver)))
    planner.step(x, o)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        planner.step(x, o)
        times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50])
    p.add_argument("--steps", type=int, default=2)
    p.add_argument("--limit-s", type=float, default=60.0)
    p.add_argument("--solvers", nargs="+", default=["CLARABEL", "SCS", "CVXOPT"])
    ns = p.parse_args()
    warnings.filterwarnings("ignore")
    cells = [c for c in CELLS if c[2] in cp.installed_solvers() and c[2] in ns.solvers]
    print("| n | cell | median ms |\n|---:|---|---:|", flush=True)
    slow: set = set()
    rows = {}
    for n in ns.sizes:
        for cell in cells:
            if cell in slow:
                rows[(n, cell)] = None
                continue
            print(f"sdp n={n} {' '.join(cell)}", file=sys.stderr, flush=True)
            ms = time_cell(*cell, n, ns.steps)
            rows[(n, cell)] = ms
            print(f"| {n} | {' '.join(cell)} | {ms:.0f} |", flush=True)
            if ms > 1e3 * ns.limit_s / 2:
                slow.add(cell)
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cpus, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}\n")
    print("| n | " + " | ".join(f"{k} {f} {s}" for k, f, s in cells) + " |")
    print("|---:|" + "---:|" * len(cells))
    for n in ns.sizes:
        vals = [rows[(n, c)] for c in cells]
        print(f"| {n} | " + " | ".join("skipped" if v is None else f"{v:.0f}" for v in vals) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
