"""What recording one step costs, next to what a step costs.

One step of a 100-agent, 3-target R^2 run as the world-sim records it: target states,
100 poses, 100 waypoints, clock and report (raw msgpack, encoded beforehand, as the
recorder receives bytes), the ``/scene`` update (visibility and network edges with realistic
sparsity, sensing band), the ``/report`` JSON and the per-step flush, for each fsync mode.
Not timed: the weights themselves (the world-sim's ViewerModel, ~0.03 ms at 100 agents).
``cpu`` is this thread's CPU time: wall minus cpu is time the machine gave to others.
The reference step is a real planner step (SOCP, the ``large-socp`` scenario cut to 100
agents) when the coordinator is importable, and the scenario's Δt either way.

    python benchmarks/bench_recorder.py [--agents 100] [--steps 100] [--rounds 3] [--dir DIR]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm import protocol as P  # noqa: E402
from worldsim.recorder import Recorder  # noqa: E402

RUN = "bench"
BAND = (0.1, 0.3)  # standoff 0.2 +- 0.1 (large-socp)
Q_MIN, Q_MAX = 0.1, 0.3


def weights(agents: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Band-limited Gaussian visibility (eq. 9) and the f_N network weight (eq. 10)."""
    d_vt = np.linalg.norm(agents[:, None] - targets[None], axis=2)
    vis = np.where((d_vt >= BAND[0]) & (d_vt <= BAND[1]),
                   np.exp(-7.0 * (d_vt - 0.2) ** 2 / 0.01 / 2), 0.0)
    d_aa = np.linalg.norm(agents[:, None] - agents[None], axis=2)
    net = np.where(d_aa <= Q_MIN, 1.0,
                   np.where(d_aa <= Q_MAX, np.exp(-5 * (d_aa - Q_MIN) / (Q_MAX - Q_MIN)), 0.0))
    np.fill_diagonal(net, 0.0)
    return vis, net


def step_payload(k: int, agents: np.ndarray, targets: np.ndarray) -> tuple[list, dict]:
    t = k * 100_000_000
    raw = [(P.targets_key(RUN), P.TargetStates(k, t, targets).encode())]
    raw += [(P.pose_key(RUN, i), P.AgentPose(i, k, t, p, k - 1, 0.2).encode())
            for i, p in enumerate(agents)]
    raw += [(P.waypoint_key(RUN, i), P.Waypoint(i, k, t, p).encode())
            for i, p in enumerate(agents)]
    raw.append((P.clock_key(RUN), P.Clock(k, t, 100_000_000, "realtime").encode()))
    n = len(agents)
    report = P.StepReport(k, t, "optimal", objective=-0.5, lambda2_visibility=0.5,
                          lambda2_network=0.1, lambda2_targets=(0.5, 0.6, 0.7),
                          observers=(30, 31, 29), solve_ms=40.0, agents=tuple(range(n)),
                          waypoints=agents, guarantees=(("coverage", True),))
    raw.append((P.report_key(RUN), report.encode()))
    return raw, report.to_dict()


def time_recording(path: Path, n: int, steps: int, fsync: str,
                   compression: str | None = None) -> dict[str, list[float]]:
    """Per-step wall ms of each part, plus ``total`` and ``cpu`` (this thread's CPU ms)."""
    rng = np.random.default_rng(0)
    targets = np.array([[-0.2, 0.0], [0.2, 0.1], [0.0, -0.25]])
    laps: dict[str, list[float]] = {"raw": [], "viewer": [], "report": [], "flush": [],
                                    "total": [], "cpu": []}
    extra = {} if compression is None else {"compression": compression}
    with Recorder(path, scenario_text="", scenario_name="bench", run=RUN, fsync=fsync,
                  **extra) as rec:
        for k in range(steps):
            agents = rng.normal(0.0, 0.3, size=(n, 2))
            raw, report = step_payload(k, agents, targets)
            vis, net = weights(agents, targets)
            t = k * 100_000_000
            cpu0, marks = time.thread_time(), [time.perf_counter()]
            for key, data in raw:
                rec.record_raw(key, data, t)
            marks.append(time.perf_counter())
            rec.record_viewer(k, t, agents, targets, vis, net, BAND)
            marks.append(time.perf_counter())
            rec.record_report_json(report, t)
            marks.append(time.perf_counter())
            rec.flush()
            marks.append(time.perf_counter())
            laps["cpu"].append((time.thread_time() - cpu0) * 1e3)
            laps["total"].append((marks[-1] - marks[0]) * 1e3)
            for name, a, b in zip(("raw", "viewer", "report", "flush"), marks, marks[1:]):
                laps[name].append((b - a) * 1e3)
    return laps


