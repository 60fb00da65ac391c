"""--costs: what one agent process costs, and what the coordinator's per-step fan-out costs,
in isolation.

A router, an idle zenoh session and one agent per rate (``swarm agent --mode realtime --rate
R``), fed like a run feeds them (a waypoint and a clock every Δt from this process); CPU of
each (psutil) over ``seconds``; then 100 Waypoint messages built, encoded and put the way
coordinator/node.py does, timed per step.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
import uuid
from contextlib import contextmanager

import numpy as np
import psutil

from benchmarks.runtime.common import DT, ROOT, free_port, pct
from benchmarks.runtime.procs import cpu_seconds
from benchmarks.runtime.report import f, markers
from swarm import protocol as P
from swarm import transport

IDLE = ("import sys, time; sys.path.insert(0, %r)\n"
        "from swarm import transport\n"
        "s = transport.connect(transport.TransportOptions(connect=(%r,)))\n"
        "time.sleep(%f)\n")


@contextmanager
def children():
    """A list to start processes into; each is terminated (then killed) on the way out."""
    procs: list[subprocess.Popen] = []
    try:
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def start(procs: list[subprocess.Popen], argv: list[str]) -> subprocess.Popen:
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    procs.append(p)
    return p


def feed(session, run: str, n_agents: int, stop: threading.Event) -> threading.Thread:
    """A thread putting a waypoint to each agent and a clock every Δt until ``stop``."""
    pubs = [session.declare_publisher(P.waypoint_key(run, i)) for i in range(n_agents)]
    clock = session.declare_publisher(P.clock_key(run))

    def drive() -> None:
        k = 0
        while not stop.is_set():
            t = time.time_ns()
            for i, pub in enumerate(pubs):
                pub.put(P.Waypoint(i, k, t, (0.05 * (k % 7), 0.01 * (k % 3))).encode())
            clock.put(P.Clock(k, t, int(DT * 1e9), "realtime").encode())
            k += 1
            stop.wait(DT)

    th = threading.Thread(target=drive, daemon=True)
    th.start()
    return th


def cpu_pct(watched: list[tuple[str, subprocess.Popen]], seconds: float) -> dict[str, float]:
    """CPU % of one core of each process over ``seconds`` from now."""
    handles, t0 = {}, {}
    for name, p in watched:
        try:
            handles[name] = psutil.Process(p.pid)
            t0[name] = cpu_seconds(handles[name])
        except psutil.Error:  # gone already: not measured
            handles.pop(name, None)
    w0 = time.monotonic()
    time.sleep(seconds)
    w = time.monotonic() - w0
    out = {}
    for name, h in handles.items():
        try:
            out[name] = round(100.0 * (cpu_seconds(h) - t0[name]) / w, 2)
        except psutil.Error:
            pass
    return out


def fanout_ms(session, run: str, steps: int = 200) -> tuple[float | None, float | None]:
    """p50 and p99 of one step's fan-out: 100 waypoints checked, encoded and put."""
    fan = [session.declare_publisher(P.waypoint_key(run, 1000 + i)) for i in range(100)]
    laps = []
    for k in range(steps):
        t = time.time_ns()
        c0 = time.perf_counter()
        rows = np.column_stack([0.1 * np.arange(100), np.full(100, 0.2)])
        for pub, data in zip(fan, P.encode_waypoints(k, t, list(range(1000, 1100)), rows)):
            pub.put(data)
        laps.append((time.perf_counter() - c0) * 1e3)
        time.sleep(0.005)
    return pct(laps, 50), pct(laps, 99)


def measure_costs(seconds: float = 20.0, rates: tuple[float, ...] = (10.0, 5.0, 2.0)) -> dict:
    """CPU % of the router, an idle session and one agent per rate, the threads of an agent
    and the 100-waypoint fan-out (ms), and the load average at the end."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    run = f"benchcost-{uuid.uuid4().hex[:6]}"
    base = [sys.executable, "-m", "swarm.run.cli"]
    out: dict = {"seconds": seconds}
    with children() as procs:
        router = start(procs, [*base, "router", "--listen", ep])
        session = transport.connect(transport.TransportOptions(connect=(ep,), open_timeout_s=30.0))
        idle = start(procs, [sys.executable, "-c", IDLE % (str(ROOT), ep, seconds + 30)])
        agents = [start(procs, [*base, "agent", "--id", str(i), "--run", run, "--mode", "realtime", "--connect", ep,
                                "--rate", str(rate), "--waypoint-timeout", "1000", "--log-level", "ERROR"])
                  for i, rate in enumerate(rates)]
        stop = threading.Event()
        th = feed(session, run, len(rates), stop)
        time.sleep(8.0)  # imports and the id claim are not what we measure
        watched = [("router", router), ("idle zenoh session (Python, connected, no traffic)", idle),
                   *((f"agent --rate {r:g} (10 Hz waypoint + clock on the bus)", a) for r, a in zip(rates, agents))]
        out["cpu_pct"] = cpu_pct(watched, seconds)
        out["threads_per_agent"] = psutil.Process(agents[0].pid).num_threads() if agents else None
        stop.set()
        th.join(2.0)
        out["fanout_100_ms_p50"], out["fanout_100_ms_p99"] = fanout_ms(session, run)
        transport._close(session)
    out["load"] = list(os.getloadavg())
    return out


def costs_markdown(c: dict, started: str) -> str:
    begin, end = markers("costs")
    lines = [begin, "", f"`python benchmarks/bench_runtime.py --costs` ({started}, load average "
             f"{'/'.join(f'{x:.2f}' for x in c['load'])} at the end): CPU over {c['seconds']:g} s, one process each.", "",
             "| process | CPU % of one core |", "|---|---:|"]
    for name, v in c.get("cpu_pct", {}).items():
        lines.append(f"| {name} | {v:.2f} |")
    lines += ["", f"Threads per agent process: {c.get('threads_per_agent')}. The coordinator's fan-out of one step "
              f"(100 waypoints checked and encoded by protocol.encode_waypoints and put, as coordinator/node.py does): p50 "
              f"{f(c.get('fanout_100_ms_p50'), 2)} ms, p99 {f(c.get('fanout_100_ms_p99'), 2)} ms.", "", end]
    return "\n".join(lines)
