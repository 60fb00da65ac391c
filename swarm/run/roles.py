"""``swarm coordinator`` and ``swarm worldsim``: the process entry points of the
coordinator and world-sim nodes (coordinator.node, worldsim.node) on zenoh. Each parses the
role flags (scenario, run, mode, steps, seed + the transport flags) once, opens the bus
(swarm.transport.open_bus) with SIGINT/SIGTERM wired to a stop event, drives its node's
loop and leaves. The node modules are imported by the role that runs them only, so the
world-sim process never loads the solver.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from typing import Sequence

from swarm import protocol as P
from swarm import transport
from swarm.scenario import Scenario, load_scenario

log = logging.getLogger(__name__)
DONE_RESENDS = 4  # the done clock a few more times, so a late subscriber still hears it


def role_parser(prog: str, description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("scenario", help="a scenario file or a shipped name")
    parser.add_argument("--run", default="default", help="run name (the key prefix swarm/RUN/...)")
    parser.add_argument("--mode", choices=P.RUN_MODES, default="lockstep")
    parser.add_argument("--steps", type=int, help="override the scenario's steps")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    return parser


def role_setup(ns: argparse.Namespace) -> tuple[Scenario, transport.TransportOptions, threading.Event]:
    """The scenario (with overrides), the transport options and a stop event (SIGINT/SIGTERM)."""
    sc = load_scenario(ns.scenario).with_overrides(steps=ns.steps, seed=ns.seed)
    P.run_prefix(ns.run)  # validates the run name
    opts = transport.options_from_args(ns)
    stop = threading.Event()
    transport.install_stop_signals(stop)
    return sc, opts, stop


# --------------------------------------------------------------------------- coordinator
def coordinator_parser() -> argparse.ArgumentParser:
    parser = role_parser("swarm coordinator", "Run the coordinator process.")
    parser.add_argument("--team-timeout", type=float, default=30.0, metavar="S",
                        help="wait this long for every agent to be alive before starting (default 30)")
    parser.add_argument("--standby", action="store_true",
                        help="a hot standby: lead if no coordinator leads the run, else shadow the "
                             "leader and take over when it is lost (without it a second "
                             "coordinator is refused, exit status 3)")
    parser.add_argument("--name", default=None, metavar="NAME",
                        help="this coordinator's name in the step reports, [A-Za-z0-9_-] "
                             "(default: coordinator, or standby with --standby)")
    transport.add_transport_arguments(parser)
    return parser


def coordinator_main(argv: Sequence[str] | None = None) -> int:
    """Wait for the team, plan every step (lockstep: from the world's current step), leave."""
    from coordinator.leader import ELECTION, STALL_S, NotLeader, epoch_of
    from coordinator.node import CoordinatorNode

    ns = coordinator_parser().parse_args(argv)
    name = ns.name or ("standby" if ns.standby else "coordinator")
    if (not P.COORDINATOR_NAME.fullmatch(name) or epoch_of(name) is not None or name == ELECTION
            or name.isdigit()):
        raise ValueError(f"--name: expected 1-64 characters of [A-Za-z0-9_-], not {ELECTION}, leader-N "
                         f"nor a number (the leader's and the coordinators' token names), got {name!r}")
    die_at = _die_at(os.environ.get(DIE_AT_ENV))
    sc, opts, stop = role_setup(ns)
    _stop_solves_too(stop)
    with transport.open_bus(opts, stop) as bus:
        node = CoordinatorNode(bus, sc, ns.run, ns.mode, stop, name=name, elect=True, standby=ns.standby,
                               stall_s=min(STALL_S, opts.lease_ms / 2000.0))
        node.die_at = die_at
        try:
            leads = node.try_lead()
            if not leads and not ns.standby:
                raise NotLeader(f"run {ns.run!r} already has a leading coordinator "
                                "(start this one with --standby to take over when it is lost)")
            if not leads:
                log.info("%s stands by in run %r", name, ns.run)
            log.info("%s waits up to %.0fs for the %d agents of run %r", name, ns.team_timeout,
                     sc.n_agents, ns.run)
            if not node.wait_for_team(ns.team_timeout) and not stop.is_set():
                log.warning("only %d of %d agents alive after %.0fs: planning for those",
                            len(node.live_agents()), sc.n_agents, ns.team_timeout)
            start = node.first_step(ns.team_timeout) if ns.mode == "lockstep" else 0
            if start and leads:
                log.info("resuming the run at step %d", start)
            done = node.run_steps(sc.steps, start) if leads else node.stand_by(sc.steps, start)
            log.info("coordinator finished %d/%d steps", done, sc.steps)
        except NotLeader as exc:
            print(f"swarm coordinator: {name}: {exc}", file=sys.stderr, flush=True)
            return 3
        finally:
            node.close()
    return 0


DIE_AT_ENV = "SWARM_COORDINATOR_DIE_AT"  # "STEP:N", the failover tests' fault injection


def _die_at(spec: str | None) -> tuple[int, int] | None:
    """``STEP:N`` of SWARM_COORDINATOR_DIE_AT: SIGKILL this coordinator in step STEP once N
    of its waypoints are out (CoordinatorNode._fault_point); None without it."""
    if not spec:
        return None
    step, _, n = spec.partition(":")
    if not (step.isdigit() and n.isdigit()):
        raise ValueError(f"{DIE_AT_ENV}: expected STEP:N (two integers >= 0), got {spec!r}")
    return int(step), int(n)


def _stop_solves_too(stop: threading.Event) -> None:
    """SIGINT / SIGTERM also end a solve in progress (the solvers' STOP flag: Clarabel's
    termination callback, the SDP interior point's loop); the planner then holds and the
    coordinator leaves after that step, within the launcher's grace period."""
    from coordinator.solvers.outcome import STOP

    def handler(*_):
        stop.set()
        STOP.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)


