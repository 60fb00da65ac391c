"""`swarm bench`: per-step planner time on random instances, with the plain transcription
(coordinator.baseline) timed on the same instances in the same run, so every figure is a
ratio. Medians; the first (compiling) step is reported apart as `first_ms`.

Instances follow the paper's timing runs (section 8.2): agents scattered around the targets
at about the standoff, f_V^a = 1 (so lambda2_V > 0 is "every target seen"), R^2 or R^3.
Each agent starts near one target, so with the band cutoff most agents see one target only
(for the SOCP its closed form). `--scenario NAME|FILE` times the steps of a lockstep run of a
scenario instead (moving targets, agents that see several: the planner's working case).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Sequence

import numpy as np

from coordinator.baseline import baseline_step
from coordinator.config import CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig, SolverConfig
from coordinator.planner import Planner


def instance(n: int, m: int, dim: int, seed: int, standoff: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """m targets in a box; agent i near target i mod m, at about the standoff."""
    rng = np.random.default_rng(seed)
    targets = rng.uniform(-0.5, 0.5, (m, dim))
    direction = rng.normal(size=(n, dim))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = standoff * rng.uniform(0.8, 1.2, (n, 1))
    return targets[np.arange(n) % m] + radius * direction, targets


def bench_config(ns: argparse.Namespace) -> PlannerConfig:
    sensing = SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free",
                            agent_agent=1.0 if ns.formulation != "kcoverage" else 0.0)
    network = NetworkConfig(q_min=0.2, q_max=2.0) if ns.network and ns.formulation == "sdp" else None
    coverage = CoverageConfig(k=ns.k, method=ns.method) if ns.formulation == "kcoverage" else None
    return PlannerConfig(dim=ns.dim, dt=0.1, speeds=0.2, formulation="socp" if ns.formulation == "socp" else "sdp",
                         sensing=sensing, network=network, coverage=coverage,
                         solver=SolverConfig(ns.solver), max_backtracks=0)


def run_bench(ns: argparse.Namespace) -> dict:
    """Time ns.steps planner steps (after a first, compiling one) along the planner's own
    trajectory, then the baselines on the same positions. Each is timed back to back in its
    steady state; --interleave alternates planner step and baseline instead (then each starts
    with the caches the other left: measured +40-60 % on a 0.3 ms SOCP step, see performance.md)."""
    config = bench_config(ns)
    planner = Planner(config)
    x, o = instance(ns.agents, ns.targets, ns.dim, ns.seed)
    times, solver, base, loop, seen = [], [], [], [], []
    first = None
    run_base = ns.baseline and config.coverage is None
    run_loop = ns.baseline_loop and config.formulation == "socp"
    for step in range(ns.steps + 1):
        t0 = time.perf_counter()
        plan = planner.step(x, o)
        ms = 1e3 * (time.perf_counter() - t0)
        if step == 0:
            first = ms
        else:
            times.append(ms)
            if plan.report.solver_ms is not None:
                solver.append(plan.report.solver_ms)
            seen.append(x)
            if ns.interleave:
                _baselines(config, [x], o, run_base, run_loop, base, loop)
        x = plan.waypoints
        _progress(ns, step)
    if not ns.interleave:
        _baselines(config, seen, o, run_base, run_loop, base, loop)
    out = {"formulation": ns.formulation, "agents": ns.agents, "targets": ns.targets, "dim": ns.dim,
           "network": config.network is not None, "solver": ns.solver, "steps": len(times),
           "interleaved": bool(ns.interleave), "first_ms": first, "median_ms": statistics.median(times),
           "p90_ms": _p90(times), "solver_median_ms": statistics.median(solver) if solver else None}
    if base:
        out["baseline_median_ms"] = statistics.median(base)
        out["speedup"] = out["baseline_median_ms"] / out["median_ms"]
    if loop:
        out["baseline_loop_median_ms"] = statistics.median(loop)
        out["speedup_loop"] = out["baseline_loop_median_ms"] / out["median_ms"]
    if config.coverage is not None:
        out.update({"k": ns.k, "method": ns.method})
    return out


def scenario_inputs(sc, progress: bool | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each step's planner input (agent positions, target positions) of a lockstep run of sc
    (swarm.run.sim: ideal agents reach their waypoints, the world moves the targets)."""
    from swarm.run.sim import run_sim

    inputs, last = [], [sc.initial_agent_positions()]

    def record(k, res, x_after, targets):
        inputs.append((np.array(last[0], dtype=float), np.array(targets, dtype=float)))
        last[0] = x_after

    run_sim(sc, on_step=record, progress=progress)
    return inputs


