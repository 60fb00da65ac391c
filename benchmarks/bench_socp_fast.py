"""Benchmark: solve_socp_fast vs the cvxpy/Clarabel SOCP (eq. 20), DPP re-solve and rebuilt per call.

    python benchmarks/bench_socp_fast.py            # m = 3 targets, d = 2, n in 10 ... 10000
    python benchmarks/bench_socp_fast.py --scenario large-socp --steps 600
    python benchmarks/bench_socp_fast.py --solvers   # the rebuilt SOCP by solver

Prints markdown tables of medians (wall clock, ms) with ratios, on random instances (f ~ U[0, 1],
G ~ N(0, 1), rho ~ U[0, 0.1]) and on a degenerate family where every agent sits at a kink (two
targets pulling each agent in opposite directions: the interior-point fallback path). Runs in
well under two minutes; the machine load is printed because the numbers depend on it.
--scenario: the solves of a lockstep run of a scenario (swarm sim, SOCP with solver auto),
recorded as the planner made them (backtracked re-solves included), then each timed alone:
solve_socp_fast and Clarabel through the cvxpy DPP problem, percentiles over the solves, and
how many went to the interior-point fallback.
--solvers: the rebuilt cvxpy problem with each installed conic solver (Clarabel, ECOS, SCS,
CVXOPT; ECOS is `pip install ecos`, for this comparison only) on one random instance per size,
against solve_socp_fast: medians and each solver's distance from the fast optimum (defaults).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.formulation.socp_reference import SocpProblem, solve_socp_cvxpy_rebuild  # noqa: E402
from coordinator.solvers.socp_fast import solve_socp_fast  # noqa: E402

SIZES = (10, 50, 150, 1000, 10000)
SOLVERS = ("CLARABEL", "ECOS", "SCS", "CVXOPT")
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


def scenario_solves(name, steps):
    """Every solve_socp_fast call (f, G, rho, keywords) of a lockstep run of the scenario."""
    from coordinator.solvers import fast_step
    from swarm.run.cli import main as swarm

    calls, real = [], fast_step.solve_socp_fast

    def record(f, G, rho, **kw):
        calls.append((f.copy(), G.copy(), rho.copy(), kw))
        return real(f, G, rho, **kw)

    fast_step.solve_socp_fast = record
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            swarm(["sim", name, "--json"] + (["--steps", str(steps)] if steps else []))
    finally:
        fast_step.solve_socp_fast = real
    return calls


def scenario_table(name, steps):
    from coordinator.solvers import socp_fast

    calls = scenario_solves(name, steps)
    if not calls:
        raise SystemExit(f"{name}: no solve went through solve_socp_fast (an SOCP scenario, solver auto)")
    interior, real = [0], socp_fast._interior

    def counted(*args):
        interior[0] += 1
        return real(*args)

    socp_fast._interior = counted
    fast, dpp, ds, problems = [], [], 0.0, {}
    try:
        for f, G, rho, kw in calls:
            kw = {k: v for k, v in kw.items() if k != "check"}
            t0 = time.perf_counter()
            res = solve_socp_fast(f, G, rho, **kw)
            fast.append(1e3 * (time.perf_counter() - t0))
            prob = problems.setdefault(G.shape, SocpProblem(*G.shape))
            t0 = time.perf_counter()
            ref = prob.solve(f, G, rho, kw.get("margin", 0.0), kw.get("enforce", False))
            dpp.append(1e3 * (time.perf_counter() - t0))
            if res.status == ref.status == "optimal":
                ds = max(ds, abs(res.s - ref.s))
    finally:
        socp_fast._interior = real
    dpp = dpp[1:] if len(dpp) > 1 else dpp  # the first DPP solve compiles the problem
    print(f"\n### {name}: {len(calls)} solves (n = {calls[0][1].shape[0]}), "
          f"{interior[0]} through the interior-point fallback\n")
    print("| | p50 (ms) | p90 | p99 | max | total (ms) |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, t in (("solve_socp_fast", fast), ("cvxpy DPP + Clarabel", dpp)):
        q = np.percentile(t, [50, 90, 99])
        print(f"| {label} | {q[0]:.3f} | {q[1]:.3f} | {q[2]:.2f} | {max(t):.2f} | {sum(t):.0f} |")
    print(f"\nmedian ratio {statistics.median(dpp) / statistics.median(fast):.1f}x; "
          f"max abs(s_fast - s_clarabel) {ds:.1e} (Clarabel defaults)")


def solver_table(sizes=(150, 1000, 10000)):
    """The rebuilt SOCP with each installed solver against solve_socp_fast, one instance per size."""
    import cvxpy as cp

    solvers = [name for name in SOLVERS if name in cp.installed_solvers()]
    rng, slow = np.random.default_rng(1), set()
    print("\n### The rebuilt SOCP by solver (solver defaults)\n")
    print("| n | solver | rebuilt (ms) | rebuilt / fast | abs(s - s_fast) |\n|---:|---|---:|---:|---:|")
    for n in sizes:
        f, G, rho = instance(rng, n)
        t_fast, res = timed(lambda: solve_socp_fast(f, G, rho), 50)
        print(f"| {n} | solve_socp_fast | {t_fast:.3f} | 1x | 0 |", flush=True)
        for name in solvers:
            if name in slow:  # over 0.3 s a solve at the smaller size (it grows like n^2 - n^3)
                print(f"| {n} | {name} | skipped | - | - |", flush=True)
                continue
            t, ref = timed(lambda: solve_socp_cvxpy_rebuild(f, G, rho, solver=name), 1)
            if t < 1e3:  # a median of three where one solve is quick
                t, ref = timed(lambda: solve_socp_cvxpy_rebuild(f, G, rho, solver=name), 3)
            if t > 300.0:
                slow.add(name)
            print(f"| {n} | {name} | {t:.1f} | {_ratio(t, t_fast)} | {abs(ref.s - res.s):.1e} |", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", help="time the solves of a lockstep run of this SOCP scenario")
    ap.add_argument("--steps", type=int, help="with --scenario: the run's steps (default the scenario's)")
    ap.add_argument("--solvers", action="store_true", help="the rebuilt SOCP by solver instead")
    ns = ap.parse_args()
    if ns.solvers:
        load = os.getloadavg()
        print(f"machine: {os.cpu_count()} cpus, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
        return solver_table()
    if ns.scenario:
        load = os.getloadavg()
        print(f"machine: {os.cpu_count()} cpus, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
        return scenario_table(ns.scenario, ns.steps)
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