# --------------------------------------------------------------------------- world-sim
def worldsim_parser() -> argparse.ArgumentParser:
    parser = role_parser("swarm worldsim", "Run the world-sim process.")
    parser.add_argument("--log", metavar="FILE", help="record the run to this MCAP file")
    parser.add_argument("--foxglove", metavar="[HOST:]PORT",
                        help="serve the log's channels live to Foxglove (its WebSocket protocol) on "
                             "127.0.0.1:PORT, or HOST:PORT")
    parser.add_argument("--realtime-timeout", type=float, default=120.0, metavar="S",
                        help="realtime: stop when the coordinator has been silent this long "
                             "(from the start or its latest report; default 120)")
    transport.add_transport_arguments(parser)
    return parser


def worldsim_main(argv: Sequence[str] | None = None) -> int:
    """Record (``--log``), run every step, end the run: the final poses in the log, then
    the run-ended token and the done clock."""
    from worldsim.node import RESEND_S, WorldNode
    from worldsim.recorder import Recorder

    ns = worldsim_parser().parse_args(argv)
    sc, opts, stop = role_setup(ns)
    live = _live_view(ns.foxglove)
    start_ns = time.time_ns()  # step 0 of a lockstep run; the log's start in any mode
    recorder = None
    if ns.log or live is not None:
        recorder = Recorder(ns.log, scenario_text=sc.text, scenario_name=sc.name, run=ns.run,
                            clock="sim" if ns.mode == "lockstep" else "wall",
                            start_ns=start_ns, live=live).open()
    try:
        with transport.open_bus(opts, stop) as bus:
            node = WorldNode(bus, sc, ns.run, ns.mode, stop, recorder, start_ns)
            try:
                done = (node.run_lockstep(sc.steps) if ns.mode == "lockstep"
                        else node.run_realtime(sc.steps, ns.realtime_timeout))
                if done == sc.steps:
                    node.wait_final_poses()
                node.finish()
                for _ in range(DONE_RESENDS):
                    time.sleep(RESEND_S)
                    node.publish_state(done=True)
                log.info("world-sim finished %d/%d steps", done, sc.steps)
            finally:
                node.close()
    finally:
        if recorder is not None:
            recorder.close()
        if live is not None:
            live.close()
    return 0


def _live_view(spec: str | None):
    """The Foxglove live view of ``--foxglove [HOST:]PORT`` (None without the flag); its
    address goes to stdout."""
    if spec is None:
        return None
    from worldsim.live import LiveView, parse_address

    host, port = parse_address(spec)
    try:
        live = LiveView(host, port)
    except RuntimeError as exc:  # the SDK's error for a port in use
        raise ValueError(f"--foxglove {spec}: cannot serve there ({exc})") from None
    print(f"Foxglove live view: {live.address}", flush=True)
    return live
