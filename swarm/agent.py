"""The agent process: a single integrator (x' = u, |u| <= v) that follows waypoints.

LOCKSTEP: the agent publishes pose(step 0) and re-publishes its latest pose every
``heartbeat_s`` (so a late subscriber sees it). Waypoint(step k) for its current step k moves
it with ideal kinematics, ``step_toward(position, waypoint, speed * dt)``, and it publishes
pose(step k+1) at once. Older steps (duplicates, stale) are dropped. A waypoint for a later
step (a restarted agent rejoining a run) is applied the same way and resynchronises the step.

REALTIME: a waypoint is applied the moment it arrives (the motion toward the previous one is
integrated up to then) and the agent publishes its pose at once, with step = the waypoint's
step + 1: one pose per planning step, ready for the coordinator's next tick. Between
waypoints it integrates toward the latest one at |u| <= speed; a tick (``rate_hz``, default
min(1/Δt, 2 Hz)) publishes the pose only when no pose went out for a whole period (before
the first waypoint, while holding, when the coordinator falls behind). The tick is slow on
purpose: on a VM a bare wake-up of a Python thread costs ~0.1 ms of CPU, and 100 agents
ticking at 10 Hz for nothing cost a tenth of a core.

Both: no new waypoint for ``waypoint_timeout_s`` => hold position (no drift), logged once.
``Waypoint.hold`` only marks a planner fallback; its position is still the one to follow.
Waypoints are handled on the zenoh thread that delivers them (one wake-up per step, not two),
under a lock shared with the tick. Bad bytes are counted by reason and dropped. The end of
the run is the world-sim's run-ended liveliness token (protocol.run_done_key), watched with
history, so no message per step is spent on it (the clock, 10 Hz into every agent, cost
~0.1 % of a core per agent); it, SIGTERM or SIGINT closes the session; exit status 0. A duplicate id exits 3, an unreachable router 1, bad flags 2.
"""

from __future__ import annotations

import argparse
import collections
import logging
import math
import sys
import threading
import time
from typing import Callable, Sequence

import numpy as np
import zenoh

from swarm import membership, protocol, transport
from swarm.kinematics import step_toward
from swarm.protocol import AgentPose, ProtocolError, Waypoint

log = logging.getLogger(__name__)

MODES = ("lockstep", "realtime")
EXIT_OK, EXIT_TRANSPORT, EXIT_USAGE, EXIT_DUPLICATE = 0, 1, 2, 3
Placement = Callable[[int], tuple[tuple[float, ...], float]]  # id -> (position, speed)


