"""``swarm worldsim``: the world-sim process on zenoh (the process entry point of
worldsim.node): flags, the recorder, the bus, every step, the end of the run."""

from __future__ import annotations

import argparse
import logging
import time
from typing import Sequence

from swarm import transport
from swarm.roles import role_parser, role_setup
from worldsim.node import RESEND_S, WorldNode
from worldsim.recorder import Recorder

log = logging.getLogger(__name__)
DONE_RESENDS = 4  # the done clock a few more times, so a late subscriber still hears it


def build_parser() -> argparse.ArgumentParser:
    parser = role_parser("swarm worldsim", "Run the world-sim process.")
    parser.add_argument("--log", metavar="FILE", help="record the run to this MCAP file")
    parser.add_argument("--realtime-timeout", type=float, default=120.0, metavar="S",
                        help="realtime: stop when the coordinator has been silent this long "
                             "(from the start or its latest report; default 120)")
    transport.add_transport_arguments(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    sc, opts, stop = role_setup(ns)
    start_ns = time.time_ns()  # step 0 of a lockstep run; the log's start in any mode
    recorder = None
    if ns.log:
        recorder = Recorder(ns.log, scenario_text=sc.text, scenario_name=sc.name, run=ns.run,
                            clock="sim" if ns.mode == "lockstep" else "wall",
                            start_ns=start_ns).open()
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
    return 0