def run_scenario_bench(ns: argparse.Namespace) -> dict:
    """The steps of a lockstep run of ns.scenario (--steps: how many, default the scenario's):
    the run records each step's input, then a fresh planner plans them back to back (the run's
    own plans: the planner is deterministic), then the baseline at the same inputs."""
    from coordinator.from_scenario import planner_config
    from swarm.scenario import load_scenario

    sc = load_scenario(ns.scenario).with_overrides(steps=ns.steps if ns.steps_given else None)
    config = planner_config(sc)
    speeds = np.asarray(sc.agent_speeds(), dtype=float)
    inputs = scenario_inputs(sc, progress=False if ns.json else None)
    planner = Planner(config)
    times, solver = [], []
    for x, o in inputs:
        t0 = time.perf_counter()
        plan = planner.step(x, o, speeds=speeds)
        times.append(1e3 * (time.perf_counter() - t0))
        if plan.report.solver_ms is not None:
            solver.append(plan.report.solver_ms)
    first, times = times[0], times[1:] or times
    out = {"scenario": sc.name, "formulation": config.formulation, "agents": sc.n_agents,
           "targets": len(inputs[0][1]), "dim": config.dim, "network": config.network is not None,
           "solver": config.solver.name, "steps": len(times), "interleaved": False, "first_ms": first,
           "median_ms": statistics.median(times), "p90_ms": _p90(times),
           "p99_ms": float(np.percentile(times, 99)), "max_ms": max(times),
           "solver_median_ms": statistics.median(solver) if solver else None,
           "overhead_total": (sum(times) - sum(solver)) / sum(solver) if solver else None}
    if ns.baseline and config.coverage is None:
        base = [baseline_step(config, x, o)[1] for x, o in inputs[1:] or inputs]
        out["baseline_median_ms"] = statistics.median(base)
        out["speedup"] = out["baseline_median_ms"] / out["median_ms"]
    return out


def _baselines(config: PlannerConfig, positions: list[np.ndarray], o: np.ndarray, run_base: bool,
               run_loop: bool, base: list[float], loop: list[float]) -> None:
    """Time the baselines at each of the planner's positions (appends ms to base and loop)."""
    for x in positions:
        if run_base:
            base.append(baseline_step(config, x, o)[1])
        if run_loop:
            loop.append(baseline_step(config, x, o, form="loop")[1])


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90)) if values else float("nan")


def _progress(ns: argparse.Namespace, step: int) -> None:
    if sys.stderr.isatty() and not ns.json:
        sys.stderr.write(f"\rbench step {step}/{ns.steps}")
        sys.stderr.flush()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="swarm bench", description="Time the planner step on random instances.")
    p.add_argument("--formulation", choices=("sdp", "socp", "kcoverage"), default="socp")
    p.add_argument("--agents", type=int, default=150)
    p.add_argument("--targets", type=int, default=3)
    p.add_argument("--dim", type=int, choices=(2, 3), default=2)
    p.add_argument("--network", action=argparse.BooleanOptionalAction, default=True,
                   help="SDP: with the network LMI (default on)")
    p.add_argument("--k", type=int, default=2, help="k-coverage: k per target")
    p.add_argument("--method", choices=("combinations", "sum_smallest"), default="combinations")
    p.add_argument("--solver", default="auto",
                   help="auto (solve_socp_fast where it applies, else Clarabel), FAST, or a cvxpy solver name")
    p.add_argument("--steps", type=int, default=None,
                   help="timed steps after the first (default 5; with --scenario: the run's steps, "
                        "default the scenario's)")
    p.add_argument("--scenario", help="time the steps of a lockstep run of this scenario (a shipped name "
                                      "or a file) instead of random instances")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--baseline", action="store_true", help="also time the plain transcription")
    p.add_argument("--baseline-loop", action="store_true",
                   help="SOCP: also time eq. 20 transcribed constraint by constraint")
    p.add_argument("--interleave", action="store_true",
                   help="alternate planner step and baseline (default: each timed back to back)")
    p.add_argument("--json", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    ns.steps_given = ns.steps is not None
    ns.steps = 5 if ns.steps is None else ns.steps
    if ns.agents < 1 or ns.targets < 1 or ns.steps < 1:
        raise ValueError("--agents, --targets and --steps: expected positive integers")
    out = run_scenario_bench(ns) if ns.scenario else run_bench(ns)
    if sys.stderr.isatty() and not ns.json:
        sys.stderr.write("\n")
    if ns.json:
        print(json.dumps(out))
    else:
        for key, value in out.items():
            print(f"{key:>20}: {value:.3f}" if isinstance(value, float) else f"{key:>20}: {value}")
    return 0
