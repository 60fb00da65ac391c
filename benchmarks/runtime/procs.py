"""The run's processes, watched from outside every second with psutil, and their summary.

Found by the run name in their command line, plus the router (the launcher's child with
``router`` in its command line). Per process: CPU seconds (user + system) and memory (VmRSS
and its anonymous part, rss - shared, which is /proc's RssAnon); for the machine: busy and
total CPU time and the load average. The TCP backlog toward the coordinator, the world-sim
and this benchmark is the router's send queue to each plus its receive queue; psutil names
each process's connections to the router, and the queue lengths, which psutil does not
give, come from /proc/net/tcp.
"""

from __future__ import annotations

import os
import statistics
import threading
import time
from dataclasses import dataclass, field

import psutil

from benchmarks.runtime.common import ROLES, pct, say

Series = list[tuple[float, float]]  # (monotonic s, value)


@dataclass
class ProcTrack:
    proc: psutil.Process
    role: str
    argv: list[str]
    first_mono: float
    cpu_s: Series = field(default_factory=list)  # (mono, user + system CPU s)
    rss_kb: list[tuple[float, int, int]] = field(default_factory=list)  # (mono, rss, anon)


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


def tcp_queues() -> dict[tuple[int, int], tuple[int, int]]:
    """/proc/net/tcp: (local port, remote port) -> (tx_queue, rx_queue) bytes."""
    out = {}
    try:
        with open("/proc/net/tcp") as fh:
            next(fh)
            for line in fh:
                p = line.split()
                tx, rx = (int(x, 16) for x in p[4].split(":"))
                out[(int(p[1].split(":")[1], 16), int(p[2].split(":")[1], 16))] = (tx, rx)
    except (OSError, ValueError, IndexError, StopIteration):
        pass
    return out


def backlog_bytes(proc: psutil.Process, router_port: int, queues: dict) -> int:
    """Bytes queued toward ``proc`` from the router: its receive queues plus the router's send
    queues on the same connections."""
    try:
        conns = proc.net_connections(kind="tcp")
    except psutil.Error:
        return 0
    total = 0
    for c in conns:
        if c.raddr and c.raddr.port == router_port:
            local = c.laddr.port
            total += queues.get((local, router_port), (0, 0))[1] + queues.get((router_port, local), (0, 0))[0]
    return total


