"""Test hosts on one machine (issue #17): network namespaces on a bridge, made and removed by
scripts/hosts.sh, a zenoh router per host meshed with the others, and the run's roles started
on a host with ``ip netns exec``.

``Hosts.made(n, workdir)`` yields the hosts (``with``), removing the namespaces and every
process started on them afterwards; ``unavailable()`` says why they cannot be made here (not
root, no ``ip``, namespaces refused), for a ``pytest.skip``. Host i is namespace
``st<pid>h<i>`` with address 10.213.0.i; the bridge is in ``st<pid>br``, so nothing is added
to the root namespace and traffic stays inside the namespaces. The test process itself is in
the root namespace and cannot reach the hosts: it follows a run through ``watch``, a zenoh
client on a host that prints what it sees as JSON lines, and through the run's log.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Iterator, Sequence

from conftest import REPO, python_env

HOSTS_SH = REPO / "scripts" / "hosts.sh"
ROUTER_PORT = 7447  # every host has its own network stack: the same port on each


def unavailable() -> str | None:
    """Why test hosts cannot be made here (None if they can)."""
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs the tests as root)"
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2)"
    probe = f"st{os.getpid()}probe"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot make a network namespace: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _die_with_parent() -> None:
    import ctypes

    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


class Hosts:
    """n test hosts; ``spawn`` starts a process on one, ``link`` cuts or restores its link."""

    def __init__(self, n: int, workdir: Path, prefix: str) -> None:
        self.n, self.workdir, self.prefix = n, Path(workdir), prefix
        self.procs: dict[str, subprocess.Popen] = {}

    @classmethod
    @contextlib.contextmanager
    def made(cls, n: int, workdir: Path) -> Iterator[Hosts]:
        hosts = cls(n, workdir, f"st{os.getpid()}")
        hosts.sh("down")  # a leftover of an earlier test of this process
        hosts.sh("up", str(n))
        try:
            yield hosts
        finally:
            hosts.stop_all()
            hosts.sh("down")

    def sh(self, *args: str) -> str:
        res = subprocess.run(["bash", str(HOSTS_SH), *args], capture_output=True, text=True,
                             env={**os.environ, "HOSTS_PREFIX": self.prefix}, timeout=60)
        if res.returncode != 0:
            raise RuntimeError(f"scripts/hosts.sh {' '.join(args)}: {res.stderr.strip()}")
        return res.stdout

    def ns(self, i: int) -> str:
        return f"{self.prefix}h{i}"

    @staticmethod
    def addr(i: int) -> str:
        return f"10.213.0.{i}"

    def endpoint(self, i: int, port: int = ROUTER_PORT) -> str:
        return f"tcp/{self.addr(i)}:{port}"

    def link(self, i: int, up: bool) -> None:
        """Host i's cable in or out (its veth at the bridge up or down)."""
        self.sh("link", str(i), "up" if up else "down")

    def spawn(self, i: int, name: str, args: Sequence[str], *, stdout=None) -> subprocess.Popen:
        """``python ARGS...`` on host i (cwd: the repo), output to WORKDIR/NAME.log unless
        ``stdout`` is given (then stderr goes to the log)."""
        log = open(self.workdir / f"{name}.log", "wb")  # noqa: SIM115 - the child's
        cmd = ["ip", "netns", "exec", self.ns(i), sys.executable, *args]
        proc = subprocess.Popen(cmd, cwd=REPO, env=python_env(), stdin=subprocess.DEVNULL,
                                stdout=log if stdout is None else stdout, stderr=log,
                                preexec_fn=_die_with_parent)
        log.close()
        self.procs[name] = proc
        return proc

    def role(self, i: int, name: str, args: Sequence[str]) -> subprocess.Popen:
        """A ``swarm`` role on host i: ``python -m swarm.run.cli ARGS...``."""
        return self.spawn(i, name, ["-m", "swarm.run.cli", *args])

    def output(self, name: str) -> str:
        return (self.workdir / f"{name}.log").read_text(errors="replace")

    def wait_port(self, i: int, port: int = ROUTER_PORT, timeout_s: float = 20.0) -> bool:
        """True once something accepts TCP connections on host i's address:port."""
        probe = (f"for _ in $(seq {int(timeout_s / 0.05)}); do "
                 f"(exec 3<>/dev/tcp/{self.addr(i)}/{port}) 2>/dev/null && exit 0; sleep 0.05; "
                 "done; exit 1")
        res = subprocess.run(["ip", "netns", "exec", self.ns(i), "bash", "-c", probe],
                             capture_output=True, timeout=timeout_s + 10)
        return res.returncode == 0

    def mesh(self, port: int = ROUTER_PORT) -> None:
        """A router on every host, each connecting to all the others (`swarm router --listen
        OWN --connect OTHER ...`), each listening once this returns."""
        for i in range(1, self.n + 1):
            others = [self.endpoint(j, port) for j in range(1, self.n + 1) if j != i]
            self.role(i, f"router-{i}", ["router", "--listen", self.endpoint(i, port),
                                         "--connect", ",".join(others)])
        for i in range(1, self.n + 1):
            if not self.wait_port(i, port):
                raise RuntimeError(f"router on host {i} did not start: {self.output(f'router-{i}')}")

    def endpoints_for(self, i: int, port: int = ROUTER_PORT) -> str:
        """The --connect value of a client on host i: its own router first, the others as
        failover (a zenoh client takes the first that answers, the next on a loss)."""
        order = [i, *(j for j in range(1, self.n + 1) if j != i)]
        return ",".join(self.endpoint(j, port) for j in order)

    def routers_of(self, i: int, port: int = ROUTER_PORT) -> dict[int, set[str]]:
        """pid -> the router addresses it has an established TCP link to, for every process on
        host i (from ``ss``, in the host's namespace)."""
        res = subprocess.run(["ip", "netns", "exec", self.ns(i), "ss", "-Htnp", "state",
                              "established", "dport", f"= :{port}"],
                             capture_output=True, text=True, timeout=10)
        links: dict[int, set[str]] = {}
        for line in res.stdout.splitlines():
            fields = line.split()
            peer = fields[3].rsplit(":", 1)[0] if len(fields) > 3 else ""
            for pid in re.findall(r"pid=(\d+)", line):
                links.setdefault(int(pid), set()).add(peer)
        return links

    def wait_moved(self, i: int, pids: dict[str, int], away_from: str,
                   timeout_s: float = 5.0) -> dict[str, float | None]:
        """name -> seconds until process ``pid`` on host i had a link to a router other than
        ``away_from`` (None: not within the timeout), polling ``ss`` from now."""
        start = time.monotonic()
        moved: dict[str, float | None] = {name: None for name in pids}
        while time.monotonic() - start < timeout_s and None in moved.values():
            links = self.routers_of(i)
            now = time.monotonic() - start
            for name, pid in pids.items():
                if moved[name] is None and links.get(pid, set()) - {away_from}:
                    moved[name] = now
            time.sleep(0.01)
        return moved

    def stop_all(self, timeout_s: float = 5.0) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + timeout_s
        for proc in self.procs.values():
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


