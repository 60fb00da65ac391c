"""`swarm bench`: per-step planner time on random instances, with the plain transcription
(coordinator.formulation.baseline) timed on the same instances in the same run, so every figure is a
ratio. Medians; the first (compiling) step is reported apart as `first_ms`.

Instances follow the paper's timing runs (section 8.2): agents scattered around the targets
at about the standoff, f_V^a = 1 (so lambda2_V > 0 is "every target seen"), R^2 or R^3.
Each agent starts near one target, so with the band cutoff most agents see one target only
(for the SOCP its closed form). `swarm bench --scenario NAME|FILE` (swarm/run/bench.py) times
the steps of a lockstep run of a scenario instead (moving targets, agents that see several:
the planner's working case).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Sequence

import numpy as np

from coordinator.formulation.baseline import baseline_step
from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig, SensingConfig,
                                SolverConfig)
from coordinator.planner import Planner


def instance(n: int, m: int, dim: int, seed: int, standoff: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """m targets in a box (of side 1 for 3 targets, growing as sqrt(m / 3): the same density
    of targets for any m); agent i near target i mod m, at about the standoff."""
    rng = np.random.default_rng(seed)
    half = 0.5 * max(1.0, (m / 3.0) ** (1.0 / dim))
    targets = rng.uniform(-half, half, (m, dim))
    direction = rng.normal(size=(n, dim))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = standoff * rng.uniform(0.8, 1.2, (n, 1))
    return targets[np.arange(n) % m] + radius * direction, targets


def bench_config(ns: argparse.Namespace) -> PlannerConfig:
    """The planner configuration of the flags: any combination of --collision, --network
    (--network-method) and --k, for either formulation (--formulation kcoverage: the SDP with
    --k, default 2, as before)."""
    k = ns.k if ns.k is not None else (2 if ns.formulation == "kcoverage" else None)
    sensing = SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free",
                            agent_agent=1.0 if k is None else 0.0)
    formulation = "socp" if ns.formulation == "socp" else "sdp"
    network = (NetworkConfig(q_min=ns.q_min, q_max=ns.q_max, method=network_method(ns),
                             edge_connectivity=ns.edge_connectivity) if network_on(ns) else None)
    coverage = CoverageConfig(k=k, method=ns.method) if k is not None else None
    collision = CollisionConfig(ns.collision) if ns.collision is not None else None
    return PlannerConfig(dim=ns.dim, dt=0.1, speeds=0.2, formulation=formulation, sensing=sensing, network=network,
                         coverage=coverage, collision=collision, solver=SolverConfig(ns.solver), max_backtracks=0)


def network_on(ns: argparse.Namespace) -> bool:
    """--network, or the formulation's default (on for the SDP, off for the SOCP and kcoverage)."""
    return ns.network if ns.network is not None else ns.formulation == "sdp"


def network_method(ns: argparse.Namespace) -> str:
    """--network-method, or the formulation's default (lmi for the SDP and kcoverage)."""
    return ns.network_method or ("spanning_tree" if ns.formulation == "socp" else "lmi")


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
           "p90_ms": p90(times), "p99_ms": float(np.percentile(times, 99)), "solver_median_ms": statistics.median(solver) if solver else None}
    if base:
        out["baseline_median_ms"] = statistics.median(base)
        out["speedup"] = out["baseline_median_ms"] / out["median_ms"]
    if loop:
        out["baseline_loop_median_ms"] = statistics.median(loop)
        out["speedup_loop"] = out["baseline_loop_median_ms"] / out["median_ms"]
    if config.coverage is not None:
        out.update({"k": config.coverage.k, "method": ns.method})
    out.update({"collision": ns.collision, "network_method": None if config.network is None else config.network.method,
                "edge_connectivity": None if config.network is None else config.network.edge_connectivity,
                "backend": planner.backend(ns.agents, ns.targets), "peak_rss_mib": _peak_rss_mib()})
    return out


def _peak_rss_mib() -> float:
    """This process's peak resident memory (MiB)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _baselines(config: PlannerConfig, positions: list[np.ndarray], o: np.ndarray, run_base: bool,
               run_loop: bool, base: list[float], loop: list[float]) -> None:
    """Time the baselines at each of the planner's positions (appends ms to base and loop)."""
    for x in positions:
        if run_base:
            base.append(baseline_step(config, x, o)[1])
        if run_loop:
            loop.append(baseline_step(config, x, o, form="loop")[1])


def p90(values: list[float]) -> float:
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
    p.add_argument("--network", action=argparse.BooleanOptionalAction, default=None,
                   help="keep the network connected (default: on for the SDP, off for the SOCP)")
    p.add_argument("--network-method", choices=("lmi", "spanning_tree"), default=None,
                   help="how (default: lmi for the SDP, spanning_tree for the SOCP)")
    p.add_argument("--edge-connectivity", type=int, choices=(1, 2), default=1,
                   help="spanning_tree: 2 also keeps the links that cover the tree's edges (default 1)")
    p.add_argument("--q-min", type=float, default=0.2, help="f_N's q_min (default 0.2)")
    p.add_argument("--q-max", type=float, default=2.0, help="f_N's q_max (default 2.0)")
    p.add_argument("--collision", type=float, default=None, metavar="D_MIN",
                   help="collision avoidance with this d_min")
    p.add_argument("--k", type=int, default=None, help="k-coverage: k per target (kcoverage: default 2)")
    p.add_argument("--method", choices=("combinations", "sum_smallest"), default="sum_smallest",
                   help="the k-coverage method (default sum_smallest, as in a scenario)")
    p.add_argument("--solver", default="auto",
                   help="auto (solve_socp_fast where it applies, else Clarabel), FAST, or a cvxpy solver name")
    p.add_argument("--steps", type=int, default=5, help="timed steps after the first")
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
    return print_result(ns, run_bench(checked(ns)))


def checked(ns: argparse.Namespace) -> argparse.Namespace:
    """ns with its counts checked (a ValueError names the flag)."""
    if ns.agents < 1 or ns.targets < 1 or ns.steps < 1:
        raise ValueError("--agents, --targets and --steps: expected positive integers")
    if ns.collision is not None and not ns.collision > 0:
        raise ValueError(f"--collision: expected a distance > 0, got {ns.collision}")
    if ns.k is not None and not 1 <= ns.k <= ns.agents:
        raise ValueError(f"--k: expected 1 <= k <= --agents, got {ns.k}")
    if ns.edge_connectivity == 2 and not (network_on(ns) and network_method(ns) == "spanning_tree"):
        raise ValueError("--edge-connectivity 2: needs --network with --network-method spanning_tree")
    if not 0 < ns.q_min < ns.q_max:
        raise ValueError(f"--q-min, --q-max: expected 0 < q_min < q_max, got {ns.q_min}, {ns.q_max}")
    return ns


def print_result(ns: argparse.Namespace, out: dict) -> int:
    """One JSON object (--json) or one line per field."""
    if sys.stderr.isatty() and not ns.json:
        sys.stderr.write("\n")
    if ns.json:
        print(json.dumps(out))
    else:
        for key, value in out.items():
            print(f"{key:>20}: {value:.3f}" if isinstance(value, float) else f"{key:>20}: {value}")
    return 0
