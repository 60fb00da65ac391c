"""Benchmark (not a test): the distributed runtime in realtime mode, 10/50/100 agent processes.

For each team size it writes a scenario TOML (SOCP, 3 random-walk targets, agents from
``random = {count, center, sigma}``, speed 0.2, standoff 0.2, tolerance 0.1, gamma
"scale_free", Δt = 0.1 s), runs

    swarm up SCENARIO --mode realtime --steps N --run RUN --port PORT --process-logs DIR --json

as a child process (``--port`` so that it knows where the router is, ``--json`` for the
launcher's own list of the steps it saw), and watches the run from outside:

* its own zenoh client session (127.0.0.1 only) subscribed to ``swarm/RUN/coordinator/report``,
  ``swarm/RUN/agent/*/waypoint``, ``swarm/RUN/agent/*/pose`` and the agents' liveliness tokens;
  the callbacks only append (arrival wall-clock ns, payload); decoding happens after the run;
* every second, /proc: VmRSS / RssAnon (status) and utime+stime (stat) of every process whose
  command line contains the run name, plus the router (the launcher's child with ``router``
  in its command line), /proc/stat for the whole machine and os.getloadavg(), and from
  /proc/net/tcp the bytes queued toward the coordinator, the world-sim and this benchmark
  (the router's send queue to each plus its receive queue).

Measured per size: missed steps (absent reports), late steps (tick interval > 1.5·Δt),
schedule slip, solve_ms, data_age_ms, tick-to-waypoint delivery, tick to the last waypoint of
a step, pose-to-waypoint, RSS per agent, CPU of each role. Prints a markdown table, writes
docs/runtime.md (only the part between the ``bench:begin``/``bench:end`` markers is
regenerated; text outside them is kept).

    python benchmarks/bench_runtime.py [--sizes 10 50 100] [--seconds 60] [--json]

Variants, each written to its own labelled section of the doc: ``--solver auto`` (a
``[solver]`` table in the scenario), ``--nice-agents 10`` (an experiment: the benchmark
renices every agent thread, which changes the system under test), ``--costs`` (one agent's
CPU at --rate 10/5/2 (2 = the default at Δt = 0.1 s) with a run's traffic, and the coordinator's 100-waypoint fan-out, in
isolation).

Bounded: each run is stopped after ``--timeout`` seconds (default 150 + 2·seconds) by
signalling the launcher's PID, then its children's PIDs; nothing is killed by name.
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from swarm import protocol as P  # noqa: E402
from swarm import membership, transport  # noqa: E402

DT = 0.1
CLK_TCK = os.sysconf("SC_CLK_TCK")
ROLES = ("router", "worldsim", "coordinator", "agent")
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"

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


def say(msg: str) -> None:
    print(f"[bench_runtime {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(values, q: float) -> float | None:
    """The q-th percentile (0..100, linear interpolation), None for no data."""
    xs = sorted(v for v in values if v is not None)
    if not xs:
        return None
    pos = (len(xs) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


# --------------------------------------------------------------------------- /proc
def read_cmdline(pid: int) -> list[str] | None:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            raw = f.read()
    except OSError:
        return None
    return [a.decode(errors="replace") for a in raw.split(b"\0") if a]


def read_stat(pid: int) -> tuple[int, int, int] | None:
    """(ppid, utime+stime ticks, start time in ticks since boot: with the pid, the identity)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return None
    rest = text[text.rindex(")") + 2:].split()
    return int(rest[1]), int(rest[11]) + int(rest[12]), int(rest[19])


def proc_state(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return None
    return text[text.rindex(")") + 2:].split()[0]


def read_mem(pid: int) -> tuple[int, int] | None:
    """(VmRSS kB, RssAnon kB)."""
    rss = anon = None
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1])
                elif line.startswith("RssAnon:"):
                    anon = int(line.split()[1])
    except OSError:
        return None
    if rss is None:
        return None
    return rss, anon or 0


def machine_ticks() -> tuple[int, int]:
    """(busy, total) jiffies over all CPUs from /proc/stat."""
    with open("/proc/stat") as f:
        parts = [int(x) for x in f.readline().split()[1:]]
    idle = parts[3] + (parts[4] if len(parts) > 4 else 0)
    total = sum(parts[:8])
    return total - idle, total


def tcp_table() -> dict[int, tuple[int, int, int, int]]:
    """/proc/net/tcp: inode -> (local port, remote port, tx_queue, rx_queue) bytes."""
    out = {}
    try:
        with open("/proc/net/tcp") as fh:
            next(fh)
            for line in fh:
                p = line.split()
                tx, rx = (int(x, 16) for x in p[4].split(":"))
                out[int(p[9])] = (int(p[1].split(":")[1], 16), int(p[2].split(":")[1], 16), tx, rx)
    except (OSError, ValueError, IndexError, StopIteration):
        pass
    return out


