"""Benchmark: solve_socp_fast vs the cvxpy/Clarabel SOCP (eq. 20), DPP re-solve and rebuilt per call.

    python benchmarks/bench_socp_fast.py            # m = 3 targets, d = 2, n in 10 ... 10000

Prints markdown tables of medians (wall clock, ms) with ratios, on random instances (f ~ U[0, 1],
G ~ N(0, 1), rho ~ U[0, 0.1]) and on a degenerate family where every agent sits at a kink (two
targets pulling each agent in opposite directions: the interior-point fallback path). Runs in
well under two minutes; the machine load is printed because the numbers depend on it.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.formulation.socp_fast import (  # noqa: E402
    SocpProblem,
    solve_socp_cvxpy_rebuild,
    solve_socp_fast,
)

SIZES = (10, 50, 150, 1000, 10000)
M, D = 3, 2
DPP_MAX = 1000


def instance(rng, n, kinked=False):
    """Random (f, G, rho); kinked: targets 0 and 1 pull every agent in opposite directions."""
    f, G, rho = rng.uniform(size=(n, M)), rng.normal(size=(n, M, D)), rng.uniform(0, 0.1, n)
    if kinked:
        f[:, 1], G[:, 1], G[:, 2] = f[:, 0], -G[:, 0], 0.05 * G[:, 2]
    return f, G, rho


def timed(fn, reps):
    """Median wall-clock ms of fn() over reps calls, and the last result."""
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times), out


def bench_size(rng, n, kinked=False):
    """One table row: medians over a few instances of fast, DPP re-solve and rebuild.

    The DPP problem is skipped above DPP_MAX agents: cvxpy 1.9's DPP compile of the n norm cones
    takes memory quadratic in n (measured 0.45 GB at 1000, 1.4 GB at 2000, 3.1 GB at 3000 agents;
    ~30 GB extrapolated at 10,000), so at 10,000 the rebuilt problem is the only reference.
    """
    fast_reps = 200 if n <= 150 else (40 if n <= 1000 else 10)
    cvx_reps, dpp = (5 if n <= 1000 else 2), n <= DPP_MAX
    row = dict(fast=[], dpp=[], rebuild=[], clarabel=[], ds=0.0, its=[], compile=float("nan"))
    t0 = time.perf_counter()
    prob = SocpProblem(n, M, D) if dpp else None
    for k in range(3 if n <= 1000 else 2):
        f, G, rho = instance(rng, n, kinked)
        t_fast, res = timed(lambda: solve_socp_fast(f, G, rho), fast_reps)
        t_reb, ref = timed(lambda: solve_socp_cvxpy_rebuild(f, G, rho), cvx_reps)
        if dpp:
            if k == 0:
                prob.solve(f, G, rho)  # the first DPP solve compiles the problem
                row["compile"] = 1e3 * (time.perf_counter() - t0)
            t_dpp, ref = timed(lambda: prob.solve(f, G, rho), cvx_reps)
            cvx_problem = prob._built[False][0]  # the compiled cvxpy.Problem (enforce=False)
            row["dpp"].append(t_dpp)
            row["clarabel"].append(1e3 * cvx_problem.solver_stats.solve_time)
        row["fast"].append(t_fast)
        row["rebuild"].append(t_reb)
        row["its"].append(res.iterations)
        row["ds"] = max(row["ds"], abs(res.s - ref.s))
    return {key: statistics.median(v) if isinstance(v, list) and v else v for key, v in row.items()}


def _ratio(a, b):
    return f"{a / b:.2g}x" if a < 10 * b else f"{a / b:.0f}x"


def table(title, rows):
    """Markdown table of the rows (n -> medians)."""
    print(f"\n### {title}\n")
    print("| n | fast (ms) | iters | cvxpy DPP re-solve (ms) | Clarabel inside (ms) | "
          "cvxpy rebuilt (ms) | DPP / fast | rebuilt / fast | DPP compile (ms) | max abs(ds) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n, r in rows.items():
        dpp = bool(r["dpp"])
        t_dpp, t_cl = (f"{r['dpp']:.1f}", f"{r['clarabel']:.1f}") if dpp else ("skipped*", "-")
        dpp_ratio, comp = (_ratio(r["dpp"], r["fast"]), f"{r['compile']:.0f}") if dpp else ("-", "-")
        print(f"| {n} | {r['fast']:.3f} | {r['its']:.0f} | {t_dpp} | {t_cl} | {r['rebuild']:.1f} | "
              f"{dpp_ratio} | {_ratio(r['rebuild'], r['fast'])} | {comp} | {r['ds']:.1e} |")


def main():
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cpus, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
          f"numpy {np.__version__}; m = {M}, d = {D}; medians of wall-clock time")
    solve_socp_fast(*instance(rng, 10))  # warm-up imports and caches
    table("Random instances (Newton path)", {n: bench_size(rng, n) for n in SIZES})
    table("All agents kinked (interior-point fallback)",
          {n: bench_size(rng, n, kinked=True) for n in (10, 150, 1000)})
    print(f"\nds = s_fast - s_clarabel (Clarabel defaults); the DPP compile (first solve) is "
          f"excluded from the re-solve column; * DPP skipped above {DPP_MAX} agents (cvxpy's "
          f"DPP compile memory grows quadratically); total run {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