# --------------------------------------------------------------------------- watching a run
WATCH = r"""
import json, sys, time
from swarm import protocol as P, transport
run = sys.argv[2]
opts = transport.TransportOptions(connect=tuple(sys.argv[1].split(",")))
def out(**kw):
    print(json.dumps({"t": time.time(), **kw}), flush=True)
def on_report(_key, data):
    r = P.decode(data, P.StepReport)
    out(kind="report", step=r.step, agents=list(r.agents), lost=list(r.lost), status=r.status,
        guarantees=dict(r.guarantees))
def on_token(key, alive):
    out(kind="token", key=key.split("/alive/", 1)[-1], alive=alive)
def on_pose(_key, data):
    p = P.decode(data, P.AgentPose)
    out(kind="pose", agent=p.agent_id, step=p.step, position=list(p.position))
with transport.open_bus(opts) as bus:
    subs = [bus.watch_tokens(P.run_prefix(run) + "/alive/**", on_token)]
    if "poses" in sys.argv[3:]:  # the agents' poses only
        subs.append(bus.subscribe(P.all_poses_key(run), on_pose))
    else:
        subs.append(bus.subscribe(P.report_key(run), on_report))
    out(kind="ready")
    while True:
        time.sleep(1)
"""


class Watch:
    """``WATCH`` on a host: every step report and every liveliness change of the run, with
    the wall-clock time it was seen, collected by a thread."""

    def __init__(self, hosts: Hosts, i: int, run: str, name: str = "watch", *,
                 poses: bool = False) -> None:
        self.events: list[dict] = []
        self.cond = threading.Condition()
        self.proc = hosts.spawn(i, name, ["-c", WATCH, hosts.endpoints_for(i), run,
                                          *(["poses"] if poses else [])],
                                stdout=subprocess.PIPE)
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()
        assert self.wait(lambda e: e["kind"] == "ready", 30), hosts.output(name)

    def _read(self) -> None:
        for line in self.proc.stdout:
            with contextlib.suppress(ValueError):
                event = json.loads(line)
                with self.cond:
                    self.events.append(event)
                    self.cond.notify_all()

    def wait(self, predicate, timeout_s: float) -> dict | None:
        """The first event (from the start) that satisfies ``predicate``, waiting for it."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while True:
                hit = next((e for e in self.events if predicate(e)), None)
                left = deadline - time.monotonic()
                if hit is not None or left <= 0:
                    return hit
                self.cond.wait(min(left, 0.2))

    def reports(self) -> list[dict]:
        with self.cond:
            return [e for e in self.events if e["kind"] == "report"]

    def tokens(self) -> list[dict]:
        with self.cond:
            return [e for e in self.events if e["kind"] == "token"]

    def poses(self, agent: int) -> list[dict]:
        with self.cond:
            return [e for e in self.events if e["kind"] == "pose" and e["agent"] == agent]


# --------------------------------------------------------------------------- what a log shows
def step_table(log_path) -> list[dict]:
    """One row per step report in a run's log, in step order: ``step``, ``t`` (the report's
    own time, s: in realtime the coordinator's wall clock when it planned the step), ``logged``
    (the log time: when the recorder received it), ``agents`` planned, ``lost``, ``held`` (every guarantee
    the report states held), ``waypoints`` (agents with a waypoint of that step in the log),
    ``reports`` (how many reports of that step the log holds)."""
    from swarm import protocol as P
    from worldsim.logtools import iter_messages

    rows: dict[int, dict] = {}
    waypoints: dict[int, set[int]] = {}
    for m in iter_messages(log_path):
        if m.message_encoding != "msgpack" or not m.topic.startswith("swarm/"):
            continue
        if m.topic.endswith("/coordinator/report"):
            r = P.decode(m.data, P.StepReport)
            row = rows.setdefault(r.step, {"step": r.step, "t": r.t_ns / 1e9, "reports": 0,
                                           "logged": m.log_time / 1e9,
                                           "agents": list(r.agents), "lost": list(r.lost),
                                           "held": all(ok for _, ok in r.guarantees)})
            row["reports"] += 1
        elif m.topic.endswith("/waypoint"):
            wp = P.decode(m.data, P.Waypoint)
            waypoints.setdefault(wp.step, set()).add(wp.agent_id)
    for k, row in rows.items():
        row["waypoints"] = sorted(waypoints.get(k, ()))
    return [rows[k] for k in sorted(rows)]


def fault_summary(table: list[dict], team: Sequence[int], cut: Sequence[int],
                  start: float, end: float) -> dict:
    """What a fault from ``start`` to ``end`` (wall clock, s) cost, from ``step_table``:
    ``missing_steps`` (no report in the log), ``duplicate_steps``, ``steps_short_of_waypoints``
    (a planned agent without its waypoint in the log), ``lost_after_s`` (from the start to the
    first report listing every agent of ``cut`` as lost), ``planned_again_after_s`` (from the
    end to the first report planning the whole ``team``), ``held_again_after_s`` (from the end
    to the first report planning the whole team with every guarantee held: the guarantees hold
    again), ``steps_during`` (reports between start and end, planning for the rest) and
    ``delivery_lag_max_s`` (the longest a report took from the coordinator to the recorder)."""
    steps = [r["step"] for r in table]
    everyone = sorted(team)
    lost = next((r for r in table if r["t"] >= start and set(cut) <= set(r["lost"])), None)
    again = next((r for r in table if r["t"] >= end and r["agents"] == everyone), None)
    held = next((r for r in table if r["t"] >= end and r["agents"] == everyone and r["held"]), None)
    return {
        "missing_steps": sorted(set(range(max(steps, default=-1) + 1)) - set(steps)),
        "duplicate_steps": [r["step"] for r in table if r["reports"] != 1],
        "steps_short_of_waypoints": [r["step"] for r in table if set(r["agents"]) - set(r["waypoints"])],
        "lost_after_s": None if lost is None else round(lost["t"] - start, 3),
        "planned_again_after_s": None if again is None else round(again["t"] - end, 3),
        "held_again_after_s": None if held is None else round(held["t"] - end, 3),
        "steps_during": [r["step"] for r in table if start <= r["t"] < end],
        "delivery_lag_max_s": round(max((r["logged"] - r["t"] for r in table), default=0.0), 3),
    }