def machine_cpu() -> tuple[float, float]:
    """(busy, total) CPU seconds over all CPUs (idle and iowait are not busy)."""
    t = psutil.cpu_times()
    total = sum(getattr(t, k, 0.0) for k in ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal"))
    return total - t.idle - getattr(t, "iowait", 0.0), total


def cpu_seconds(proc: psutil.Process) -> float:
    t = proc.cpu_times()
    return t.user + t.system


class Sampler(threading.Thread):
    """Every `period` s: the run's processes (by run name, plus the launcher's router child)."""

    def __init__(self, run: str, launcher_pid: int, period: float = 1.0, nice_agents: int = 0) -> None:
        super().__init__(daemon=True)
        self.run_name, self.launcher_pid, self.period = run, launcher_pid, period
        self.nice_agents, self.niced = nice_agents, set()
        self.procs: dict[int, ProcTrack] = {}
        self.ignored: set[tuple[int, float]] = set()  # (pid, create time): pids get reused
        self.machine: list[tuple[float, float, float]] = []  # (mono, busy, total)
        self.loads: list[tuple[float, tuple[float, float, float]]] = []
        self.me = psutil.Process()
        self.self_cpu: Series = []
        self.stop_ev = threading.Event()
        self.router_port: int | None = None
        self.backlog: dict[str, Series] = {}  # role -> [(mono, bytes)]

    def discover(self, now: float) -> None:
        for p in psutil.process_iter(["ppid", "cmdline", "create_time"]):
            pid, info = p.pid, p.info
            if pid in self.procs or (pid, info["create_time"]) in self.ignored:
                continue
            argv = info["cmdline"]
            if not argv:  # gone, a zombie or a kernel thread
                continue
            child = info["ppid"] == self.launcher_pid
            role = role_of(pid, argv, self.launcher_pid)
            if child and role == "other":
                continue  # forked by the launcher, not yet exec'd (its argv): look again next time
            mine = any(self.run_name in a for a in argv)
            if pid == self.me.pid or not (mine or (child and "router" in argv)):
                if not child:
                    self.ignored.add((pid, info["create_time"]))
                continue
            self.procs[pid] = ProcTrack(p, role, argv, now)

    def sample_once(self) -> None:
        now = time.monotonic()
        self.discover(now)
        for t in self.procs.values():
            try:
                if not t.proc.is_running():  # gone, or its pid reused
                    continue
                with t.proc.oneshot():
                    cpu, mem = cpu_seconds(t.proc), t.proc.memory_info()
            except psutil.Error:
                continue
            t.cpu_s.append((now, cpu))
            t.rss_kb.append((now, mem.rss // 1024, (mem.rss - mem.shared) // 1024))
        if self.nice_agents:
            self.renice_agents()
        if self.router_port:
            self.sample_backlog(now)
        self.machine.append((now, *machine_cpu()))
        self.loads.append((now, os.getloadavg()))
        self.self_cpu.append((now, cpu_seconds(self.me)))

    def sample_backlog(self, now: float) -> None:
        """Bytes in flight toward the coordinator, the world-sim and this benchmark (TCP queues)."""
        queues = tcp_queues()
        watch = [(t.role, t.proc) for t in self.procs.values() if t.role in ("coordinator", "worldsim")]
        for role, proc in [*watch, ("benchmark", self.me)]:
            self.backlog.setdefault(role, []).append((now, backlog_bytes(proc, self.router_port, queues)))

    def renice_agents(self) -> None:
        """Experiment (--nice-agents): every thread of every agent process to that niceness."""
        for t in self.procs.values():
            if t.role != "agent":
                continue
            try:
                tids = [th.id for th in t.proc.threads()]
            except psutil.Error:
                continue
            for tid in set(tids) - self.niced:
                try:
                    os.setpriority(os.PRIO_PROCESS, tid, self.nice_agents)
                    self.niced.add(tid)
                except OSError:
                    pass

    def run(self) -> None:
        while not self.stop_ev.is_set():
            try:
                self.sample_once()
            except Exception as exc:  # noqa: BLE001 - keep sampling whatever the processes do
                say(f"sampler: {exc!r}")
            self.stop_ev.wait(self.period)

    def alive_children(self) -> list[int]:
        out = []
        for pid, t in self.procs.items():
            try:
                if t.proc.is_running() and t.proc.status() not in (psutil.STATUS_ZOMBIE, psutil.STATUS_DEAD):
                    out.append(pid)
            except psutil.Error:
                pass
        return out


def cpu_between(samples: Series, t0: float, t1: float) -> tuple[float, float] | None:
    """CPU seconds and the wall seconds they cover, for the samples inside [t0, t1]."""
    inside = [s for s in samples if t0 <= s[0] <= t1]
    if len(inside) < 2:
        return None
    return inside[-1][1] - inside[0][1], inside[-1][0] - inside[0][0]


def summarise(res: dict, smp: Sampler, n: int, t_launch: float, t0: float, t1: float) -> None:
    """The processes' part of the result, over the window [t0, t1] (monotonic s)."""
    cpu: dict[str, float] = {}
    rss: dict[str, list[tuple[int, int]]] = {}
    counts: dict[str, int] = {}
    for tr in smp.procs.values():
        counts[tr.role] = counts.get(tr.role, 0) + 1
        c = cpu_between(tr.cpu_s, t0, t1)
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
    _cpu(res, cpu, counts)
    _memory(res, rss)
    for role, series in smp.backlog.items():
        vals = [b for m, b in series if t0 <= m <= t1]
        if vals:
            res[f"backlog_kb_{role}_p50"] = pct(vals, 50) / 1024
            res[f"backlog_kb_{role}_max"] = max(vals) / 1024
    _machine(res, smp, sum(cpu.values()), t0, t1)


def _cpu(res: dict, cpu: dict[str, float], counts: dict[str, int]) -> None:
    res["cpu_pct"] = {r: round(v, 1) for r, v in cpu.items()}
    if cpu.get("coordinator") is not None and res.get("steps_reported"):
        res["coordinator_cpu_ms_per_step"] = cpu["coordinator"] / 100.0 * res["window_s"] * 1e3 / res["steps_reported"]
    na = counts.get("agent", 0)
    res["cpu_pct_per_agent"] = cpu.get("agent", 0.0) / na if na else None


def _memory(res: dict, rss: dict[str, list[tuple[int, int]]]) -> None:
    agent_rss = [r / 1024 for r, _ in rss.get("agent", [])]
    agent_anon = [a / 1024 for _, a in rss.get("agent", [])]
    res["agent_rss_mb_median"] = statistics.median(agent_rss) if agent_rss else None
    res["agent_rss_mb_max"] = max(agent_rss) if agent_rss else None
    res["agent_anon_mb_median"] = statistics.median(agent_anon) if agent_anon else None
    for role in ("router", "worldsim", "coordinator", "launcher"):
        if rss.get(role):
            res[f"{role}_rss_mb"] = max(r for r, _ in rss[role]) / 1024


def _machine(res: dict, smp: Sampler, run_cpu: float, t0: float, t1: float) -> None:
    inside = [m for m in smp.machine if t0 <= m[0] <= t1]
    if len(inside) >= 2:
        busy = inside[-1][1] - inside[0][1]
        total = inside[-1][2] - inside[0][2]
        ncpu = os.cpu_count() or 1
        res["machine_busy_pct"] = 100.0 * ncpu * busy / total if total else None  # of ncpu*100
        bench = cpu_between(smp.self_cpu, t0, t1)
        res["bench_cpu_pct"] = 100.0 * bench[0] / bench[1] if bench and bench[1] else None
        if res["machine_busy_pct"] is not None:
            res["other_cpu_pct"] = res["machine_busy_pct"] - run_cpu - (res["bench_cpu_pct"] or 0.0)
    loads = [ld for m, ld in smp.loads if t0 <= m <= t1]
    if loads:
        res["load1_max"] = max(ld[0] for ld in loads)
        res["load1_mean"] = statistics.fmean(ld[0] for ld in loads)
