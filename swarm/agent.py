"""The agent: a single integrator (x' = u, |u| <= v) that follows waypoints, on any bus.

``AgentNode`` holds the body and the step rules, without I/O; ``AgentLink`` joins it to a
swarm.bus.Bus (the in-process bus of ``swarm sim`` or zenoh in ``swarm agent``, whose
process entry point is swarm.agent_main).

LOCKSTEP: time is the world's. The world-sim declares the run-started token
(protocol.run_start_key) and every message of step k is stamped start_ns + k * dt_ns; the
agent publishes pose(step 0) once it has the start (from that token, watched with
history, or from a first waypoint) and, in a process, re-publishes its latest pose when it
has published nothing for a while (so a late subscriber sees it, and a pose lost on the way is
sent again; the bytes are the same, so the recorder keeps one): after ``heartbeat_s``, then
after twice as long, and so on up to HEARTBEAT_MAX_S; when a waypoint moves it on, the first
re-send comes after ``heartbeat_s`` or twice the time the step before took, if longer. A run
whose steps take about as long as each other sends no re-send at all (400 agents re-sending
every ``heartbeat_s`` were 8,000 messages a second into the coordinator and the world-sim).
Waypoint(step k) for its current step k moves it with ideal kinematics,
``step_toward_point(position, waypoint, speed * dt)`` (swarm.point: plain floats, the same
bits as a row of the in-process run's swarm.kinematics.step_toward_all), and it publishes
pose(step k+1) at once.
Older steps (duplicates, stale) are dropped. A waypoint for a later step (a restarted agent
rejoining a run) is applied the same way and resynchronises the step.

REALTIME: a waypoint is applied the moment it arrives (the motion toward the previous one is
integrated up to then) and the agent publishes its pose at once, stamped with the wall
clock, with step = the waypoint's step + 1: one pose per planning step, ready for the
coordinator's next tick. Between waypoints it integrates toward the latest one at
|u| <= speed; a tick (``rate_hz``, default min(1/Δt, 2 Hz)) publishes the pose only when no
pose went out for a whole period (before the first waypoint, while holding, when the
coordinator falls behind). The tick is slow on purpose: on a VM a bare wake-up of a Python
thread costs ~0.1 ms of CPU, and 100 agents ticking at 10 Hz for nothing cost a tenth of a
core.

SENSING (estimation runs, issue #15): an agent with a sensor (swarm.sensor) reads the
world-sim's truth (TargetStates, in simulation the stand-in for a sensor driver) and
publishes a Measurement of each step: lockstep, once it is at step k and has targets(k),
from its pose(k), stamped like pose(k) (re-sent with the heartbeat: the same bytes);
realtime, on every targets message, from where it is then, stamped with the targets' time
(the time of the state it measured).

Both: no new waypoint for ``waypoint_timeout_s`` => hold position (no drift), logged once.
``Waypoint.hold`` only marks a planner fallback; its position is still the one to follow.
Waypoints are handled on the bus thread that delivers them (one wake-up per step, not two),
under a lock shared with the tick. Bad bytes are counted by reason and dropped. The end of
the run is the world-sim's run-ended token (protocol.run_done_key), so no message per step
is spent on it.

Light (issue #17): this module and swarm.agent_main import no numpy (nor cvxpy, scipy,
matplotlib); only an agent with a sensor loads numpy, through swarm.sensor.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from typing import TYPE_CHECKING, Sequence

from swarm import protocol
from swarm.bus import Bus, close_all
from swarm.point import step_toward_point
from swarm.protocol import RUN_MODES, AgentPose, Measurement, ProtocolError, TargetStates, Waypoint

if TYPE_CHECKING:
    from swarm.sensor import Sensor

log = logging.getLogger(__name__)
# lockstep: the longest quiet time between two re-sends of an unchanged pose (s); the
# holding check (waypoint_timeout_s) runs at least this often too
HEARTBEAT_MAX_S = 1.0


class AgentNode:
    """The agent's body and step rules, without I/O (times: monotonic seconds)."""

    def __init__(self, agent_id: int, position: Sequence[float], speed: float, dt: float,
                 mode: str = "lockstep", waypoint_timeout_s: float = 2.0,
                 now_s: float = 0.0, sensor: Sensor | None = None) -> None:
        if mode not in RUN_MODES:
            raise ValueError(f"mode: expected one of {RUN_MODES}, got {mode!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: expected a finite number > 0 (seconds), got {dt!r}")
        if not waypoint_timeout_s > 0:
            raise ValueError("waypoint_timeout_s: expected a number > 0 (seconds), "
                             f"got {waypoint_timeout_s!r}")
        first = AgentPose(agent_id, 0, 0, tuple(position), -1, speed)  # validates
        self.agent_id, self.position, self.speed = agent_id, first.position, first.speed
        self.dt, self.mode, self.waypoint_timeout_s = dt, mode, waypoint_timeout_s
        self.dt_ns = int(round(dt * 1e9))  # as worldsim.world.World
        self.start_ns: int | None = None  # lockstep: the run's start (the world's)
        self.step, self.waypoint_step = 0, -1
        self.target: tuple[float, ...] | None = None
        self.last_waypoint_s = self.last_tick_s = now_s
        self.holding = False
        self.dropped: collections.Counter[str] = collections.Counter()
        self.sensor = sensor
        self.truth: TargetStates | None = None  # the sensor's reading of the world (lockstep: of one step)
        self.measured: Measurement | None = None  # the latest measurement made

    @property
    def can_publish(self) -> bool:
        """realtime: always; lockstep: once the run's start time is known."""
        return self.mode == "realtime" or self.start_ns is not None

    def set_start(self, start_ns: int) -> bool:
        """Take the run's start time (the first one stands); True if it was new."""
        if self.start_ns is not None:
            return False
        self.start_ns = max(int(start_ns), 0)
        return True

    def pose(self) -> AgentPose:
        """The pose now: lockstep stamps step k with start_ns + k * dt_ns, realtime with the
        wall clock. Lockstep needs the start (``can_publish``)."""
        if self.mode == "lockstep":
            if self.start_ns is None:
                raise RuntimeError(f"agent {self.agent_id}: no start time yet (lockstep)")
            t_ns = self.start_ns + self.step * self.dt_ns
        else:
            t_ns = time.time_ns()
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
        if not self._fits(wp):
            return False
        if self.mode == "lockstep":
            if not self._move(step_toward_point(self.position, wp.position, self.speed * self.dt)):
                return False
            self.set_start(wp.t_ns - wp.step * self.dt_ns)
        else:
            self._integrate(now_s)  # finish the motion toward the previous waypoint first
            self.target = wp.position
        self.step, self.waypoint_step = wp.step + 1, wp.step
        self.last_waypoint_s = now_s
        if self.holding:
            log.info("agent %d: waypoints resumed at step %d", self.agent_id, wp.step)
            self.holding = False
        return True

    def on_truth(self, truth: TargetStates, now_s: float) -> Measurement | None:
        """The sensor's reading of the world: the measurement to publish now, if any."""
        if self.sensor is None:
            return None
        if any(len(row) != len(self.position) for row in truth.positions):
            self.drop("dimension", f"targets of dimension {len(truth.positions[0])}")
            return None
        if self.mode == "lockstep":
            if self.truth is not None and truth.step < self.truth.step:
                return None  # an older step's re-send
            self.truth = truth
            return self.measure()
        self._integrate(now_s)
        self.truth = truth
        # stamped with the truth's time: the time of the state it measured (the world's tick)
        self.measured = self.sensor.measure(self.agent_id, truth.step, truth.t_ns, self.position, truth)
        return self.measured

    def measure(self) -> Measurement | None:
        """lockstep: the measurement of step k, once the agent is at step k (its pose known to
        the run's clock) and has targets(k); None if not yet, or if made already."""
        t = self.truth
        if (self.sensor is None or t is None or t.step != self.step or not self.can_publish
                or (self.measured is not None and self.measured.step == self.step)):
            return None
        self.measured = self.sensor.measure(self.agent_id, self.step, self.pose().t_ns, self.position, t)
        return self.measured

    def _fits(self, wp: Waypoint) -> bool:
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
            self._move(step_toward_point(self.position, self.target, self.speed * elapsed))

    def _move(self, position: tuple[float, ...]) -> bool:
        """Take a new position unless it is not finite (then keep the old one)."""
        if not all(math.isfinite(x) for x in position):
            self.drop("nonfinite_result", position)
            return False
        self.position = position
        return True