def socket_inodes(pid: int) -> list[int]:
    out = []
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:["):
                out.append(int(link[8:-1]))
    except OSError:
        pass
    return out


def role_of(pid: int, argv: list[str], launcher_pid: int) -> str:
    if pid == launcher_pid:
        return "launcher"
    if "swarm.run.cli" in argv:
        i = argv.index("swarm.run.cli")
        if i + 1 < len(argv) and argv[i + 1] in ROLES:
            return argv[i + 1]
    for r in ROLES:
        if r in argv:
            return r
    return "other"


@dataclass
class ProcTrack:
    pid: int
    role: str
    argv: list[str]
    first_mono: float
    start_ticks: int
    samples: list[tuple[float, int]] = field(default_factory=list)  # (mono, ticks)
    rss_kb: list[tuple[float, int, int]] = field(default_factory=list)  # (mono, rss, anon)


class Sampler(threading.Thread):
    """Every `period` s: the run's processes (by run name, plus the launcher's router child)."""

    def __init__(self, run: str, launcher_pid: int, period: float = 1.0, nice_agents: int = 0) -> None:
        super().__init__(daemon=True)
        self.nice_agents = nice_agents
        self.niced: set[int] = set()
        self.run_name, self.launcher_pid, self.period = run, launcher_pid, period
        self.procs: dict[int, ProcTrack] = {}
        self.ignored: set[tuple[int, int]] = set()  # (pid, start time): pids get reused
        self.machine: list[tuple[float, int, int]] = []  # (mono, busy, total)
        self.loads: list[tuple[float, tuple[float, float, float]]] = []
        self.self_ticks: list[tuple[float, int]] = []
        self.stop_ev = threading.Event()
        self.router_port: int | None = None
        # bytes queued toward a subscriber: the router's socket send queue to it plus its own
        # receive queue (what it has not read yet), per sample: role -> [(mono, bytes)]
        self.backlog: dict[str, list[tuple[float, int]]] = {}

    def discover(self, now: float) -> None:
        for name in os.listdir("/proc"):
            if not name.isdigit():
                continue
            pid = int(name)
            if pid in self.procs:
                continue
            st = read_stat(pid)
            if st is None or (pid, st[2]) in self.ignored:
                continue
            argv = read_cmdline(pid)
            if not argv:  # gone, a zombie or a kernel thread
                continue
            child = st is not None and st[0] == self.launcher_pid
            if child and role_of(pid, argv, self.launcher_pid) == "other":
                continue  # forked by the launcher, not yet exec'd (its argv): look again next time
            mine = any(self.run_name in a for a in argv)
            router = child and "router" in argv
            if pid == os.getpid() or not (mine or router):
                if not child:
                    self.ignored.add((pid, st[2]))
                continue
            self.procs[pid] = ProcTrack(pid, role_of(pid, argv, self.launcher_pid), argv, now, st[2])

    def sample_once(self) -> None:
        now = time.monotonic()
        self.discover(now)
        for t in self.procs.values():
            st = read_stat(t.pid)
            if st is None or st[2] != t.start_ticks:
                continue
            mem = read_mem(t.pid)
            t.samples.append((now, st[1]))
            if mem is not None:
                t.rss_kb.append((now, mem[0], mem[1]))
        if self.nice_agents:
            self.renice_agents()
        if self.router_port:
            self.sample_backlog(now)
        busy, total = machine_ticks()
        self.machine.append((now, busy, total))
        self.loads.append((now, os.getloadavg()))
        st = read_stat(os.getpid())
        if st is not None:
            self.self_ticks.append((now, st[1]))

    def sample_backlog(self, now: float) -> None:
        """Bytes in flight toward the coordinator, the world-sim and this benchmark (TCP queues)."""
        table = tcp_table()
        watch = [(t.role, t.pid) for t in self.procs.values() if t.role in ("coordinator", "worldsim")]
        watch.append(("benchmark", os.getpid()))
        for role, pid in watch:
            total = 0
            for ino in socket_inodes(pid):
                row = table.get(ino)
                if row is None or row[1] != self.router_port:
                    continue
                local = row[0]
                total += row[3]  # its receive queue
                for lp, rp, tx, _rx in table.values():  # the router's end of that connection
                    if lp == self.router_port and rp == local:
                        total += tx
            self.backlog.setdefault(role, []).append((now, total))

    def renice_agents(self) -> None:
        """Experiment (--nice-agents): every thread of every agent process to that niceness."""
        for t in self.procs.values():
            if t.role != "agent":
                continue
            try:
                tids = [int(x) for x in os.listdir(f"/proc/{t.pid}/task")]
            except OSError:
                continue
            for tid in tids:
                if tid in self.niced:
                    continue
                try:
                    os.setpriority(os.PRIO_PROCESS, tid, self.nice_agents)
                    self.niced.add(tid)
                except OSError:
                    pass

    def run(self) -> None:
        while not self.stop_ev.is_set():
            try:
                self.sample_once()
            except Exception as exc:  # noqa: BLE001 - keep sampling whatever /proc does
                say(f"sampler: {exc!r}")
            self.stop_ev.wait(self.period)

    def alive_children(self) -> list[int]:
        out = []
        for pid, t in self.procs.items():
            st = read_stat(pid)
            if st is not None and st[2] == t.start_ticks and proc_state(pid) not in ("Z", "X", None):
                out.append(pid)
        return out


def ticks_between(samples: list[tuple[float, int]], t0: float, t1: float) -> tuple[float, float] | None:
    """CPU seconds and the wall seconds they cover, for the samples inside [t0, t1]."""
    inside = [s for s in samples if t0 <= s[0] <= t1]
    if len(inside) < 2:
        return None
    return (inside[-1][1] - inside[0][1]) / CLK_TCK, inside[-1][0] - inside[0][0]


# --------------------------------------------------------------------------- bus
class Listener:
    """Our own zenoh client: raw (arrival ns, payload) of reports, waypoints and poses."""

    def __init__(self, session, run: str) -> None:
        self.reports: list[tuple[int, bytes]] = []
        self.waypoints: list[tuple[int, bytes]] = []
        self.poses: list[tuple[int, bytes]] = []
        self.alive_at: dict[int, float] = {}
        self.gone: list[tuple[float, object]] = []
        self.first_report_mono: float | None = None
        self.last_report_mono: float | None = None
        self.subs = [
            session.declare_subscriber(P.report_key(run), self._on_report),
            session.declare_subscriber(f"{P.run_prefix(run)}/agent/*/waypoint",
                                       lambda s: self.waypoints.append((time.time_ns(), s.payload.to_bytes()))),
            session.declare_subscriber(P.all_poses_key(run),
                                       lambda s: self.poses.append((time.time_ns(), s.payload.to_bytes()))),
        ]
        self.watcher = membership.AliveWatcher(session, run, "agent", on_alive=self._on_alive,
                                              on_gone=lambda m: self.gone.append((time.monotonic(), m)))

    def _on_report(self, sample) -> None:
        now = time.monotonic()
        self.reports.append((time.time_ns(), sample.payload.to_bytes()))
        if self.first_report_mono is None:
            self.first_report_mono = now
        self.last_report_mono = now

    def _on_alive(self, member) -> None:
        if isinstance(member, int):
            self.alive_at.setdefault(member, time.monotonic())

    def close(self) -> None:
        self.watcher.close()
        for s in self.subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001
                pass


# --------------------------------------------------------------------------- one run
def swarm_command() -> list[str]:
    exe = shutil.which("swarm")
    return [exe] if exe else [sys.executable, "-m", "swarm.run.cli"]


def stop_launcher(proc: subprocess.Popen, sampler: Sampler) -> list[int]:
    """SIGINT the launcher (its clean stop), then SIGTERM/SIGKILL; then any child PID left."""
    for sig, wait in ((signal.SIGINT, 20.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            break
        say(f"sending {sig.name} to the launcher (pid {proc.pid})")
        proc.send_signal(sig)
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            pass
    time.sleep(1.0)
    left = [pid for pid in sampler.alive_children() if pid != proc.pid]
    for pid in left:
        say(f"left over after the launcher: pid {pid} ({sampler.procs[pid].role}): SIGKILL")
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return left


def run_size(n: int, seconds: float, timeout_s: float, workdir: Path, nice_agents: int = 0,
             solver: str | None = None, agent_nice: int | None = None) -> dict:
    steps = int(round(seconds / DT))
    run = f"benchrt-{n}-{uuid.uuid4().hex[:6]}"
    sc_path = workdir / f"bench-runtime-{n}.toml"
    text = SCENARIO.format(n=n, dt=DT, steps=steps)
    if solver:
        text += f'\n[solver]\nname = "{solver}"\n'
    sc_path.write_text(text)
    port = free_port()
    logs = workdir / f"logs-{n}"
    cmd = [*swarm_command(), "up", str(sc_path), "--mode", "realtime", "--steps", str(steps),
           "--run", run, "--port", str(port), "--process-logs", str(logs), "--json",
           *([] if agent_nice is None else ["--agent-nice", str(agent_nice)])]
    say(f"{n} agents: {' '.join(cmd)}")
    out_path = workdir / f"up-{n}.out"
    load_before = os.getloadavg()
    t_launch = time.monotonic()
    err_path = workdir / f"up-{n}.err"
    with open(out_path, "wb") as out, open(err_path, "wb") as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=err, cwd=str(workdir))
    sampler = Sampler(run, proc.pid, nice_agents=nice_agents)
    sampler.router_port = port
    sampler.start()
    session = listener = None
    deadline = t_launch + timeout_s
    outcome = "completed"
    t_connected = time.monotonic()
    try:
        opts = transport.TransportOptions(connect=(f"tcp/127.0.0.1:{port}",), open_timeout_s=60.0)
        session = transport.connect(opts)
        listener = Listener(session, run)
        t_connected = time.monotonic()
        last_print = 0.0
        while proc.poll() is None:
            now = time.monotonic()
            if now > deadline:
                outcome = f"timeout after {timeout_s:.0f}s"
                break
            if now - last_print >= 5.0:
                last_print = now
                agents = sum(1 for t in sampler.procs.values() if t.role == "agent")
                say(f"  {n} agents: t={now - t_launch:5.1f}s  processes {agents}/{n} agents, "
                    f"alive {len(listener.alive_at)}, reports {len(listener.reports)}/{steps}, "
                    f"waypoints {len(listener.waypoints)}, poses {len(listener.poses)}, "
                    f"load {os.getloadavg()[0]:.2f}")
            time.sleep(0.2)
        rc = proc.poll()
        if rc not in (None, 0):
            outcome = f"launcher exit {rc}"
    finally:
        left = stop_launcher(proc, sampler)
        time.sleep(0.5)
        sampler.stop_ev.set()
        sampler.join(5.0)
        if listener is not None:
            listener.close()
        if session is not None:
            transport._close(session)
    t_end = time.monotonic()
    say(f"{n} agents: {outcome} in {t_end - t_launch:.1f}s; analysing")
    launcher_steps = None
    try:  # the launcher's own view (--json summary): which steps its follower saw
        summary = json.loads(out_path.read_text().strip().splitlines()[-1])
        launcher_steps = {h["step"] for h in summary.get("history", [])}
    except (OSError, ValueError, IndexError, KeyError, TypeError):
        pass
    res = analyse(n, steps, listener, sampler, t_launch, t_connected, launcher_steps)
    shown = " ".join(["swarm", *cmd[len(swarm_command()):]])
    shown = shown.replace(str(sc_path), f"bench-runtime-{n}.toml").replace(str(logs), f"logs-{n}")
    res.update(run=run, command=shown,
               nice_agents=nice_agents, solver=solver or "(scenario default)",
               agent_nice="(launcher default)" if agent_nice is None else agent_nice, outcome=outcome, leftover_processes=len(left), launcher_rc=proc.returncode,
               load_before=list(load_before), load_after=list(os.getloadavg()),
               wall_s=t_end - t_launch, logs=scan_logs(logs, n, res.get("tick_window_wall")),
               launcher_tail=err_path.read_text(errors="replace")[-600:] if outcome != "completed" else "")
    return res


def _log_time(line: str) -> float | None:
    """Wall-clock seconds of a role's log line ("2026-01-01 12:00:00,123 ...", local time)."""
    try:
        return time.mktime(time.strptime(line[:19], "%Y-%m-%d %H:%M:%S")) + int(line[20:23]) / 1000
    except (ValueError, IndexError):
        return None


def scan_logs(logs: Path, n_agents: int, window: tuple[float, float] | None) -> dict:
    """Counts of notable lines in the process logs (warnings the roles print), those with a
    time stamp counted only inside ``window`` (first to last tick, wall-clock s): what happens
    before the first step (agents waiting) or after the last (agents leaving) is not counted."""
    lo, hi = window or (float("-inf"), float("inf"))

    def inside(line: str) -> bool:
        t = _log_time(line)
        return t is None or lo <= t < hi
    counts = {"agent_holding": 0, "agent_dropped": 0, "coordinator_lost": 0, "coordinator_warnings": 0,
              "mass_loss_events": 0, "team_timeout": 0,
              "errors": 0, "tracebacks": 0}
    if not logs.is_dir():
        return counts
    for f in logs.glob("*.log"):
        text = f.read_text(errors="replace")
        counts["errors"] += text.count(" ERROR ")
        counts["tracebacks"] += text.count("Traceback")
        if f.name.startswith("agent-"):
            counts["agent_holding"] += sum(1 for ln in text.splitlines() if "holding position" in ln and inside(ln))
            counts["agent_dropped"] += text.count("dropped a message")
        elif f.name == "coordinator.log":
            lost_lines = [ln for ln in text.splitlines() if ln.endswith(" lost") and inside(ln)]
            counts["coordinator_lost"] += len(lost_lines)
            counts["coordinator_warnings"] += text.count("WARNING")
            per_second: dict[str, int] = {}
            for ln in lost_lines:  # "2026-01-01 12:00:00,123 ..." -> seconds
                per_second[ln[:19]] = per_second.get(ln[:19], 0) + 1
            # a burst: most of the team lost within a second or two (the coordinator's link, not the agents)
            secs = sorted(per_second)
            bursts, i = 0, 0
            while i < len(secs):
                j, total = i, 0
                while j < len(secs) and j - i < 2:
                    total += per_second[secs[j]]
                    j += 1
                if total >= max(2, n_agents // 2):
                    bursts += 1
                    i = j
                else:
                    i += 1
            counts["mass_loss_events"] = bursts
            counts["team_timeout"] = text.count("agents alive after")
    return counts


# --------------------------------------------------------------------------- analysis
def _decoded(raw, cls, bad: list[int]):
    """(arrival, message) for each raw (arrival, payload) that decodes as cls; bad[0] counts
    the others."""
    for arr, data in raw:
        try:
            yield arr, P.decode(data, cls)
        except P.ProtocolError:
            bad[0] += 1


def analyse(n: int, steps: int, lis: Listener | None, smp: Sampler, t_launch: float,
            t_connected: float, launcher_steps: set[int] | None = None) -> dict:
    res: dict = {"agents": n, "steps_expected": steps, "dt_s": DT}
    if lis is None:
        return res
    reports: dict[int, tuple[int, P.StepReport]] = {}
    bad = [0]
    for arr, r in _decoded(lis.reports, P.StepReport, bad):
        reports.setdefault(r.step, (arr, r))
    ks = sorted(k for k in reports if k < steps)
    if ks:
        res["tick_window_wall"] = (reports[ks[0]][1].t_ns / 1e9, reports[ks[-1]][1].t_ns / 1e9)
    res["steps_reported"] = len(ks)
    # missed: a step neither we nor the launcher's follower heard a report of (zenoh's default
    # congestion control drops samples toward a slow subscriber, so one listener may miss some)
    seen = set(ks) | {k for k in (launcher_steps or ()) if 0 <= k < steps}
    res["steps_missed"] = steps - len(seen)
    res["steps_launcher_saw"] = None if launcher_steps is None else len({k for k in launcher_steps if 0 <= k < steps})
    res["reports_lost_to_bench"] = len(seen) - len(ks)
    dt_ns = DT * 1e9
    ticks = [reports[k][1].t_ns for k in ks]
    intervals = [(ticks[i] - ticks[i - 1]) / 1e6 for i in range(1, len(ticks))]
    res["late_steps"] = sum(1 for iv in intervals if iv > 1.5 * DT * 1e3)
    res["interval_ms_max"] = max(intervals) if intervals else None
    res["interval_ms_p99"] = pct(intervals, 99)
    if ticks:
        slip = [(reports[k][1].t_ns - ticks[0] - (k - ks[0]) * dt_ns) / 1e6 for k in ks]
        res["slip_ms_p99"], res["slip_ms_max"] = pct(slip, 99), max(slip)
        res["behind_by_dt"] = sum(1 for s in slip if s > DT * 1e3)
    solve = [reports[k][1].solve_ms for k in ks]
    age = [reports[k][1].data_age_ms for k in ks]
    res["solve_ms_p50"], res["solve_ms_p99"], res["solve_ms_max"] = pct(solve, 50), pct(solve, 99), max(solve, default=None)
    res["data_age_ms_p50"], res["data_age_ms_p99"] = pct(age, 50), pct(age, 99)
    res["tick_to_report_ms_p50"] = pct([(reports[k][0] - reports[k][1].t_ns) / 1e6 for k in ks], 50)
    planned = [len(reports[k][1].agents) for k in ks]
    res["planned_min"], res["planned_max"] = min(planned, default=0), max(planned, default=0)
    res["steps_with_all_agents"] = sum(1 for p in planned if p == n)
    res["lost_agents"] = sorted({a for k in ks for a in reports[k][1].lost})
    statuses: dict[str, int] = {}
    for k in ks:
        statuses[reports[k][1].status] = statuses.get(reports[k][1].status, 0) + 1
    res["statuses"] = statuses

    # waypoints
    per_step: dict[int, list[int]] = {}
    wps: list[tuple[int, int, int, int]] = []  # (agent, step, t_ns, arrival)
    for arr, w in _decoded(lis.waypoints, P.Waypoint, bad):
        wps.append((w.agent_id, w.step, w.t_ns, arr))
        per_step.setdefault(w.step, []).append(arr - w.t_ns)
    deliver = [d / 1e6 for _, _, t, a in wps for d in (a - t,)]
    res["tick_to_wp_ms_p50"], res["tick_to_wp_ms_p99"] = pct(deliver, 50), pct(deliver, 99)
    last = {k: max(v) / 1e6 for k, v in per_step.items() if k in reports}
    res["tick_to_last_wp_ms_p50"], res["tick_to_last_wp_ms_p99"] = pct(last.values(), 50), pct(last.values(), 99)
    res["tick_to_last_wp_ms_max"] = max(last.values(), default=None)
    got = {(i, k) for i, k, _, _ in wps if k in reports}
    res["waypoints_missing"] = sum(len(reports[k][1].agents) for k in ks) - len(got)
    summed = [last[k] + reports[k][1].data_age_ms for k in ks if k in last and reports[k][1].data_age_ms is not None]
    res["age_plus_last_ms_p50"], res["age_plus_last_ms_p99"] = pct(summed, 50), pct(summed, 99)
    post_solve = [last[k] - reports[k][1].solve_ms for k in ks if k in last]
    res["last_wp_minus_solve_ms_p50"], res["last_wp_minus_solve_ms_p99"] = pct(post_solve, 50), pct(post_solve, 99)

    # poses
    pose_t: dict[int, list[int]] = {}
    pose_first_ack: dict[tuple[int, int], int] = {}
    transit = []
    for arr, p in _decoded(lis.poses, P.AgentPose, bad):
        pose_t.setdefault(p.agent_id, []).append(p.t_ns)
        transit.append((arr - p.t_ns) / 1e6)
        pose_first_ack.setdefault((p.agent_id, p.waypoint_step), arr)
    res["bad_messages"] = bad[0]  # reports, waypoints and poses that did not decode
    for v in pose_t.values():
        v.sort()
    res["pose_transit_ms_p50"], res["pose_transit_ms_p99"] = pct(transit, 50), pct(transit, 99)
    p2w, react = [], []
    for i, k, t, a in wps:
        ts = pose_t.get(i)
        if ts:
            j = bisect.bisect_right(ts, t) - 1
            if j >= 0:
                p2w.append((a - ts[j]) / 1e6)
        ack = pose_first_ack.get((i, k))
        if ack is not None:
            react.append((ack - a) / 1e6)
    res["pose_to_wp_ms_p50"], res["pose_to_wp_ms_p99"] = pct(p2w, 50), pct(p2w, 99)
    res["agent_react_ms_p50"], res["agent_react_ms_p99"] = pct(react, 50), pct(react, 99)

    # startup
    if lis.alive_at:
        res["agents_alive_max"] = len(lis.alive_at)
        if len(lis.alive_at) >= n:
            res["all_alive_s"] = max(lis.alive_at.values()) - t_launch
    if lis.first_report_mono is not None:
        res["first_step_s"] = lis.first_report_mono - t_launch
    res["agents_gone_during_run"] = len(lis.gone)

    # processes: window = the coordinator's ticking (first to last report)
    t0 = lis.first_report_mono or t_launch
    t1 = lis.last_report_mono or time.monotonic()
    res["window_s"] = t1 - t0
    cpu: dict[str, float] = {}
    rss: dict[str, list[tuple[int, int]]] = {}
    counts: dict[str, int] = {}
    for tr in smp.procs.values():
        counts[tr.role] = counts.get(tr.role, 0) + 1
        c = ticks_between(tr.samples, t0, t1)
        if c is not None and c[1] > 0:
            cpu[tr.role] = cpu.get(tr.role, 0.0) + 100.0 * c[0] / c[1]
        mem = [(r, a) for m, r, a in tr.rss_kb if t0 <= m <= t1] or [(r, a) for _, r, a in tr.rss_kb]
        if mem:
            rss.setdefault(tr.role, []).append((max(r for r, _ in mem), max(a for _, a in mem)))
    res["process_counts"] = counts
    res["other_processes"] = [" ".join(tr.argv)[:160] for tr in smp.procs.values() if tr.role == "other"]
    agent_first = [tr.first_mono for tr in smp.procs.values() if tr.role == "agent"]
    if len(agent_first) >= n:
        res["all_spawned_s"] = max(agent_first) - t_launch
    res["cpu_pct"] = {r: round(v, 1) for r, v in cpu.items()}
    if cpu.get("coordinator") is not None and res.get("steps_reported"):
        res["coordinator_cpu_ms_per_step"] = cpu["coordinator"] / 100.0 * res["window_s"] * 1e3 / res["steps_reported"]
    na = counts.get("agent", 0)
    res["cpu_pct_per_agent"] = cpu.get("agent", 0.0) / na if na else None
    agent_rss = [r / 1024 for r, _ in rss.get("agent", [])]
    agent_anon = [a / 1024 for _, a in rss.get("agent", [])]
    res["agent_rss_mb_median"] = statistics.median(agent_rss) if agent_rss else None
    res["agent_rss_mb_max"] = max(agent_rss) if agent_rss else None
    res["agent_anon_mb_median"] = statistics.median(agent_anon) if agent_anon else None
    for role in ("router", "worldsim", "coordinator", "launcher"):
        if rss.get(role):
            res[f"{role}_rss_mb"] = max(r for r, _ in rss[role]) / 1024
    for role, series in smp.backlog.items():
        vals = [b for m, b in series if t0 <= m <= t1]
        if vals:
            res[f"backlog_kb_{role}_p50"] = pct(vals, 50) / 1024
            res[f"backlog_kb_{role}_max"] = max(vals) / 1024
    inside = [m for m in smp.machine if t0 <= m[0] <= t1]
    if len(inside) >= 2:
        busy = inside[-1][1] - inside[0][1]
        total = inside[-1][2] - inside[0][2]
        ncpu = os.cpu_count() or 1
        res["machine_busy_pct"] = 100.0 * ncpu * busy / total if total else None  # of ncpu*100
        run_cpu = sum(cpu.values())
        bench = ticks_between(smp.self_ticks, t0, t1)
        res["bench_cpu_pct"] = 100.0 * bench[0] / bench[1] if bench and bench[1] else None
        if res["machine_busy_pct"] is not None:
            res["other_cpu_pct"] = res["machine_busy_pct"] - run_cpu - (res["bench_cpu_pct"] or 0.0)
    loads = [l for m, l in smp.loads if t0 <= m <= t1]
    if loads:
        res["load1_max"] = max(l[0] for l in loads)
        res["load1_mean"] = statistics.fmean(l[0] for l in loads)
    if len(lis.reports) >= 2:
        w0, w1 = min(a for a, _ in lis.reports), max(a for a, _ in lis.reports)
        inwin = sum(1 for a, _ in lis.poses if w0 <= a <= w1)
        res["poses_per_agent_s"] = inwin / max(n, 1) / max((w1 - w0) / 1e9, 1e-9)
    return res


# --------------------------------------------------------------------------- output
def f(v, nd: int = 1) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def pair(r: dict, a: str, b: str, nd: int = 1) -> str:
    return f"{f(r.get(a), nd)} / {f(r.get(b), nd)}"


ROWS = [
    ("outcome", lambda r: r.get("outcome", "–"), ""),
    ("steps reported / expected", lambda r: f"{r.get('steps_reported', 0)} / {r['steps_expected']}", ""),
    ("steps the launcher's follower saw", lambda r: f(r.get("steps_launcher_saw")), ""),
    ("**missed steps** (no report, neither here nor in the launcher)", lambda r: f(r.get("steps_missed")), "0 (100 agents)"),
    ("reports the launcher got and this benchmark did not (dropped on the way)", lambda r: f(r.get("reports_lost_to_bench")), ""),
    ("late steps (tick interval > 1.5·Δt)", lambda r: f(r.get("late_steps")), ""),
    ("tick interval p99 / max, ms", lambda r: pair(r, "interval_ms_p99", "interval_ms_max"), ""),
    ("schedule slip p99 / max, ms (tick k − (tick 0 + k·Δt))", lambda r: pair(r, "slip_ms_p99", "slip_ms_max"), ""),
    ("agents planned per step min / max", lambda r: f"{r.get('planned_min', '–')} / {r.get('planned_max', '–')}", ""),
    ("solve_ms p50 / p99 (report)", lambda r: pair(r, "solve_ms_p50", "solve_ms_p99"), ""),
    ("data_age_ms p50 / p99 (report: oldest pose at the tick)", lambda r: pair(r, "data_age_ms_p50", "data_age_ms_p99"), ""),
    ("tick → waypoint delivered p50 / p99, ms (all agents)", lambda r: pair(r, "tick_to_wp_ms_p50", "tick_to_wp_ms_p99"), ""),
    ("**tick → last waypoint of the step** p50 / p99, ms", lambda r: pair(r, "tick_to_last_wp_ms_p50", "tick_to_last_wp_ms_p99"), "p99 ≤ 50"),
    ("  of which after the solve (last − solve_ms) p50 / p99, ms", lambda r: pair(r, "last_wp_minus_solve_ms_p50", "last_wp_minus_solve_ms_p99"), ""),
    ("data_age + tick → last waypoint p50 / p99, ms", lambda r: pair(r, "age_plus_last_ms_p50", "age_plus_last_ms_p99"), ""),
    ("pose → waypoint per agent p50 / p99, ms", lambda r: pair(r, "pose_to_wp_ms_p50", "pose_to_wp_ms_p99"), ""),
    ("pose transit (agent put → bench) p50 / p99, ms", lambda r: pair(r, "pose_transit_ms_p50", "pose_transit_ms_p99"), ""),
    ("agent reaction (waypoint → its pose) p50 / p99, ms", lambda r: pair(r, "agent_react_ms_p50", "agent_react_ms_p99"), ""),
    ("waypoints this benchmark did not receive", lambda r: f(r.get("waypoints_missing")), ""),
    ("TCP backlog toward the coordinator p50 / max, kB (router send queue + its receive queue)",
     lambda r: pair(r, "backlog_kb_coordinator_p50", "backlog_kb_coordinator_max", 0), ""),
    ("TCP backlog toward the world-sim / this benchmark, max kB",
     lambda r: f"{f(r.get('backlog_kb_worldsim_max'), 0)} / {f(r.get('backlog_kb_benchmark_max'), 0)}", ""),
    ("**agent RSS median / max, MB** (VmRSS)", lambda r: pair(r, "agent_rss_mb_median", "agent_rss_mb_max"), "max < 60 (100 agents)"),
    ("agent RssAnon median, MB (private part)", lambda r: f(r.get("agent_anon_mb_median")), ""),
    ("RSS router / worldsim / coordinator, MB", lambda r: f"{f(r.get('router_rss_mb'), 0)} / {f(r.get('worldsim_rss_mb'), 0)} / {f(r.get('coordinator_rss_mb'), 0)}", ""),
    ("CPU % router", lambda r: f(r.get("cpu_pct", {}).get("router")), ""),
    ("CPU % worldsim", lambda r: f(r.get("cpu_pct", {}).get("worldsim")), ""),
    ("CPU % coordinator", lambda r: f(r.get("cpu_pct", {}).get("coordinator")), ""),
    ("coordinator CPU per step, ms (CPU % × window / steps)", lambda r: f(r.get("coordinator_cpu_ms_per_step")), ""),
    ("CPU % agents total / per agent", lambda r: f"{f(r.get('cpu_pct', {}).get('agent'))} / {f(r.get('cpu_pct_per_agent'), 2)}", ""),
    ("CPU % launcher / this benchmark", lambda r: f"{f(r.get('cpu_pct', {}).get('launcher'))} / {f(r.get('bench_cpu_pct'))}", ""),
    ("machine busy % (of 200) / not ours", lambda r: f"{f(r.get('machine_busy_pct'))} / {f(r.get('other_cpu_pct'))}", ""),
    ("load average (1 min) mean / max during the run", lambda r: pair(r, "load1_mean", "load1_max", 2), ""),
    ("startup: all agent processes up / all alive / first step, s after launch",
     lambda r: f"{f(r.get('all_spawned_s'))} / {f(r.get('all_alive_s'))} / {f(r.get('first_step_s'))}", ""),
    ("coordinator saw every agent lost at once (events)", lambda r: f(r.get("logs", {}).get("mass_loss_events")), ""),
    ("agent 'no waypoint for 2 s: holding' events", lambda r: f(r.get("logs", {}).get("agent_holding")), ""),
    ("processes found (router, worldsim, coordinator, agents)", lambda r: ", ".join(str(r.get("process_counts", {}).get(k, 0)) for k in ROLES), ""),
    ("poses received per agent per s", lambda r: f(r.get("poses_per_agent_s")), ""),
]


def table(results: list[dict]) -> str:
    head = "| metric | " + " | ".join(f"{r['agents']} agents" for r in results) + " | goal |"
    sep = "|---|" + "---:|" * len(results) + "---|"
    lines = [head, sep]
    for name, fn, goal in ROWS:
        lines.append(f"| {name} | " + " | ".join(fn(r) for r in results) + f" | {goal} |")
    return "\n".join(lines)


def goals(results: list[dict]) -> list[str]:
    out = []
    for r in results:
        if r["agents"] != 100:
            continue
        missed_ok = r.get("steps_missed") == 0
        rss_ok = r.get("agent_rss_mb_max") is not None and r["agent_rss_mb_max"] < 60
        lat = r.get("tick_to_last_wp_ms_p99")
        lat_ok = lat is not None and lat <= 50
        late = r.get("late_steps") or 0
        verdict = "NOT met" if not missed_ok else ("met" if not late else "met to the letter only")
        detail = f"{r.get('steps_missed')} missed, {late} late"
        if missed_ok and late:
            detail += (f": every step ran, but {late} of {r['steps_expected']} came more than 1.5·Δt after "
                       f"the previous one, and the run fell up to {f(r.get('slip_ms_max', 0) / 1e3)} s behind schedule")
        out.append(f"- 100 agents, no missed step over {r['steps_expected']} steps: {verdict} ({detail})")
        out.append(f"- 100 agents, agent RSS under 60 MB: {'met' if rss_ok else 'NOT met'} "
                   f"(max {f(r.get('agent_rss_mb_max'))} MB)")
        out.append(f"- 100 agents, tick to last waypoint delivered p99 ≤ 50 ms: "
                   f"{'met' if lat_ok else 'NOT met'} ({f(lat)} ms)")
    return out


def markers(label: str) -> tuple[str, str]:
    return (BEGIN, END) if not label else (f"<!-- bench:begin {label} -->", f"<!-- bench:end {label} -->")


def generated(results: list[dict], argv: list[str], started: str, load0, load1, label: str = "") -> str:
    cmd = "python benchmarks/bench_runtime.py " + " ".join(argv)
    begin, end = markers(label)
    nice = sorted({r.get("nice_agents", 0) for r in results})
    exp = ([f"**Experiment**: every agent thread reniced to {', '.join(map(str, nice))} by the benchmark "
            "(not what `swarm up` does).", ""]
           if nice != [0] else [])
    solvers = sorted({r.get("solver", "(scenario default)") for r in results})
    exp += ([f"**Scenario solver**: `[solver] name = \"{', '.join(solvers)}\"` written into the scenario.", ""]
            if solvers != ["(scenario default)"] else [])
    lines = [begin, "", *exp, f"Generated by `{cmd.strip()}` on {started} "
             f"({platform.node() or 'host'}, {os.cpu_count()} CPUs, Python {platform.python_version()}).", "",
             "Each size ran (from a temporary directory holding the scenario file):", ""]
    for r in results:
        lines.append(f"    {r.get('command', '')}")
    lines += ["", f"Machine load (os.getloadavg, 1/5/15 min): before the benchmark "
              f"{'/'.join(f'{x:.2f}' for x in load0)}, after {'/'.join(f'{x:.2f}' for x in load1)}; "
              "per size:", ""]
    for r in results:
        lines.append(f"- {r['agents']} agents: before {'/'.join(f'{x:.2f}' for x in r.get('load_before', []))}, "
                     f"after {'/'.join(f'{x:.2f}' for x in r.get('load_after', []))}, during the run 1-min mean "
                     f"{f(r.get('load1_mean'), 2)}, max {f(r.get('load1_max'), 2)}")
    lines += ["", table(results), "", "Goals:", "", *(goals(results) or ["- (no 100-agent run in this invocation)"]), ""]
    notes = []
    for r in results:
        lg = r.get("logs", {})
        notes.append(f"- {r['agents']} agents: run `{r.get('run')}`, {r.get('outcome')}, wall {f(r.get('wall_s'))} s, "
                     f"statuses {r.get('statuses')}, lost agents {r.get('lost_agents')}, "
                     f"leftover processes after the launcher {r.get('leftover_processes')}, "
                     f"process-log counts {lg}")
        if r.get("launcher_tail"):
            notes.append(f"  launcher output tail: `{r['launcher_tail'].strip()[-300:]}`")
    lines += ["Run details:", "", *notes, "", end]
    return "\n".join(lines)


DOC_HEAD = """# The distributed runtime in realtime: 10, 50, 100 agent processes

What `swarm up --mode realtime` does on this 2-core machine at Δt = 0.1 s, measured from
outside the run by `benchmarks/bench_runtime.py` (a benchmark, not a test). The table between
the markers is regenerated by each run of the benchmark; the discussion after it is written
by hand against those numbers.

"""


def write_doc(path: Path, body: str, label: str = "") -> None:
    begin, end = markers(label)
    if path.exists():
        text = path.read_text()
        if begin in text and end in text:
            pre, rest = text.split(begin, 1)
            post = rest.split(end, 1)[1]
            path.write_text(pre + body + post)
        else:
            path.write_text(text.rstrip("\n") + "\n\n" + body + "\n")
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(DOC_HEAD + body + "\n")


# --------------------------------------------------------------------------- --costs
def measure_costs(seconds: float = 20.0, rates: tuple[float, ...] = (10.0, 5.0, 2.0)) -> dict:
    """What one agent process costs, and what the coordinator's per-step fan-out costs, in
    isolation: a router, one agent per rate (``swarm agent --mode realtime --rate R``), fed
    like a run feeds it (a waypoint and a clock every Δt from this process), CPU from
    /proc over ``seconds``; then 100 Waypoint messages built, encoded and put the way
    coordinator/node.py does, timed per step."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    run = f"benchcost-{uuid.uuid4().hex[:6]}"
    base = [sys.executable, "-m", "swarm.run.cli"]
    procs: list[subprocess.Popen] = []
    out: dict = {"seconds": seconds}
    try:
        router = subprocess.Popen([*base, "router", "--listen", ep], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        procs.append(router)
        session = transport.connect(transport.TransportOptions(connect=(ep,), open_timeout_s=30.0))
        idle = subprocess.Popen([sys.executable, "-c", (
            "import sys, time; sys.path.insert(0, %r)\n"
            "from swarm import transport\n"
            "s = transport.connect(transport.TransportOptions(connect=(%r,)))\n"
            "time.sleep(%f)\n") % (str(ROOT), ep, seconds + 30)], stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        procs.append(idle)
        agents = []
        for i, rate in enumerate(rates):
            agents.append(subprocess.Popen(
                [*base, "agent", "--id", str(i), "--run", run, "--mode", "realtime", "--connect", ep,
                 "--rate", str(rate), "--waypoint-timeout", "1000", "--log-level", "ERROR"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        procs.extend(agents)
        pubs = [session.declare_publisher(P.waypoint_key(run, i)) for i in range(len(rates))]
        clock = session.declare_publisher(P.clock_key(run))
        stop = threading.Event()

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
        time.sleep(8.0)  # imports and the id claim are not what we measure
        watched = [("router", router), ("idle zenoh session (Python, connected, no traffic)", idle),
                   *((f"agent --rate {r:g} (10 Hz waypoint + clock on the bus)", a) for r, a in zip(rates, agents))]
        t0 = {name: read_stat(p.pid) for name, p in watched}
        w0 = time.monotonic()
        time.sleep(seconds)
        w = time.monotonic() - w0
        cpu = {}
        for name, p in watched:
            a, b = t0[name], read_stat(p.pid)
            if a and b:
                cpu[name] = round(100.0 * (b[1] - a[1]) / CLK_TCK / w, 2)
        out["cpu_pct"] = cpu
        out["threads_per_agent"] = len(os.listdir(f"/proc/{agents[0].pid}/task")) if agents else None
        stop.set()
        th.join(2.0)
        # the coordinator's fan-out: 100 waypoints (validated construction, msgpack, put) per step
        fan = [session.declare_publisher(P.waypoint_key(run, 1000 + i)) for i in range(100)]
        laps = []
        for k in range(200):
            t = time.time_ns()
            c0 = time.perf_counter()
            rows = np.column_stack([0.1 * np.arange(100), np.full(100, 0.2)])
            for pub, data in zip(fan, P.encode_waypoints(k, t, list(range(1000, 1100)), rows)):
                pub.put(data)
            laps.append((time.perf_counter() - c0) * 1e3)
            time.sleep(0.005)
        out["fanout_100_ms_p50"], out["fanout_100_ms_p99"] = pct(laps, 50), pct(laps, 99)
        transport._close(session)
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


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    ap.add_argument("--seconds", type=float, default=60.0, help="realtime seconds per size (steps = seconds/Δt)")
    ap.add_argument("--timeout", type=float, help="hard stop per size, s (default 150 + 2·seconds)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--doc", default=str(ROOT / "docs" / "runtime.md"), help="markdown file to (re)write")
    ap.add_argument("--no-doc", action="store_true", help="do not write the doc")
    ap.add_argument("--nice-agents", type=int, default=0, metavar="NI",
                    help="experiment, off by default: renice every agent thread to NI (a scheduling "
                         "priority below the coordinator's); changes the system under test")
    ap.add_argument("--agent-nice", type=int, metavar="N",
                    help="pass --agent-nice N to swarm up (default: the launcher's default)")
    ap.add_argument("--solver", help="write [solver] name = SOLVER into the scenario (default: none, "
                                     "so the scenario default applies)")
    ap.add_argument("--label", default="", help="regenerate the doc section of this label (default: the main one)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory (scenarios, process logs)")
    ap.add_argument("--costs", action="store_true",
                    help="instead: one agent's CPU at --rate 10/5/2 (2 = the default at Δt = 0.1 s) with a run's traffic, and the "
                         "coordinator's 100-waypoint fan-out, in isolation (about 40 s)")
    ns = ap.parse_args(argv)
    if ns.costs:
        started = time.strftime("%Y-%m-%d %H:%M %Z")
        say("measuring one agent's CPU and the 100-waypoint fan-out in isolation")
        c = measure_costs()
        print(json.dumps(c) if ns.json else costs_markdown(c, started))
        if not ns.no_doc:
            write_doc(Path(ns.doc), costs_markdown(c, started), "costs")
            say(f"wrote {ns.doc}")
        return 0
    timeout = ns.timeout or 150.0 + 2.0 * ns.seconds
    started = time.strftime("%Y-%m-%d %H:%M %Z")
    load0 = os.getloadavg()
    workdir = Path(tempfile.mkdtemp(prefix="bench_runtime-"))
    results = []
    try:
        for n in ns.sizes:
            results.append(run_size(n, ns.seconds, timeout, workdir, ns.nice_agents, ns.solver,
                                    ns.agent_nice))
            time.sleep(2.0)  # let the previous run's processes leave before the next
    finally:
        if ns.keep:
            say(f"kept {workdir}")
        else:
            shutil.rmtree(workdir, ignore_errors=True)
    load1 = os.getloadavg()
    if ns.json:
        print(json.dumps({"started": started, "load_before": load0, "load_after": load1, "results": results},
                         default=str))
    else:
        print(table(results))
        print()
        print("\n".join(goals(results)))
    if not ns.no_doc:
        write_doc(Path(ns.doc), generated(results, argv, started, load0, load1, ns.label), ns.label)
        say(f"wrote {ns.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
