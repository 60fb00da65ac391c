"""The `swarm` command: one entry point, one subcommand per job (DESIGN §6).

Flags are parsed here, once, at the edge. A user mistake (bad scenario, bad flag value,
missing log, port in use, no router) ends in one line on stderr and exit status 2; roles
that need their own flags (agent, router, coordinator, worldsim, replay) parse them in their
own main(argv), called from here.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from typing import Callable, Sequence

USER_ERROR = 2
# After SIGTERM / Ctrl-C, how long the step in progress may take to end (s); then the logs are
# closed and the process leaves: 0.90-1.01 s in all with 0.8 on a 3000-agent step (session 19).
GRACE_S = 0.5


def _sim(ns: argparse.Namespace) -> int:
    from swarm.run.sim import run_sim
    from swarm.run.summary import print_summary, summarize
    from swarm.scenario import load_scenario

    sc = load_scenario(ns.scenario or "fig8-ring").with_overrides(steps=ns.steps, seed=ns.seed)
    stop = threading.Event()
    result, signum = _stoppable(lambda: run_sim(sc, log=ns.log, progress=None if not ns.json else False, stop=stop),
                                stop)
    if signum is not None:
        name = signal.Signals(signum).name
        print(f"swarm sim: stopped by {name} after {len(result.reports)} steps"
              + (f"; the log {ns.log} is complete" if ns.log else ""), file=sys.stderr)
        return 128 + signum
    summary = summarize(sc, result.reports, result.agent_positions, result.target_positions,
                        truths=result.truths)
    print_summary(summary, ns.json, ns.log)
    return 0


def _stoppable(work: Callable, stop: threading.Event):
    """(work's result, the signal that stopped it or None). The work runs in a thread so that
    SIGTERM and Ctrl-C are handled at once, also in the middle of a solve: they set `stop`
    (the run ends after this step, its log whole) and the solvers' STOP flag (a running solve
    ends within an iteration and the planner holds)."""
    from coordinator.solvers.outcome import STOP

    if threading.current_thread() is not threading.main_thread():
        return work(), None
    got: list = []
    box: dict = {}

    def handler(signum, _frame):
        got.append(signum)
        stop.set()
        STOP.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    worker = threading.Thread(target=lambda: box.update(result=_capture(work)), name="swarm-sim", daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(0.05)
            if got and worker.is_alive():  # a step that cannot be interrupted (cvxpy's compile)
                worker.join(GRACE_S)
                if worker.is_alive():
                    from worldsim.recorder import close_all

                    close_all()
                    print(f"swarm sim: stopped by {signal.Signals(got[0]).name} in the middle of a step; "
                          "the log, if any, is complete up to that step", file=sys.stderr, flush=True)
                    os._exit(128 + got[0])
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        STOP.clear()
    result = box["result"]
    if isinstance(result, BaseException):
        raise result
    return result, (got[0] if got else None)


def _capture(work: Callable):
    try:
        return work()
    except BaseException as exc:  # re-raised in the main thread
        return exc


def _delegate(target: str) -> Callable[[Sequence[str]], int]:
    """A role's own main(argv), imported only when that role runs."""

    def run(argv: Sequence[str]) -> int:
        module, func = target.split(":")
        mod = __import__(module, fromlist=[func])
        return int(getattr(mod, func)(list(argv)) or 0)

    return run


ROLES: dict[str, tuple[str, str]] = {
    "router": ("swarm.transport:main", "run the embedded zenoh router"),
    "agent": ("swarm.agent_main:main", "run one agent process"),
    "coordinator": ("swarm.run.roles:coordinator_main", "run the coordinator process"),
    "worldsim": ("swarm.run.roles:worldsim_main", "run the world-sim process (targets, clock, recorder)"),
    "up": ("swarm.run.launch:main", "start a whole run as processes (router, world-sim, coordinator, agents)"),
    "replay": ("worldsim.replay:main", "re-publish an MCAP log over zenoh with its recorded timing"),
    "plot": ("worldsim.plots:main", "plot a run's log to a PNG"),
    "log": ("worldsim.logtools:main", "inspect (info) or repair (recover) an MCAP log"),
    "bench": ("swarm.run.bench:main", "time the planner step against the plain transcription"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm", description="swarmtrack: optimal multi-robot target tracking")
    parser.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = sub.add_parser("sim", help="run a scenario in one process (the same nodes on an in-process bus, no zenoh)")
    sim.add_argument("scenario", nargs="?", help="a scenario file or a shipped name (default: fig8-ring)")
    sim.add_argument("--steps", type=int, help="override the scenario's steps")
    sim.add_argument("--seed", type=int, help="override the scenario's seed")
    sim.add_argument("--json", action="store_true", help="print the run summary as one JSON object")
    sim.add_argument("--log", metavar="FILE", help="record the run to an MCAP file")
    for name, (_, help_text) in ROLES.items():
        role = sub.add_parser(name, help=help_text, add_help=False)
        role.add_argument("args", nargs=argparse.REMAINDER)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    verbose = bool(argv) and argv[0] in ("-v", "--verbose")
    argv = argv[1:] if verbose else argv
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    command = argv[0] if argv else ""
    try:
        if command in ROLES:  # the role parses its own flags (and its own --help)
            return _delegate(ROLES[command][0])(argv[1:])
        ns = build_parser().parse_args(argv)
        return _sim(ns)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # the reader went away (`swarm sim --json | head`): nothing left to say
        _quiet_stdout()
        return 141
    except Exception as exc:  # the one boundary where a user mistake becomes one line
        if not _is_user_error(exc):
            raise
        print(f"swarm {command}: error: {exc}", file=sys.stderr)
        return USER_ERROR


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _is_user_error(exc: Exception) -> bool:
    """Errors that name a user's mistake: ValueErrors we raise (scenario, config, log,
    protocol) and transport failures (port in use, no router). Anything else is a bug and
    keeps its traceback."""
    from swarm.bus import TransportError

    return isinstance(exc, (ValueError, TransportError, FileNotFoundError, PermissionError))


if __name__ == "__main__":
    sys.exit(main())
