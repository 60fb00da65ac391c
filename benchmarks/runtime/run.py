"""One team size: write the scenario, run `swarm up --mode realtime` as a child process,
watch it (processes and bus), stop it within the timeout and put the measurements together.

Bounded: the run is stopped after ``timeout_s`` by signalling the launcher's PID, then any
of its children's PIDs left; nothing is killed by name.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from benchmarks.runtime import bus, procs
from benchmarks.runtime.common import DT, end_launcher, free_port, say, swarm_command
from benchmarks.runtime.logs import scan_logs
from swarm import transport

SCENARIO = """\
# written by benchmarks/bench_runtime.py
name = "bench-runtime-{n}"
description = "runtime benchmark: {n} agents, 3 random-walk targets, SOCP"
dim = 2
dt = {dt}
steps = {steps}
seed = 0
formulation = "socp"
objective = "max_lambda2_visibility"

[sensing]
standoff = 0.2
tolerance = 0.1
gamma = "scale_free"

[agents]
speed = 0.2
random = {{ count = {n}, center = [0.0, 0.0], sigma = 0.3 }}

[[targets]]
position = [-0.2, 0.0]
motion = "random_walk"
sigma = 0.01
[[targets]]
position = [0.2, 0.1]
motion = "random_walk"
sigma = 0.01
[[targets]]
position = [0.0, -0.25]
motion = "random_walk"
sigma = 0.01
"""


@dataclass(frozen=True)
class Variant:
    """How a size is run: the benchmark's renice experiment, the scenario's solver and the
    launcher's --agent-nice (None: their defaults)."""

    nice_agents: int = 0
    solver: str | None = None
    agent_nice: int | None = None


@dataclass(frozen=True)
class Launch:
    n: int
    steps: int
    run: str
    cmd: list[str]
    scenario: Path
    logs: Path
    out: Path
    err: Path
    port: int


def prepare(n: int, seconds: float, workdir: Path, variant: Variant) -> Launch:
    """The scenario file and the `swarm up` command of one size."""
    steps = int(round(seconds / DT))
    run = f"benchrt-{n}-{uuid.uuid4().hex[:6]}"
    sc_path = workdir / f"bench-runtime-{n}.toml"
    text = SCENARIO.format(n=n, dt=DT, steps=steps)
    if variant.solver:
        text += f'\n[solver]\nname = "{variant.solver}"\n'
    sc_path.write_text(text)
    port = free_port()
    logs = workdir / f"logs-{n}"
    cmd = [*swarm_command(), "up", str(sc_path), "--mode", "realtime", "--steps", str(steps),
           "--run", run, "--port", str(port), "--process-logs", str(logs), "--json",
           *([] if variant.agent_nice is None else ["--agent-nice", str(variant.agent_nice)])]
    return Launch(n, steps, run, cmd, sc_path, logs, workdir / f"up-{n}.out", workdir / f"up-{n}.err", port)


def stop_launcher(proc: subprocess.Popen, sampler: procs.Sampler) -> list[int]:
    """SIGINT the launcher (its clean stop), then SIGTERM/SIGKILL; then any child PID left."""
    end_launcher(proc)
    time.sleep(1.0)
    left = [pid for pid in sampler.alive_children() if pid != proc.pid]
    for pid in left:
        say(f"left over after the launcher: pid {pid} ({sampler.procs[pid].role}): SIGKILL")
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return left


def watch(lc: Launch, proc: subprocess.Popen, sampler: procs.Sampler, lis: bus.Listener,
          t_launch: float, deadline: float) -> str:
    """Wait for the launcher, a progress line every 5 s; the outcome."""
    last_print = 0.0
    while proc.poll() is None:
        now = time.monotonic()
        if now > deadline:
            return f"timeout after {deadline - t_launch:.0f}s"
        if now - last_print >= 5.0:
            last_print = now
            agents = sum(1 for t in sampler.procs.values() if t.role == "agent")
            say(f"  {lc.n} agents: t={now - t_launch:5.1f}s  processes {agents}/{lc.n} agents, "
                f"alive {len(lis.alive_at)}, reports {len(lis.reports)}/{lc.steps}, "
                f"waypoints {len(lis.waypoints)}, poses {len(lis.poses)}, "
                f"load {os.getloadavg()[0]:.2f}")
        time.sleep(0.2)
    rc = proc.poll()
    return f"launcher exit {rc}" if rc not in (None, 0) else "completed"


