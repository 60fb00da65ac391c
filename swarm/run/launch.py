"""`swarm up`: a whole run as processes — the embedded router, the world-sim, the
coordinator and one process per agent — supervised until the run completes.

Every child is spawned as a fresh interpreter (`python -m swarm.run.cli ROLE ...`), in its
own process group led by this launcher's children, and is told to die with the launcher
(PR_SET_PDEATHSIG on Linux), so no process of a run outlives it: on completion, on SIGINT /
SIGTERM, or when a child dies, every other child gets SIGTERM, then SIGKILL after a grace.
The launcher follows the run through its own zenoh session (step reports and targets) and
prints the same summary object as `swarm sim --json`.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from typing import Sequence

import numpy as np

from swarm import protocol as P
from swarm import transport
from swarm.bus import Bus, close_all
from swarm.errors import ScenarioError
from swarm.inbox import DropCounter
from swarm.run.progress import Progress
from swarm.run.summary import print_summary, summarize
from swarm.scenario import Scenario, load_scenario
from swarm.transport import free_port, wait_port  # noqa: F401 - free_port: launch's API too

log = logging.getLogger(__name__)
DEFAULT_SCENARIO = "fig8-ring"
GRACE_S = 3.0
COORDINATORS = ("coordinator", "standby")  # `swarm up --standby`: the children's names
# An agent process's own memory (MiB): RssAnon 13.2 and page tables 0.2 (fig8-ring, session
# 17; 12.5 with 400 agents, docs/runtime.md); with a sensor (it loads numpy) RssAnon 21.5 and
# page tables 0.3 (track-bearing). The interpreter's text and libraries are shared.
AGENT_PRIVATE_MIB = 13.5
AGENT_SENSOR_PRIVATE_MIB = 22.0
# The share of the memory available at launch that the agent processes may take.
FLEET_SHARE = 0.8


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _preexec(nice: int):
    """What runs in a child between fork and exec: die with the launcher, lower its priority."""
    def setup() -> None:
        if sys.platform == "linux":
            _die_with_parent()
        if nice:
            with contextlib.suppress(OSError):
                os.nice(nice)
    return setup


class Children:
    """The run's processes; stop() ends them all, SIGTERM then SIGKILL."""

    def __init__(self, log_dir: str | None) -> None:
        self.procs: dict[str, subprocess.Popen] = {}
        self.log_dir = log_dir
        if log_dir:
            os.makedirs(log_dir, exist_ok=True)

    def spawn(self, name: str, args: list[str], nice: int = 0) -> None:
        cmd = [sys.executable, "-m", "swarm.run.cli", *args]
        out = subprocess.DEVNULL
        if self.log_dir:
            out = open(os.path.join(self.log_dir, f"{name}.log"), "wb")  # noqa: SIM115 - owned by the child
        self.procs[name] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out,
                                            preexec_fn=_preexec(nice))

    def dead(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.procs.items() if p.poll() is not None]

    def wait(self, name: str, timeout: float) -> int | None:
        try:
            return self.procs[name].wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> None:
        live = [p for p in self.procs.values() if p.poll() is None]
        for p in live:
            p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + GRACE_S
        for p in live:
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


class Follower:
    """The launcher's view of the run: every step report and the latest targets."""

    def __init__(self, bus: Bus, run: str) -> None:
        self.reports: dict[int, P.StepReport] = {}
        self.targets: P.TargetStates | None = None
        self.truths: dict[int, P.TruthReport] = {}  # estimation runs: the world-sim's, by step
        self.drops = DropCounter()
        self.cond = threading.Condition()
        self.subs = [bus.subscribe(P.report_key(run), self._on_report),
                     bus.subscribe(P.targets_key(run), self._on_targets),
                     bus.subscribe(P.truth_key(run), self._on_truth)]

    def close(self) -> None:
        close_all(self.subs)

    def _on_report(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.StepReport)
        if msg is not None:
            with self.cond:
                self.reports.setdefault(msg.step, msg)
                self.cond.notify_all()

    def _on_truth(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.TruthReport)
        if msg is not None:
            with self.cond:
                self.truths.setdefault(msg.step, msg)

    def _on_targets(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.TargetStates)
        if msg is not None:
            with self.cond:
                if self.targets is None or msg.step >= self.targets.step:
                    self.targets = msg


def _role_args(sc_arg: str, run: str, mode: str, endpoint: str, ns: argparse.Namespace) -> list[str]:
    extra = [] if ns.steps is None else ["--steps", str(ns.steps)]
    extra += [] if ns.seed is None else ["--seed", str(ns.seed)]
    return [sc_arg, "--run", run, "--mode", mode, "--connect", endpoint, *extra]


