"""``swarm coordinator``: the coordinator process on zenoh (the process entry point of
coordinator.node): flags, the bus, wait for the team, plan every step, leave."""

from __future__ import annotations

import argparse
import logging
from typing import Sequence

from coordinator.node import CoordinatorNode
from swarm import transport
from swarm.roles import role_parser, role_setup

log = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    parser = role_parser("swarm coordinator", "Run the coordinator process.")
    parser.add_argument("--team-timeout", type=float, default=30.0, metavar="S",
                        help="wait this long for every agent to be alive before starting (default 30)")
    transport.add_transport_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    sc, opts, stop = role_setup(ns)
    with transport.open_bus(opts, stop) as bus:
        node = CoordinatorNode(bus, sc, ns.run, ns.mode, stop)
        try:
            if not node.wait_for_team(ns.team_timeout):
                log.warning("only %d of %d agents alive after %.0fs: planning for those",
                            len(node.live_agents()), sc.n_agents, ns.team_timeout)
            start = node.first_step(ns.team_timeout) if ns.mode == "lockstep" else 0
            if start:
                log.info("resuming the run at step %d", start)
            done = node.run_steps(sc.steps, start)
            log.info("coordinator finished %d/%d steps", done, sc.steps)
        finally:
            node.close()
    return 0