def launcher_steps(out_path: Path) -> set[int] | None:
    """The launcher's own view (its --json summary): which steps its follower saw."""
    try:
        summary = json.loads(out_path.read_text().strip().splitlines()[-1])
        return {h["step"] for h in summary.get("history", [])}
    except (OSError, ValueError, IndexError, KeyError, TypeError):
        return None


def shutdown(proc: subprocess.Popen, sampler: procs.Sampler, lis: bus.Listener | None, session) -> list[int]:
    """Stop the launcher, the sampler and our listener; the PIDs left after the launcher."""
    left = stop_launcher(proc, sampler)
    time.sleep(0.5)
    sampler.stop_ev.set()
    sampler.join(5.0)
    if lis is not None:
        lis.close()
    if session is not None:
        transport._close(session)
    return left


def run_size(n: int, seconds: float, timeout_s: float, workdir: Path, variant: Variant = Variant()) -> dict:
    lc = prepare(n, seconds, workdir, variant)
    say(f"{n} agents: {' '.join(lc.cmd)}")
    load_before = os.getloadavg()
    t_launch = time.monotonic()
    with open(lc.out, "wb") as out, open(lc.err, "wb") as err:
        proc = subprocess.Popen(lc.cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err, cwd=str(workdir))
    sampler = procs.Sampler(lc.run, proc.pid, nice_agents=variant.nice_agents)
    sampler.router_port = lc.port
    sampler.start()
    session = lis = None
    outcome, t_connected = "completed", time.monotonic()
    try:
        opts = transport.TransportOptions(connect=(f"tcp/127.0.0.1:{lc.port}",), open_timeout_s=60.0)
        session = transport.connect(opts)
        lis = bus.Listener(session, lc.run)
        t_connected = time.monotonic()
        outcome = watch(lc, proc, sampler, lis, t_launch, t_launch + timeout_s)
    finally:
        left = shutdown(proc, sampler, lis, session)
    t_end = time.monotonic()
    say(f"{n} agents: {outcome} in {t_end - t_launch:.1f}s; analysing")
    res = analyse(n, lc.steps, lis, sampler, t_launch, t_connected, launcher_steps(lc.out))
    shown = " ".join(["swarm", *lc.cmd[len(swarm_command()):]])
    shown = shown.replace(str(lc.scenario), f"bench-runtime-{n}.toml").replace(str(lc.logs), f"logs-{n}")
    res.update(run=lc.run, command=shown, nice_agents=variant.nice_agents,
               solver=variant.solver or "(scenario default)",
               agent_nice="(launcher default)" if variant.agent_nice is None else variant.agent_nice,
               outcome=outcome, leftover_processes=len(left), launcher_rc=proc.returncode,
               load_before=list(load_before), load_after=list(os.getloadavg()), wall_s=t_end - t_launch,
               logs=scan_logs(lc.logs, n, res.get("tick_window_wall")),
               launcher_tail=lc.err.read_text(errors="replace")[-600:] if outcome != "completed" else "")
    return res


def analyse(n: int, steps: int, lis: bus.Listener | None, smp: procs.Sampler, t_launch: float,
            t_connected: float, seen_by_launcher: set[int] | None = None) -> dict:
    """Every measurement of one size: the bus (bus.py), then the processes over the window of
    the coordinator's ticking, first to last report (procs.py)."""
    res: dict = {"agents": n, "steps_expected": steps, "dt_s": DT}
    if lis is None:
        return res
    bad = [0]
    reports = bus.steps(res, lis, steps, seen_by_launcher, bad)
    bus.poses(res, lis, bus.waypoints(res, lis, reports, bad), bad)
    bus.startup(res, lis, n, t_launch)
    t0 = lis.first_report_mono or t_launch
    t1 = lis.last_report_mono or time.monotonic()
    res["window_s"] = t1 - t0
    procs.summarise(res, smp, n, t_launch, t0, t1)
    bus.pose_rate(res, lis, n)
    return res