class AgentNode:
    """The agent's body and step rules, without I/O (times: monotonic seconds)."""

    def __init__(self, agent_id: int, position: Sequence[float], speed: float, dt: float,
                 mode: str = "lockstep", waypoint_timeout_s: float = 2.0,
                 now_s: float = 0.0) -> None:
        if mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: expected a finite number > 0 (seconds), got {dt!r}")
        if not waypoint_timeout_s > 0:
            raise ValueError("waypoint_timeout_s: expected a number > 0 (seconds), "
                             f"got {waypoint_timeout_s!r}")
        first = AgentPose(agent_id, 0, time.time_ns(), tuple(position), -1, speed)  # validates
        self.agent_id, self.position, self.speed = agent_id, first.position, first.speed
        self.dt, self.mode, self.waypoint_timeout_s = dt, mode, waypoint_timeout_s
        self.step, self.waypoint_step, self.t_ns = 0, -1, first.t_ns
        self.target: tuple[float, ...] | None = None
        self.last_waypoint_s = self.last_tick_s = now_s
        self.holding = False
        self.dropped: collections.Counter[str] = collections.Counter()

    def pose(self) -> AgentPose:
        t_ns = self.t_ns if self.mode == "lockstep" else time.time_ns()
        return AgentPose(self.agent_id, self.step, t_ns, self.position, self.waypoint_step,
                         self.speed)

    def drop(self, reason: str, detail: object = "") -> None:
        """Count a bad or useless message; log the first few of each reason."""
        self.dropped[reason] += 1
        count = self.dropped[reason]
        if count <= 3 or count % 100 == 0:
            log.warning("agent %d dropped a message (%s, %d so far): %s",
                        self.agent_id, reason, count, detail)

    def on_waypoint(self, wp: Waypoint, now_s: float) -> bool:
        """Apply a waypoint; True when the pose changed and should be published now."""
        if wp.agent_id != self.agent_id:
            self.drop("wrong_agent", f"waypoint for agent {wp.agent_id}")
            return False
        if len(wp.position) != len(self.position):
            self.drop("dimension", f"{len(wp.position)}-d waypoint for a "
                                   f"{len(self.position)}-d agent")
            return False
        newest = self.step if self.mode == "lockstep" else self.waypoint_step + 1
        if wp.step < newest:
            self.drop("stale_step", f"waypoint step {wp.step}, expected >= {newest}")
            return False
        if self.mode == "lockstep":
            if not self._move(step_toward(self.position, wp.position, self.speed * self.dt)):
                return False
        else:
            self._integrate(now_s)  # finish the motion toward the previous waypoint first
            self.target = wp.position
        self.step, self.waypoint_step, self.t_ns = wp.step + 1, wp.step, time.time_ns()
        self.last_waypoint_s = now_s
        if self.holding:
            log.info("agent %d: waypoints resumed at step %d", self.agent_id, wp.step)
            self.holding = False
        return True

    def advance(self, now_s: float) -> None:
        """Check the waypoint timeout; in realtime, integrate toward the target until now."""
        if not self.holding and now_s - self.last_waypoint_s > self.waypoint_timeout_s:
            self.holding = True
            log.warning("agent %d: no waypoint for %.3gs: holding position %s",
                        self.agent_id, self.waypoint_timeout_s, self.position)
        self._integrate(now_s)

    def _integrate(self, now_s: float) -> None:
        elapsed = max(now_s - self.last_tick_s, 0.0)
        self.last_tick_s = now_s
        if self.mode == "realtime" and self.target is not None and not self.holding:
            self._move(step_toward(self.position, self.target, self.speed * elapsed))

    def _move(self, new: np.ndarray) -> bool:
        """Take a new position unless it is not finite (then keep the old one)."""
        position = tuple(float(x) for x in new)
        if not all(math.isfinite(x) for x in position):
            self.drop("nonfinite_result", new)
            return False
        self.position = position
        return True


class _Runner:
    """The agent's zenoh side and its two threads of control: waypoints as they arrive (on a
    zenoh thread) and the tick. Everything a callback touches exists before the subscriptions
    are declared (a rejoining agent can get a waypoint at once)."""

    def __init__(self, node: AgentNode, session, run: str, wake: threading.Event) -> None:
        self.node = node
        self.lock = threading.Lock()
        self.last_publish_s = -math.inf
        self.ended, self.wake = threading.Event(), wake
        self.publisher = session.declare_publisher(protocol.pose_key(run, node.agent_id))
        self.subscribers = [
            session.declare_subscriber(protocol.waypoint_key(run, node.agent_id),
                                       lambda s: self.on_waypoint(s.payload.to_bytes())),
            session.liveliness().declare_subscriber(protocol.run_done_key(run), self._on_done,
                                                    history=True)]

    def close(self) -> None:
        for sub in self.subscribers:  # no waypoint after this
            sub.undeclare()

    def _on_done(self, sample) -> None:  # a zenoh thread
        if sample.kind == zenoh.SampleKind.PUT:
            self.ended.set()
            self.wake.set()

    def _publish(self, now_s: float) -> None:
        self.publisher.put(self.node.pose().encode())
        self.last_publish_s = now_s

    def on_waypoint(self, data: bytes) -> None:  # a zenoh thread
        with self.lock:
            try:
                wp = protocol.decode(data, Waypoint)
            except ProtocolError as exc:
                self.node.drop(exc.reason, exc)
                return
            now = time.monotonic()
            if self.node.on_waypoint(wp, now):
                self._publish(now)

    def serve(self, stop: threading.Event, period_s: float) -> str:
        """Tick every ``period_s`` until the run ends or ``stop``; why it ended."""
        with self.lock:
            self._publish(time.monotonic())
        next_tick = time.monotonic() + period_s
        while True:
            stopped = stop.wait(max(next_tick - time.monotonic(), 0.0))
            if self.ended.is_set():
                return "run ended"
            if stopped:
                return "signal"
            now = time.monotonic()
            with self.lock:
                self.node.advance(now)
                # lockstep: a heartbeat every tick; realtime: only when no waypoint made one
                if self.node.mode == "lockstep" or now - self.last_publish_s >= 0.99 * period_s:
                    self._publish(now)
            next_tick = max(next_tick + period_s, now)


