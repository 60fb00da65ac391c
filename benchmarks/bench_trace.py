"""The per-step cost of the objective min_trace_covariance (issue #15), next to
max_lambda2_visibility on the same instances and the same target trajectories.

    python benchmarks/bench_trace.py [--steps 30] [--seed 0]

(a) SDP, 10 agents, 3 targets, bearing sensors (sigma 0.02 rad) in R^2, k = 2, with either
    k-coverage method ("combinations": the cvxpy program; "sum_smallest": the sparse cone
    program with the trace LMIs as PSD cones). Goal: <= 50 ms.
(b) SOCP, 150 agents, 3 targets (large-full's team: N(0, 0.3) starts, standoff 0.2,
    tolerance 0.1, speed 0.2), with large-full's constraints (collision 0.01, spanning tree
    0.1-0.6, k = 2 by sum_smallest) and with none. Goal: <= 5 ms.

The figure is the median of the planner's own step time (PlanReport.solve_ms: everything the
planner does in a step, the exact checks included) over the steps after the first, along the
planner's own trajectory; the targets random-walk (sigma 0.01 per step, seeded, the same for
both objectives) and the prior covariances follow an information filter on the planner's
expected information, P-(k+1) = J(x(k+1))^-1 + 0.01^2 I (the coordinator's EKF is not used
here). "mean tr P" is that filter's mean sum_j tr(P+_j) over the run: a preview, not the
estimation scenarios' RMSE. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator import information  # noqa: E402
from coordinator.bench import instance  # noqa: E402
from coordinator.config import (CollisionConfig, CoverageConfig, NetworkConfig, PlannerConfig,  # noqa: E402
                                SensingConfig)
from coordinator.planner import Planner  # noqa: E402
from coordinator.weights import target_band  # noqa: E402
from swarm.measurement import MeasurementModel  # noqa: E402

BEARING = MeasurementModel(model="bearing", sigma_bearing=0.02)
TARGETS = np.array([[-0.2, 0.0], [0.2, 0.1], [0.0, -0.25]])  # large-full's
Q = 0.01**2


def config(objective: str, formulation: str, constraints: str, method: str = "sum_smallest") -> PlannerConfig:
    full = constraints == "full"
    return PlannerConfig(
        dim=2, dt=0.1, speeds=0.2, formulation=formulation, objective=objective,
        sensing=SensingConfig(standoff=0.2, tolerance_low=0.1, tolerance_high=0.1, gamma="scale_free",
                              agent_agent=0.0 if formulation == "sdp" else 1.0),
        network=NetworkConfig(0.1, 0.6, "spanning_tree") if full else None,
        coverage=CoverageConfig(2, method) if full or constraints == "k=2" else None,
        collision=CollisionConfig(0.01) if full else None, measurement=BEARING)


def run(cfg: PlannerConfig, x: np.ndarray, o: np.ndarray, steps: int, seed: int) -> dict:
    """Step the planner `steps` times; the step times, the backend and the filter's mean trace."""
    rng = np.random.default_rng(seed)
    planner = Planner(cfg)
    m, d = o.shape
    cov = np.stack([np.eye(d) * 0.05**2] * m)
    ms, solver, traces = [], [], []
    for _ in range(steps):
        plan = planner.step(x, o, covariances=cov)
        ms.append(plan.report.solve_ms)
        solver.append(plan.report.solver_ms or 0.0)
        x = plan.waypoints
        band = target_band(x, o, cfg.sensing)[0]
        post = information.expand(x, o, band, information.prior_information(cov, m, d), BEARING).post
        traces.append(float(np.trace(post, axis1=1, axis2=2).sum()))
        cov = post + Q * np.eye(d)
        o = o + rng.normal(0.0, 0.01, o.shape)
    return {"median": statistics.median(ms[1:]), "first": ms[0], "solver": statistics.median(solver[1:]),
            "backend": planner.backend(*x.shape[:1], m), "trace": statistics.fmean(traces)}


def cases(seed: int):
    x10, o10 = instance(10, 3, 2, seed)
    x150 = np.random.default_rng(seed).normal(0.0, 0.3, (150, 2))
    yield "(a) SDP, 10 agents, k = 2 (combinations)", ("sdp", "k=2", "combinations"), x10, o10, 50.0
    yield "(a) SDP, 10 agents, k = 2 (sum_smallest)", ("sdp", "k=2", "sum_smallest"), x10, o10, 50.0
    yield "(b) SOCP, 150 agents, large-full constraints", ("socp", "full", "sum_smallest"), x150, TARGETS, 5.0
    yield "(b) SOCP, 150 agents, no constraints", ("socp", "none", "sum_smallest"), x150, TARGETS, 5.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ns = ap.parse_args(argv)
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    print("| case | objective | backend | median ms | first ms | solver ms | goal | mean tr P |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, (formulation, constraints, method), x, o, goal in cases(ns.seed):
        for objective in ("min_trace_covariance", "max_lambda2_visibility"):
            r = run(config(objective, formulation, constraints, method), x, o, ns.steps, ns.seed)
            mark = ("met" if r["median"] <= goal else "NOT met") if objective == "min_trace_covariance" else ""
            print(f"| {name} | {objective} | {r['backend']} | {r['median']:.2f} | {r['first']:.2f} | "
                  f"{r['solver']:.2f} | <= {goal:g} ms {mark} | {r['trace']:.3g} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
