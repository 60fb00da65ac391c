"""What the coordinator and world-sim process entry points (coordinator.main,
worldsim.main) share at their edge: the role flags
(scenario, run, mode, steps, seed + the transport flags) and turning them into a scenario,
transport options and a stop event wired to SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import threading

from swarm import protocol as P
from swarm import transport
from swarm.scenario import Scenario, load_scenario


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