def run_agent(opts: transport.TransportOptions, run: str, agent_id: int | None,
              start_position: Sequence[float] = (0.0, 0.0), speed: float = 1.0,
              dt: float = 0.1, mode: str = "lockstep", waypoint_timeout_s: float = 2.0, *,
              placement: Placement | None = None, rate_hz: float | None = None,
              heartbeat_s: float = 0.05, stop: threading.Event | None = None) -> AgentNode:
    """Join run ``run`` as agent ``agent_id`` (None: the lowest free id) until done or stop.

    ``placement(id) -> (position, speed)`` overrides start_position/speed once the id is
    known (``--scenario`` with ``--id auto``). Raises DuplicateIdError if the id is taken,
    TransportError if the router cannot be reached. Returns the final node. ``rate_hz``
    (realtime ticks) defaults to min(1/dt, 2 Hz).
    """
    stop = stop or threading.Event()
    protocol.run_prefix(run)  # validate everything we can before any I/O
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate: expected a finite number > 0 (Hz), got {rate_hz!r}")
    AgentNode(0, (0.0, 0.0) if placement else start_position, 1.0 if placement else speed, dt,
              mode, waypoint_timeout_s)
    with transport.open_session(opts, stop) as session:
        if agent_id is None:
            claim = membership.claim_agent_id(session, run)
        else:
            claim = membership.claim_id(session, run, "agent", agent_id)
        with claim:
            my_id = int(claim.member_id)
            if placement is not None:
                start_position, speed = placement(my_id)
            node = AgentNode(my_id, start_position, speed, dt, mode, waypoint_timeout_s,
                             now_s=time.monotonic())
            runner = _Runner(node, session, run, stop)
            log.info("agent %d joined run %r at %s (%s, speed %g)", my_id, run,
                     node.position, mode, node.speed)
            period = heartbeat_s if mode == "lockstep" else 1.0 / (rate_hz or min(1.0 / dt, 2.0))
            why = runner.serve(stop, period)
            runner.close()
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
    parser.add_argument("--mode", choices=MODES, default="lockstep")
    parser.add_argument("--waypoint-timeout", type=float, default=2.0, metavar="S",
                        help="hold position when no waypoint came for S seconds (default 2)")
    parser.add_argument("--rate", type=float, metavar="HZ",
                        help="realtime: the pose rate while no waypoints come (every waypoint "
                             "is answered with a pose at once); default min(1/dt, 2)")
    parser.add_argument("--log-level", default="INFO",
                        choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    transport.add_transport_arguments(parser)
    return parser


def _scenario_placement(ns: argparse.Namespace) -> tuple[Placement, float]:
    from swarm.scenario import find_scenario, load_scenario  # lazy: only with --scenario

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
    return placement, scenario.dt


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
        placement, dt = _scenario_placement(ns) if ns.scenario else (None, 0.1)
        run_agent(opts, ns.run, ns.agent_id, _given(ns.position, (0.0, 0.0)),
                  _given(ns.speed, 1.0), _given(ns.dt, dt), ns.mode, ns.waypoint_timeout,
                  placement=placement, rate_hz=ns.rate, stop=stop)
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
