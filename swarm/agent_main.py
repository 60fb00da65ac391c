"""``swarm agent``: one agent process on zenoh (the process entry point of swarm.agent).

Parses the flags, opens the bus (swarm.transport.open_bus), claims the id (``--id N`` or
``--id auto``), runs the AgentLink's loop until the run ends (the world-sim's run-ended
token), SIGTERM or SIGINT; exit status 0. A duplicate id exits 3, an unreachable router 1,
bad flags 2.

Light (issue #17): with ``--position``, ``--speed`` and ``--dt`` (what ``swarm up`` passes for
a scenario without a [measurement] table) the process imports no numpy, cvxpy, scipy or
matplotlib: the standard library, msgpack, zenoh and swarm's bus modules. ``--scenario`` loads
the scenario file (swarm.scenario, numpy), needed for ``--id auto`` and for a sensor.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
import time
from typing import TYPE_CHECKING, Callable, Sequence

from swarm import membership, protocol, transport
from swarm.agent import AgentLink, AgentNode
from swarm.protocol import RUN_MODES

if TYPE_CHECKING:
    from swarm.sensor import Sensor

log = logging.getLogger(__name__)

EXIT_OK, EXIT_TRANSPORT, EXIT_USAGE, EXIT_DUPLICATE = 0, 1, 2, 3
Placement = Callable[[int], tuple[tuple[float, ...], float]]  # id -> (position, speed)


def run_agent(opts: transport.TransportOptions, run: str, agent_id: int | None,
              start_position: Sequence[float] = (0.0, 0.0), speed: float = 1.0,
              dt: float = 0.1, mode: str = "lockstep", waypoint_timeout_s: float = 2.0, *,
              placement: Placement | None = None, rate_hz: float | None = None,
              heartbeat_s: float = 0.05, stop: threading.Event | None = None,
              sensor: Sensor | None = None) -> AgentNode:
    """Join run ``run`` as agent ``agent_id`` (None: the lowest free id) until done or stop.

    ``placement(id) -> (position, speed)`` overrides start_position/speed once the id is
    known (``--scenario`` with ``--id auto``). Raises DuplicateIdError if the id is taken,
    TransportError if the router cannot be reached. Returns the final node. ``rate_hz``
    (realtime ticks) defaults to min(1/dt, 2 Hz). ``sensor``: the agent measures the targets
    (estimation runs; ``--scenario`` gives the scenario's).
    """
    stop = stop or threading.Event()
    protocol.run_prefix(run)  # validate everything we can before any I/O
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate: expected a finite number > 0 (Hz), got {rate_hz!r}")
    AgentNode(0, (0.0, 0.0) if placement else start_position, 1.0 if placement else speed, dt,
              mode, waypoint_timeout_s)
    with transport.open_bus(opts, stop) as bus:
        if agent_id is None:
            claim = membership.claim_agent_id(bus, run)
        else:
            claim = membership.claim_id(bus, run, "agent", agent_id)
        with claim:
            my_id = int(claim.member_id)
            if placement is not None:
                start_position, speed = placement(my_id)
            node = AgentNode(my_id, start_position, speed, dt, mode, waypoint_timeout_s,
                             now_s=time.monotonic(), sensor=sensor)
            link = AgentLink(node, bus, run, wake=stop)
            log.info("agent %d joined run %r at %s (%s, speed %g)", my_id, run,
                     node.position, mode, node.speed)
            period = heartbeat_s if mode == "lockstep" else 1.0 / (rate_hz or min(1.0 / dt, 2.0))
            why = link.serve(stop, period)
            link.close()
            log.info("agent %d leaving (%s) at step %d; dropped %s",
                     my_id, why, node.step, dict(node.dropped))
    return node


# --------------------------------------------------------------------------- command line
def _position(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y or x,y,z numbers, got {text!r}") from None
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected 2 or 3 finite numbers, got {text!r}")
    return values


def _agent_id(text: str) -> int | None:
    if text == "auto":
        return None
    if not text.isascii() or not text.isdigit():
        raise argparse.ArgumentTypeError(f"expected an integer >= 0 or 'auto', got {text!r}")
    return int(text)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm agent", description="Run one agent process.")
    parser.add_argument("--id", dest="agent_id", type=_agent_id, required=True,
                        help="agent id (integer >= 0) or 'auto' for the lowest free id")
    parser.add_argument("--run", required=True, help="run name ([A-Za-z0-9_-]+)")
    parser.add_argument("--position", type=_position, help="start x,y(,z) (default origin)")
    parser.add_argument("--speed", type=float, help="max speed, length/s (default 1)")
    parser.add_argument("--dt", type=float, help="step length, s (default 0.1)")
    parser.add_argument("--scenario", help="take position, speed and dt from this scenario")
    parser.add_argument("--seed", type=int, help="scenario seed (re-draws random starts)")
    parser.add_argument("--mode", choices=RUN_MODES, default="lockstep")
    parser.add_argument("--waypoint-timeout", type=float, default=2.0, metavar="S",
                        help="hold position when no waypoint came for S seconds (default 2)")
    parser.add_argument("--rate", type=float, metavar="HZ",
                        help="realtime: the pose rate while no waypoints come (every waypoint "
                             "is answered with a pose at once); default min(1/dt, 2)")
    parser.add_argument("--log-level", default="INFO",
                        choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    transport.add_transport_arguments(parser)
    return parser


def _scenario_placement(ns: argparse.Namespace) -> tuple[Placement, float, Sensor | None]:
    from swarm.scenario import find_scenario, load_scenario  # lazy: only with --scenario (numpy)
    from swarm.sensor import Sensor

    scenario = load_scenario(find_scenario(ns.scenario))
    if ns.seed is not None:
        scenario = scenario.with_overrides(seed=ns.seed)
    agents = scenario.agents

    def placement(agent_id: int) -> tuple[tuple[float, ...], float]:
        if agent_id >= len(agents.initial_positions):
            raise ValueError(f"agent id {agent_id} is beyond the {len(agents.speeds)} agents "
                             f"of scenario {scenario.name!r}")
        position = ns.position if ns.position is not None else agents.initial_positions[agent_id]
        speed = ns.speed if ns.speed is not None else agents.speeds[agent_id]
        return tuple(position), speed
    return placement, scenario.dt, Sensor.of(scenario)


def _given(value, default):
    return default if value is None else value


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm agent --id I|auto --run RUN ...``; returns the exit status."""
    parser = build_parser()
    ns = parser.parse_args(argv)
    if not logging.getLogger().handlers:
        logging.basicConfig(level=ns.log_level,
                            format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()
    transport.install_stop_signals(stop)
    try:
        opts = transport.options_from_args(ns)
        placement, dt, sensor = _scenario_placement(ns) if ns.scenario else (None, 0.1, None)
        run_agent(opts, ns.run, ns.agent_id, _given(ns.position, (0.0, 0.0)),
                  _given(ns.speed, 1.0), _given(ns.dt, dt), ns.mode, ns.waypoint_timeout,
                  placement=placement, rate_hz=ns.rate, stop=stop, sensor=sensor)
    except transport.DuplicateIdError as exc:
        log.error("refusing to start: %s", exc)
        return EXIT_DUPLICATE
    except transport.TransportError as exc:
        if stop.is_set():
            return EXIT_OK
        log.error("%s", exc)
        return EXIT_TRANSPORT
    except ValueError as exc:  # bad values: scenario, run name, position, speed, dt
        log.error("%s", exc)
        return EXIT_USAGE
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