def _port_free(port: int) -> bool:
    """Whether a TCP listener could bind 127.0.0.1:port now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def available_bytes(meminfo: str = "/proc/meminfo") -> int | None:
    """The memory available to new processes (the kernel's MemAvailable, in kB there), None
    where unknown."""
    try:
        with open(meminfo) as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_fleet(sc: Scenario, available: int | None) -> None:
    """Refuse (ScenarioError, one line) a team whose agent processes would not fit in the
    memory available (FLEET_SHARE of it, AGENT_PRIVATE_MIB each, AGENT_SENSOR_PRIVATE_MIB with a
    sensor): past it the kernel kills processes of the run, or of the machine. No check where
    the memory is not known."""
    if available is None:
        return
    mib = AGENT_PRIVATE_MIB if sc.measurement is None else AGENT_SENSOR_PRIVATE_MIB
    each = mib * 2**20
    if sc.n_agents * each <= FLEET_SHARE * available:
        return
    fit = int(FLEET_SHARE * available / each)
    raise ScenarioError(sc.source, "agents", (
        f"at most {fit:,} agents as processes on this machine (swarm up starts one process per agent, "
        f"~{mib:g} MiB of its own each: ~{sc.n_agents * each / 2**30:.0f} GiB, with "
        f"{available / 2**30:.0f} GiB available); `swarm sim` runs the same team in one process, or start "
        "the agents on several hosts (docs/deployment.md)"), sc.n_agents)


def start_run(sc: Scenario, sc_arg: str, ns: argparse.Namespace, children: Children,
              stop: threading.Event | None = None) -> tuple[str, str]:
    port = ns.port or free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    if ns.port and not _port_free(port):  # else wait_port below would find the other listener
        raise transport.TransportError(f"--port {port}: 127.0.0.1:{port} is in use (is another router running there?)")
    run = ns.run or f"up-{uuid.uuid4().hex[:8]}"
    children.spawn("router", ["router", "--listen", endpoint])
    if not wait_port(port, 10.0):
        raise transport.TransportError(f"the router did not start on {endpoint} (port in use?)")
    base = _role_args(sc_arg, run, ns.mode, endpoint, ns)
    live = ["--foxglove", ns.foxglove] if ns.foxglove else []
    children.spawn("worldsim", ["worldsim", *base, *(["--log", ns.log] if ns.log else []), *live])
    team = ns.team_timeout if ns.team_timeout is not None else team_timeout_s(sc.n_agents)
    if ns.standby:  # two coordinators, elected at once: one leads, the other stands by
        for name in COORDINATORS:
            children.spawn(name, ["coordinator", *base, "--team-timeout", f"{team:g}", "--name", name, "--standby"])
    else:
        children.spawn("coordinator", ["coordinator", *base, "--team-timeout", f"{team:g}"])
    for i in range(sc.n_agents):
        if stop is not None and stop.is_set():  # SIGTERM / Ctrl-C while the team starts: no more
            break
        agent = ["agent", *agent_args(sc, sc_arg, i, ns.seed), "--run", run, "--mode", ns.mode,
                 "--connect", endpoint]
        children.spawn(f"agent-{i}", agent, nice=ns.agent_nice)
    return endpoint, run


def agent_args(sc: Scenario, sc_arg: str, agent_id: int, seed: int | None = None) -> list[str]:
    """Agent ``agent_id``'s flags for its body: without a sensor its start, speed and Δt as
    numbers (``repr``: the same bits after float()), so that the agent process reads no
    scenario and loads no numpy (issue #17: hundreds of agents on one machine); with one
    (a [measurement] table) the scenario itself, which the sensor needs."""
    if sc.measurement is not None:
        return ["--id", str(agent_id), "--scenario", sc_arg, *([] if seed is None else ["--seed", str(seed)])]
    position = ",".join(repr(float(x)) for x in sc.agents.initial_positions[agent_id])
    return ["--id", str(agent_id), f"--position={position}", f"--speed={float(sc.agents.speeds[agent_id])!r}",
            f"--dt={float(sc.dt)!r}"]


def team_timeout_s(n_agents: int) -> float:
    """How long the coordinator waits for the whole team: 30 s, plus 0.5 s per agent (on 2
    cores a hundred interpreters take about a minute to start and join)."""
    return 30.0 + 0.5 * n_agents


def fatal_deaths(dead: list[tuple[str, int]], names: Sequence[str]) -> list[tuple[str, int]]:
    """The children whose death ends the run: not agents (the coordinator copes with lost
    agents), and a coordinator only once none of them is left (`--standby`: the other one
    takes over)."""
    gone = [(n, rc) for n, rc in dead if not n.startswith("agent-")]
    coordinators = [n for n in names if n in COORDINATORS]
    if coordinators and len([n for n, _ in gone if n in COORDINATORS]) < len(coordinators):
        gone = [(n, rc) for n, rc in gone if n not in COORDINATORS]
    return gone


def follow(follower: Follower, children: Children, steps: int, stop: threading.Event, label: str) -> str:
    """Wait for the run's end; returns 'completed', 'interrupted' or 'child died: ...'. A
    coordinator lost while another runs (`--standby`) is said once, and the run goes on."""
    bar = Progress(steps, label)
    said: set[str] = set()
    try:
        while True:
            with follower.cond:
                follower.cond.wait(0.1)
                done = len(follower.reports)
            bar.update(done)
            if done >= steps:
                return "completed"
            if stop.is_set():
                return "interrupted"
            dead = children.dead()
            gone = dict(dead)
            for name, rc in dead:
                others = [n for n in COORDINATORS if n in children.procs and n not in gone]
                if name in COORDINATORS and rc != 0 and name not in said and others:
                    said.add(name)
                    bar.note(f"swarm up: {name} ended (exit {rc}) after step {done - 1}; {others[0]} goes on")
            fatal = fatal_deaths(dead, list(children.procs))
            if fatal:
                return "child died: " + ", ".join(f"{n} (exit {rc})" for n, rc in fatal)
    finally:
        bar.close()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm up", description="Start a whole run as processes.")
    parser.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                        help=f"a scenario file or a shipped name (default {DEFAULT_SCENARIO})")
    parser.add_argument("--mode", choices=P.RUN_MODES, default="lockstep")
    parser.add_argument("--steps", type=int, help="override the scenario's steps")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--json", action="store_true", help="print the run summary as one JSON object")
    parser.add_argument("--log", metavar="FILE", help="record the run to this MCAP file (by the world-sim)")
    parser.add_argument("--foxglove", metavar="[HOST:]PORT",
                        help="serve the run live to Foxglove over its WebSocket protocol (the world-sim, "
                             "the log's channels) on 127.0.0.1:PORT, or HOST:PORT; the address is printed")
    parser.add_argument("--run", help="run name (default: a fresh one)")
    parser.add_argument("--port", type=int, help="router port on 127.0.0.1 (default: a free one)")
    parser.add_argument("--agent-nice", type=int, default=19, choices=range(0, 20), metavar="N",
                        help="start the agent processes at this niceness (0-19, default 19): on one "
                             "machine, 100 waking agents then leave the router and the coordinator "
                             "their deadline (docs/runtime.md)")
    parser.add_argument("--process-logs", metavar="DIR", help="write each process's output to DIR/NAME.log")
    parser.add_argument("--standby", action="store_true",
                        help="start two coordinators (coordinator and standby, elected at once): one "
                             "leads, the other takes over when it is lost, and the run goes on "
                             "(docs/deployment.md, A standby coordinator)")
    parser.add_argument("--team-timeout", type=float, metavar="S",
                        help="the coordinator waits this long for every agent before planning for "
                             "those that joined (default 30 s + 0.5 s per agent)")
    return parser


def check_log_path(path: str) -> None:
    """--log must name a file in a writable directory: checked before any process starts (the
    world-sim would fail on it only after the router and the agents are up)."""
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise FileNotFoundError(f"--log {path}: expected a file in an existing directory, no directory {parent}")
    if not os.access(parent, os.W_OK):
        raise PermissionError(f"--log {path}: expected a file in a writable directory, {parent} is not")


def main(argv: Sequence[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    sc = load_scenario(ns.scenario).with_overrides(steps=ns.steps, seed=ns.seed)
    check_fleet(sc, available_bytes())
    from coordinator.from_scenario import planner_config  # the size guard, before any process starts

    planner_config(sc)
    if ns.log:
        check_log_path(ns.log)
    if ns.foxglove:
        from worldsim.live import parse_address

        host, port = parse_address(ns.foxglove)
        if port == 0:  # the world-sim binds it: choose it here, so the address printed is true
            port = free_port(host if host not in ("0.0.0.0", "::") else "127.0.0.1")
        ns.foxglove = f"{host}:{port}"
        print(f"Foxglove live view: ws://{host}:{port} (Foxglove: Open connection, Foxglove "
              "WebSocket)", file=sys.stderr, flush=True)
    stop = threading.Event()
    transport.install_stop_signals(stop)
    children = Children(ns.process_logs)
    try:
        endpoint, run = start_run(sc, ns.scenario, ns, children, stop)
        opts = transport.TransportOptions(connect=(endpoint,))
        with transport.open_bus(opts, stop) as bus:
            follower = Follower(bus, run)
            outcome = follow(follower, children, sc.steps, stop, f"{sc.name} ({ns.mode})")
            if outcome == "completed":
                children.wait("worldsim", 10.0)  # lets the recorder close its file
            summary = _summary(sc, follower, ns.mode)
            follower.close()
    finally:
        children.stop()
    recorded = bool(ns.log) and os.path.exists(ns.log)
    if ns.log and not recorded:
        print(f"swarm up: the world-sim wrote no log at {ns.log} (--process-logs DIR keeps its output)", file=sys.stderr)
    if summary is not None:
        print_summary(summary, ns.json, ns.log if recorded else None)
    if outcome != "completed":
        print(f"swarm up: run {outcome}", file=sys.stderr)
        return 130 if outcome == "interrupted" else 1
    return 0


def _summary(sc: Scenario, follower: Follower, mode: str) -> dict | None:
    with follower.cond:
        reports = [follower.reports[k] for k in sorted(follower.reports)]
        targets = follower.targets
        truths = dict(follower.truths)
    if not reports:
        return None
    agents = np.array(reports[-1].waypoints, dtype=float)
    tpos = np.array(targets.positions, dtype=float) if targets else sc.initial_target_positions()
    return summarize(sc, reports, agents, tpos, mode=mode, truths=truths)
