"""Measure the SDP step (eq. 14, network LMI, R^2, 3 targets, f_V^a = 1, `swarm bench`'s
instances) by formulation and solver: the plain transcription rebuilt per step with the P form
(the paper's), the shift form or the sparse difference basis (coordinator.formulation.baseline._lmi), with
Clarabel, SCS, CVXOPT and SDPA (where installed: SDPA is `pip install sdpa-python`, for this
comparison only), and the planner's DPP problem (shift form, built once) with Clarabel and
CVXOPT.

    python benchmarks/sdp_solvers.py [--sizes 10 25 50] [--steps 2] [--limit-s 60]
                                     [--solvers CLARABEL CVXOPT] [--forms P shift sparse]

Prints each cell as it is measured, then two markdown tables: medians in ms, and for the
rebuilt cells what their step is worth: t(dx) = lambda2 of the linearised visibility
Laplacian at the returned step (what the SDP maximises) as (t - t_ref) / t_ref against the
rebuilt P form with Clarabel, the largest speed excess max_i |dx_i| - rho_i, and the smallest
network slack, lambda2 of the linearised network Laplacian - margin (negative: the step breaks
a constraint). A cell whose single solve took longer than --limit-s is not repeated at larger
sizes (marked "skipped"). Progress on stderr.

    python benchmarks/sdp_solvers.py --structured [--sizes 25 50 100 150] [--steps 3] [--clarabel-max 50]

times the structured SDP step (coordinator/solvers/sdp_step.SdpStep) on the values the
planner hands it for the bench instances: our interior point (sdp_ipm), CVXOPT's cone LP with
the same Schur complement, and Clarabel through the cvxpy DPP problem (up to --clarabel-max
agents); solve medians in ms, iterations, and the largest relative difference in t.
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
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.formulation.baseline import baseline_step, step_quality as baseline_quality  # noqa: E402
from coordinator.bench import bench_config, build_parser, instance  # noqa: E402
from coordinator.config import SolverConfig  # noqa: E402
from coordinator.planner import Planner  # noqa: E402

CELLS = [("rebuild", "P", "CLARABEL"), ("rebuild", "shift", "CLARABEL"), ("rebuild", "P", "SCS"),
         ("rebuild", "shift", "SCS"), ("rebuild", "P", "CVXOPT"), ("rebuild", "shift", "CVXOPT"),
         ("rebuild", "P", "SDPA"), ("rebuild", "shift", "SDPA"),
         ("rebuild", "sparse", "CLARABEL"), ("rebuild", "sparse", "SCS"), ("rebuild", "sparse", "CVXOPT"),
         ("rebuild", "sparse", "SDPA"),
         ("planner DPP", "shift", "CLARABEL"), ("planner DPP", "shift", "CVXOPT")]
REFERENCE = ("rebuild", "P", "CLARABEL")


def _config_instance(n: int):
    config = bench_config(build_parser().parse_args(["--formulation", "sdp", "--agents", str(n)]))
    return config, *instance(n, 3, 2, 0)


def step_quality(n: int, dx: np.ndarray) -> tuple[float, float, float | None]:
    """baseline.step_quality of a step dx (n, d) of the n-agent bench instance."""
    return baseline_quality(*_config_instance(n), dx)


def time_cell(kind: str, form: str, solver: str, n: int, steps: int) -> tuple[float, np.ndarray | None]:
    """(median ms of `steps` steps, the last step's dx for a rebuilt cell); the planner's cells
    after one untimed first step (its compile)."""
    config, x, o = _config_instance(n)
    if kind == "rebuild":
        runs = [baseline_step(config, x, o, solver, form) for _ in range(steps)]
        return statistics.median(ms for _, ms in runs), runs[-1][0]
    from dataclasses import replace

    planner = Planner(replace(config, solver=SolverConfig(solver)))
    planner.step(x, o)
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        planner.step(x, o)
        times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times), None


def recorded_values(n: int, steps: int) -> list:
    """(shape, values) of the planner's SDP solves over `steps` bench steps (after the first)."""
    from coordinator.solvers import sdp_step as sdp_fast

    config = bench_config(build_parser().parse_args(["--formulation", "sdp", "--agents", str(n)]))
    seen, solve = [], sdp_fast.SdpStep.solve

    def spy(self, values, solver, options):
        seen.append((self.shape, dict(values)))
        return solve(self, values, solver, options)

    sdp_fast.SdpStep.solve, min_agents, sdp_fast.MIN_AGENTS = spy, sdp_fast.MIN_AGENTS, 1
    try:
        planner = Planner(config)
        x, o = instance(n, 3, 2, 0)
        for _ in range(steps + 1):
            x = planner.step(x, o).waypoints
    finally:
        sdp_fast.SdpStep.solve, sdp_fast.MIN_AGENTS = solve, min_agents
    return seen[1:]


def structured(sizes: list, steps: int, clarabel_max: int) -> None:
    from coordinator.solvers import sdp_step as sdp_fast
    from coordinator.formulation.problem import StepProblem

    methods = ["ipm"] + (["cvxopt"] if sdp_fast.cvxopt_available() else [])
    print("| n | solves | ipm ms | ipm iterations | " + "".join(f"{m} ms | " for m in methods[1:])
          + "CLARABEL ms | max rel diff t |\n|---:|---:|---:|---:|" + "---:|" * len(methods[1:]) + "---:|---:|",
          flush=True)
    for n in sizes:
        rows = recorded_values(n, steps)
        ms = {m: [] for m in methods + ["CLARABEL"]}
        its, ts, refs = {m: [] for m in methods}, [], {}
        for shape, values in rows:
            t_row = []
            for m in methods:
                step = sdp_fast.SdpStep(shape, method=m)
                out = step.solve(values, "auto", {})
                ms[m].append(out.solve_ms)
                its[m].append(step.iterations)
                t_row.append(out.t)
            if n <= clarabel_max:
                if shape not in refs:  # built and compiled once, as the planner does
                    refs[shape] = StepProblem(shape)
                    refs[shape].solve_values(values, "CLARABEL", {})
                out = refs[shape].solve_values(values, "CLARABEL", {})
                ms["CLARABEL"].append(out.solve_ms)
                t_row.append(out.t)
            ts.append(max(abs(t - t_row[0]) / max(abs(t_row[0]), 1e-12) for t in t_row))
        cells = [f"{statistics.median(ms['ipm']):.1f} | {statistics.median(its['ipm']):.0f}"]
        cells += [f"{statistics.median(ms[m]):.1f}" for m in methods[1:]]
        clar = f"{statistics.median(ms['CLARABEL']):.0f}" if ms["CLARABEL"] else "not run"
        print(f"| {n} | {len(rows)} | " + " | ".join(cells) + f" | {clar} | {max(ts):.1e} |", flush=True)
    load = os.getloadavg()
    print(f"\nmachine: {os.cpu_count()} cpus, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50])
    p.add_argument("--steps", type=int, default=2)
    p.add_argument("--limit-s", type=float, default=60.0)
    p.add_argument("--solvers", nargs="+", default=["CLARABEL", "SCS", "CVXOPT"])
    p.add_argument("--forms", nargs="+", default=["P", "shift", "sparse"],
                   help="LMI forms (coordinator.formulation.baseline._lmi) of the cells to run")
    p.add_argument("--structured", action="store_true", help="time SdpStep's methods on the planner's values")
    p.add_argument("--clarabel-max", type=int, default=50)
    ns = p.parse_args()
    warnings.filterwarnings("ignore")
    if ns.structured:
        structured(ns.sizes, ns.steps, ns.clarabel_max)
        return 0
    cells = [c for c in CELLS if c[2] in cp.installed_solvers() and c[2] in ns.solvers and c[1] in ns.forms]
    print("| n | cell | median ms |\n|---:|---|---:|", flush=True)
    slow: set = set()
    rows, quality = {}, {}
    for n in ns.sizes:
        for cell in cells:
            if cell in slow:
                rows[(n, cell)] = None
                continue
            print(f"sdp n={n} {' '.join(cell)}", file=sys.stderr, flush=True)
            ms, dx = time_cell(*cell, n, ns.steps)
            rows[(n, cell)] = ms
            if dx is not None:
                quality[(n, cell)] = step_quality(n, dx)
            print(f"| {n} | {' '.join(cell)} | {ms:.0f} |", flush=True)
            if ms > 1e3 * ns.limit_s / 2:
                slow.add(cell)
        if (n, REFERENCE) not in quality:  # the quality table's reference, solved once untimed
            quality[(n, REFERENCE)] = step_quality(n, time_cell(*REFERENCE, n, 1)[1])
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cpus, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}\n")
    print("| n | " + " | ".join(f"{k} {f} {s}" for k, f, s in cells) + " |")
    print("|---:|" + "---:|" * len(cells))
    for n in ns.sizes:
        vals = [rows[(n, c)] for c in cells]
        print(f"| {n} | " + " | ".join("skipped" if v is None else f"{v:.0f}" for v in vals) + " |")
    _quality_table(ns.sizes, [c for c in cells if c[0] == "rebuild"], quality)
    return 0


def _quality_table(sizes: list, cells: list, quality: dict) -> None:
    """t(dx) against the reference, speed excess, network slack per rebuilt cell (see the docstring)."""
    print("\n| n | cell | t rel. to P CLARABEL | speed excess | network slack |\n|---:|---|---:|---:|---:|")
    for n in sizes:
        ref = quality.get((n, REFERENCE))
        for cell in cells:
            if (n, cell) not in quality:
                continue
            t, excess, slack = quality[(n, cell)]
            ratio = f"{(t - ref[0]) / abs(ref[0]):+.1e}" if ref and ref[0] else "-"
            print(f"| {n} | {' '.join(cell[1:])} | {ratio} | {excess:.1e} | {slack:.1e} |")


if __name__ == "__main__":
    raise SystemExit(main())
