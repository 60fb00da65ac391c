"""The run summary printed by `swarm sim --json` and `swarm up --json`, built from the
coordinator's step reports, so both commands print the same object for the same run."""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from swarm.protocol import StepReport, TruthReport
from swarm.scenario import Scenario

HISTORY_FIELDS = ("step", "objective", "lambda2_visibility", "lambda2_network", "lambda2_targets",
                  "observers", "min_distance", "status", "solve_ms", "backtracks")
TIMING_FIELDS = ("solve_ms",)  # the only fields that differ between two identical runs


def history_entry(report: StepReport, truth: TruthReport | None = None) -> dict[str, Any]:
    """One step of the history; in an estimation run (``truth``: the world-sim's TruthReport
    of the step) also estimate_error, trace_covariance and nees per target (null before the
    first fix) and coverage_truth (bool), observers_truth."""
    d = report.to_dict()
    entry = {name: d[name] for name in HISTORY_FIELDS}
    entry["guarantees"] = dict(report.guarantees)
    entry["agents"] = list(report.agents)
    entry["agent_positions"] = d["waypoints"]  # where each planned agent is at the end of the step
    if report.lost:
        entry["lost"] = list(report.lost)
    if report.data_age_ms is not None:
        entry["data_age_ms"] = report.data_age_ms
    if report.network_certificate:
        entry["network_certificate"] = report.network_certificate
    if truth is not None:
        entry["estimate_error"] = list(truth.estimate_error)
        entry["trace_covariance"] = list(truth.trace_covariance)
        entry["nees"] = list(truth.nees)
        entry["coverage_truth"] = truth.coverage
        entry["observers_truth"] = list(truth.observers)
    return entry


def summarize(sc: Scenario, reports: list[StepReport], agent_positions: np.ndarray,
              target_positions: np.ndarray, *, mode: str = "sim",
              truths: dict[int, TruthReport] | None = None) -> dict[str, Any]:
    """One JSON-able object: scenario, sizes, final state, per-step history, guarantee counts.
    truths: the world-sim's TruthReports by step (estimation runs)."""
    truths = truths or {}
    last = reports[-1] if reports else None
    counts: dict[str, dict[str, int]] = {}
    for rep in reports:
        for name, held in rep.guarantees:
            c = counts.setdefault(name, {"held": 0, "of": 0})
            c["of"] += 1
            c["held"] += int(held)
    return {
        "scenario": sc.name,
        "mode": mode,
        "agents": sc.n_agents,
        "targets": sc.n_targets,
        "dim": sc.dim,
        "steps": len(reports),
        "final": {
            "objective": None if last is None else last.objective,
            "lambda2_visibility": None if last is None else last.lambda2_visibility,
            "lambda2_network": None if last is None else last.lambda2_network,
            "agent_positions": np.asarray(agent_positions, dtype=float).tolist(),
            "target_positions": np.asarray(target_positions, dtype=float).tolist(),
        },
        "history": [history_entry(r, truths.get(r.step)) for r in reports],
        "guarantees": counts,
    }


def strip_timing(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary without wall-clock fields (for comparing two runs)."""
    out = dict(summary)
    out["history"] = [{k: v for k, v in h.items() if k not in TIMING_FIELDS and k != "data_age_ms"}
                      for h in summary["history"]]
    out.pop("mode", None)
    return out


def print_summary(summary: dict, as_json: bool, log: str | None = None) -> None:
    """The summary on stdout: one JSON object, or a few human lines ending with where the run
    was recorded (`log`: the MCAP file, None: not recorded)."""
    if as_json:
        json.dump(summary, sys.stdout, indent=None, separators=(",", ":"))
        sys.stdout.write("\n")
        return
    final = summary["final"]
    print(f"{summary['scenario']}: {summary['agents']} agents, {summary['targets']} targets, "
          f"R^{summary['dim']}, {summary['steps']} steps")
    print(f"  final objective {_fmt(final['objective'])}  lambda2_V {_fmt(final['lambda2_visibility'])}  "
          f"lambda2_N {_fmt(final['lambda2_network'])}")
    for name, c in summary["guarantees"].items():
        print(f"  {name}: held on {c['held']}/{c['of']} steps")
    if log is None:
        print("  log: none (--log FILE records the run for swarm replay and swarm plot)")
    else:
        print(f"  log: {log}")


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v:.4f}".replace("-0.0000", "0.0000")  # a rounding residue (-1e-17) reads as zero
