"""Benchmark (not a test): how fast a hot standby coordinator takes over (issue #17).

Each trial starts a run by hand on a fresh embedded router (127.0.0.1, a free port): the
world-sim (recording to a temporary MCAP), a leader ``swarm coordinator``, a standby
``swarm coordinator --standby`` and one process per agent. Once the leader's report of step
``--kill-step`` is in, this script SIGKILLs the leader at a random moment of the next step
(0 to Δt later), and measures from its own zenoh session:

* **kill → first waypoint**: from the SIGKILL to the first waypoint any agent gets after it
  (only the standby is left to send one), as seen by this listener;
* **takeover_ms**: the new leader's own figure in its first report (from the moment it saw
  the leader's token vanish to that step's waypoints);
* in realtime, **waypoint gap**: the old leader's last waypoint to the new leader's first
  (a run without a fault: Δt);
* **recovered after**: from the takeover step to the first step whose report holds every
  guarantee, in steps (0: at once);
* **log complete**: every step of the run has exactly one report in the MCAP.

    python benchmarks/bench_standby.py [--trials 5] [--scenario fig6] [--steps 60] [--kill-step 20]

Prints one markdown table per mode (lockstep, realtime), medians and maxima over the trials.
Timing on a shared machine: run it when the machine is quiet, and read the load it prints.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from swarm import protocol as P  # noqa: E402
from swarm import transport  # noqa: E402
from swarm.scenario import load_scenario  # noqa: E402
from worldsim.logtools import iter_messages  # noqa: E402

CLI = [sys.executable, "-m", "swarm.run.cli"]


class Trial:
    """One run with a leader, a standby and the agents, watched from this process."""

    def __init__(self, scenario: str, steps: int, mode: str, tmp: Path) -> None:
        self.sc = load_scenario(scenario)
        self.scenario, self.steps, self.mode, self.tmp = scenario, steps, mode, tmp
        self.port = transport.free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.run = f"bs{uuid.uuid4().hex[:8]}"
        self.log = tmp / f"{self.run}.mcap"
        self.procs: dict[str, subprocess.Popen] = {}
        self.spawn("router", "router", "--listen", self.endpoint)
        if not transport.wait_port(self.port):
            raise RuntimeError("the router did not start")
        self.session = transport.connect(transport.TransportOptions(connect=(self.endpoint,)))
        self.bus = transport.ZenohBus(self.session)
        self.cond = threading.Condition()
        self.reports: list[tuple[float, P.StepReport]] = []
        self.waypoints: list[tuple[float, P.Waypoint]] = []
        self.subs = [self.bus.subscribe(P.report_key(self.run), self._on_report),
                     self.bus.subscribe(P.all_agents_key(self.run, "waypoint"), self._on_waypoint)]

    def _on_report(self, _key: str, data: bytes) -> None:
        with self.cond:
            self.reports.append((time.monotonic(), P.decode(data, P.StepReport)))
            self.cond.notify_all()

    def _on_waypoint(self, _key: str, data: bytes) -> None:
        t = time.monotonic()
        with self.cond:
            self.waypoints.append((t, P.decode(data, P.Waypoint)))

    def spawn(self, name: str, *args: str) -> None:
        self.procs[name] = subprocess.Popen([*CLI, *args], cwd=REPO, stdout=subprocess.DEVNULL,
                                            stderr=open(self.tmp / f"{self.run}-{name}.log", "wb"))

    def common(self) -> list[str]:
        return ["--run", self.run, "--connect", self.endpoint, "--mode", self.mode, "--steps", str(self.steps)]

    def has_token(self, member: str) -> bool:
        keys = self.bus.query_tokens(P.alive_prefix(self.run, "coordinator"), 1.0)
        return any(k.endswith(f"/{member}") for k in keys)

    def wait(self, predicate, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise RuntimeError("timed out")
            time.sleep(0.02)

    def start(self) -> None:
        self.spawn("worldsim", "worldsim", self.scenario, "--log", str(self.log), *self.common())
        self.spawn("leader", "coordinator", self.scenario, "--name", "leader", *self.common())
        self.wait(lambda: self.has_token("leader-1"), 60)
        self.spawn("standby", "coordinator", self.scenario, "--name", "standby", "--standby", *self.common())
        self.wait(lambda: self.has_token("standby"), 60)
        for i in range(self.sc.n_agents):
            self.spawn(f"agent-{i}", "agent", "--id", str(i), "--scenario", self.scenario, "--run", self.run,
                       "--connect", self.endpoint, "--mode", self.mode)

    def kill_leader_after(self, step: int) -> float:
        with self.cond:
            self.cond.wait_for(lambda: any(r.step >= step for _, r in self.reports), 120)
        time.sleep(random.uniform(0.0, self.sc.dt))
        t = time.monotonic()
        self.procs["leader"].send_signal(signal.SIGKILL)
        return t

    def result(self, t_kill: float) -> dict:
        self.procs["worldsim"].wait(180)
        time.sleep(0.5)
        with self.cond:
            reports, waypoints = list(self.reports), list(self.waypoints)
        new = [r for _, r in reports if r.coordinator == "standby" and r.status != "failover:partial"]
        first = min(new, key=lambda r: r.step)
        after = [t for t, _ in waypoints if t > t_kill]
        before = [t for t, _ in waypoints if t <= t_kill]
        held = [r.step for r in new if r.guarantees and all(ok for _, ok in r.guarantees)]
        logged = Counter(P.decode(m.data, P.StepReport).step for m in iter_messages(self.log)
                         if m.topic.endswith("/coordinator/report"))
        return {
            "kill_to_waypoint_ms": 1e3 * (min(after) - t_kill),
            "takeover_ms": first.takeover_ms,
            "gap_ms": 1e3 * (min(after) - max(before)),
            "takeover_step": first.step,
            "recovered_steps": (min(held) - first.step) if held else None,
            "partial": any(r.status == "failover:partial" for _, r in reports),
            "log_complete": sorted(logged) == list(range(self.steps)) and set(logged.values()) == {1},
        }

    def close(self) -> None:
        for sub in self.subs:
            sub.close()
        self.session.close()
        for proc in self.procs.values():  # only this trial's own children, by their handles
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)


def trial(scenario: str, steps: int, mode: str, kill_step: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t = Trial(scenario, steps, mode, Path(tmp))
        try:
            t.start()
            return t.result(t.kill_leader_after(kill_step))
        finally:
            t.close()


def _stat(values: list) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    return f"{statistics.median(values):.0f} / {max(values):.0f}"


def table(mode: str, results: list[dict], dt_ms: float) -> str:
    rows = [
        ("kill → first waypoint of the new leader, ms (median / max)",
         _stat([r["kill_to_waypoint_ms"] for r in results])),
        ("takeover_ms in the new leader's first report (median / max)", _stat([r["takeover_ms"] for r in results])),
        ("2 Δt, ms", f"{2 * dt_ms:.0f}"),
        ("steps to all guarantees held after the takeover step (median / max)",
         _stat([r["recovered_steps"] for r in results])),
        ("trials whose log has one report per step", f"{sum(r['log_complete'] for r in results)} / {len(results)}"),
    ]
    if mode == "realtime":
        rows.insert(2, ("old leader's last waypoint → new leader's first, ms (median / max)",
                        _stat([r["gap_ms"] for r in results])))
        rows.append(("trials with a failover:partial step (killed mid-publish)",
                     f"{sum(r['partial'] for r in results)} / {len(results)}"))
    lines = [f"| {mode} | |", "|---|---:|", *[f"| {a} | {b} |" for a, b in rows]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--scenario", default="fig6")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--kill-step", type=int, default=20)
    parser.add_argument("--modes", nargs="+", default=["lockstep", "realtime"], choices=P.RUN_MODES)
    ns = parser.parse_args(argv)
    dt_ms = load_scenario(ns.scenario).dt * 1e3
    print(f"load average before: {'/'.join(f'{v:.2f}' for v in os.getloadavg())}")
    for mode in ns.modes:
        results = [trial(ns.scenario, ns.steps, mode, ns.kill_step) for _ in range(ns.trials)]
        print()
        print(table(mode, results, dt_ms))
    print(f"\nload average after: {'/'.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