def planner_step_ms(n: int, repeats: int = 5) -> float | None:
    """Median planner step (ms) of large-socp cut to n agents, or None if unavailable."""
    try:
        from coordinator.from_scenario import planner_config
        from coordinator.planner import Planner
        from swarm.scenario import find_scenario, load_scenario
    except ImportError:
        return None
    sc = load_scenario(find_scenario("large-socp"))
    planner = Planner(planner_config(sc))
    x, o = sc.initial_agent_positions()[:n], sc.initial_target_positions()
    times = []
    for _ in range(repeats + 1):
        start = time.perf_counter()
        plan = planner.step(x, o, speeds=np.full(n, sc.agent_speeds()[0]))
        times.append((time.perf_counter() - start) * 1e3)
        x = np.asarray(plan.waypoints)
    return statistics.median(times[1:])  # the first solve includes building the problem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=100)
    parser.add_argument("--steps", type=int, default=100, help="steps per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--dir", default=None, help="where to write the log (default tmp)")
    parser.add_argument("--dt-ms", type=float, default=100.0, help="the run's Δt (ms)")
    parser.add_argument("--compression", default=None,
                        help="chunk compression (none, lz4, zstd; default: the recorder's)")
    ns = parser.parse_args()
    modes = ("background", "step", "off")
    laps: dict[str, dict[str, list[float]]] = {m: {} for m in modes}
    with tempfile.TemporaryDirectory(dir=ns.dir) as tmp:
        for round_ in range(ns.rounds):  # interleaved, so machine load hits every mode
            for mode in modes:
                path = Path(tmp) / f"bench-{mode}-{round_}.mcap"
                for name, values in time_recording(path, ns.agents, ns.steps, mode,
                                                    ns.compression).items():
                    laps[mode].setdefault(name, []).extend(values)
                size_kib = os.path.getsize(path) / ns.steps / 1024
    print(f"{ns.agents} agents, 3 targets, R^2; {ns.rounds} x {ns.steps} steps per mode; "
          f"compression {ns.compression or 'default'}; "
          f"log {size_kib:.1f} KiB/step; load average {os.getloadavg()[0]:.1f}")
    step_ms = planner_step_ms(ns.agents)
    for mode in modes:
        med = {k: statistics.median(v) for k, v in laps[mode].items()}
        parts = " ".join(f"{k}={med[k]:.2f}" for k in ("raw", "viewer", "report", "flush"))
        line = (f"fsync={mode:10s} median ms/step: {parts} | total={med['total']:.2f} "
                f"(p90 {np.percentile(laps[mode]['total'], 90):.2f}) cpu={med['cpu']:.2f} "
                f"(p90 {np.percentile(laps[mode]['cpu'], 90):.2f})"
                f" | {100 * med['total'] / ns.dt_ms:.1f} % of dt={ns.dt_ms:g} ms")
        if step_ms is not None:
            line += f", {100 * med['total'] / step_ms:.1f} % of a planner step"
        print(line)
    if step_ms is not None:
        print(f"planner step (SOCP, large-socp cut to {ns.agents} agents): median {step_ms:.1f} ms")


if __name__ == "__main__":
    main()