class AgentLink:
    """An AgentNode on a bus: its waypoints in (on the bus's thread), its poses out, the
    world-sim's run-started and run-ended tokens watched. Everything a callback touches
    exists before the subscriptions are declared (a rejoining agent can get a waypoint at
    once). ``serve`` is the process's own loop (ticks, heartbeats); in one process the
    bus's deliveries are all there is."""

    def __init__(self, node: AgentNode, bus: Bus, run: str,
                 wake: threading.Event | None = None) -> None:
        self.node, self.done_key = node, protocol.run_done_key(run)
        self.lock = threading.Lock()
        self.last_publish_s = -math.inf
        self.closed = False  # close() was called: publish nothing more
        self.fresh = False  # lockstep: a pose went out that was not a re-send (the back-off restarts)
        self.last_fresh_s = -math.inf  # when the latest fresh pose went out
        self.pace_s = 0.0  # the time between the latest two fresh poses: the run's step, as this agent sees it
        self.ended, self.wake = threading.Event(), wake or threading.Event()
        # lockstep: never dropped (zenoh's default drops a message whose queue stays full for
        # 1 ms, which a loaded machine's scheduler can cause): the world-sim logs every pose of
        # every step, and a pose it missed is not sent again once the agent has moved on.
        # Realtime keeps the default: the newest pose is what counts.
        reliable = node.mode == "lockstep"
        self.publisher = bus.publisher(protocol.pose_key(run, node.agent_id), reliable=reliable)
        self.sensor_pub = (None if node.sensor is None
                           else bus.publisher(protocol.measurement_key(run, node.agent_id), reliable=reliable))
        self.handles = [
            bus.subscribe(protocol.waypoint_key(run, node.agent_id),
                          lambda _key, data: self.on_waypoint(data)),
            bus.watch_tokens(protocol.alive_prefix(run, "worldsim"), self._on_world_token)]
        if node.sensor is not None:  # the sensor driver's stand-in: the world's truth
            self.handles.append(bus.subscribe(protocol.targets_key(run), lambda _key, data: self.on_truth(data)))

    def close(self) -> None:
        """No publish after this: a callback still in flight when the run ends (a waypoint
        delivered as the subscriber goes) returns without touching the closing session
        (at 200 agents a few raised zenoh's "session closed" on every run's end)."""
        with self.lock:
            self.closed = True
        close_all(self.handles)  # no waypoint after this
        self.handles = []
        close_all([p for p in (self.sensor_pub,) if p is not None])

    def _on_world_token(self, key: str, alive: bool) -> None:  # a bus thread
        if not alive:
            return
        if key == self.done_key:
            self.ended.set()
            self.wake.set()
            return
        start = protocol.parse_run_start(key)
        if start is not None and self.node.mode == "lockstep":
            with self.lock:
                if self.node.set_start(start):
                    self._publish(time.monotonic())

    def _publish(self, now_s: float, resend: bool = False) -> None:
        """The pose, then (lockstep) the step's measurement once it can be made; a heartbeat
        (resend) repeats the latest one (the same bytes)."""
        if self.node.can_publish and not self.closed:
            self.publisher.put(self.node.pose().encode())
            self.last_publish_s = now_s
            if not resend:
                pace = now_s - self.last_fresh_s if math.isfinite(self.last_fresh_s) else 0.0
                self.fresh, self.pace_s, self.last_fresh_s = True, pace, now_s
            if self.sensor_pub is not None and self.node.mode == "lockstep":
                fresh = self.node.measure()
                if fresh is not None or (resend and self.node.measured is not None):
                    self.sensor_pub.put(self.node.measured.encode())

    def _decoded(self, data: bytes, kind: type):
        """The message in ``data`` (of type ``kind``), or None: counted and dropped."""
        try:
            return protocol.decode(data, kind)
        except ProtocolError as exc:
            self.node.drop(exc.reason, exc)
            return None

    def on_truth(self, data: bytes) -> None:  # a bus thread
        with self.lock:
            if (truth := self._decoded(data, TargetStates)) is None:
                return
            made = self.node.on_truth(truth, time.monotonic())
            if made is not None and not self.closed and (self.node.mode == "realtime" or self.node.can_publish):
                self.sensor_pub.put(made.encode())

    def start(self) -> None:
        """Publish the first pose (lockstep: when the start time is known already)."""
        with self.lock:
            self._publish(time.monotonic())

    def on_waypoint(self, data: bytes) -> None:  # a bus thread
        with self.lock:
            if (wp := self._decoded(data, Waypoint)) is None:
                return
            now = time.monotonic()
            if self.node.on_waypoint(wp, now):
                self._publish(now)

    def serve(self, stop: threading.Event, period_s: float) -> str:
        """Tick until the run ends or ``stop``; why it ended. A tick publishes the latest pose
        when none went out for the gap: realtime, ``period_s`` (ticking every ``period_s``);
        lockstep, doubling after each re-send up to HEARTBEAT_MAX_S, and after a fresh pose
        starting again from ``period_s`` or twice the time between the latest two fresh poses
        if longer (a step that takes as long as the one before is not late yet). The loop
        wakes only when a re-send is due by the schedule it had, so after a quiet spell the
        first re-send of a fresh pose can come up to HEARTBEAT_MAX_S later (no wake-up per
        step for it)."""
        self.start()
        lockstep = self.node.mode == "lockstep"
        gap = period_s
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
                if lockstep and self.fresh:  # the first re-send after twice the run's pace
                    gap = min(max(period_s, 2.0 * self.pace_s), max(HEARTBEAT_MAX_S, period_s))
                    self.fresh = False
                if now - self.last_publish_s >= 0.99 * gap:
                    self._publish(now, resend=True)
                    if lockstep:
                        gap = min(2.0 * gap, max(HEARTBEAT_MAX_S, period_s))
                last = self.last_publish_s
            if lockstep:  # the next re-send due (a pose that cannot go out yet: look again soon)
                next_tick = max(last + gap, now + 0.1 * period_s) if math.isfinite(last) else now + period_s
            else:
                next_tick = max(next_tick + period_s, now)
