"""How the world-sim puts a run's bus messages into its log: one clock per log (DESIGN §2, §5).

``StepLog`` (sim and lockstep): the messages of step k are logged at start_ns + k * dt_ns,
the time stamped inside them, and in the order of a step: clock, targets, the poses by
agent id, the measurements by agent id (estimation runs), the waypoints by agent id, the
estimates, the report, the world's truth report, anything else as it came; then the
step's viewer records (/scene, /report). A message belongs to the step it names (its
``step`` field); one without (garbage), for a step already written or for one more than
LEAD steps ahead goes to the step in progress. A step is written once the world has ended it
and its report, and every planned agent's pose and waypoint (and, estimating, its
measurement, the estimates and the truth report), are in (zenoh does not order messages from
different processes), or when the next step ends, whichever comes first. So the in-process run
(swarm sim) and the distributed lockstep run write the same log, message for message.

``WallLog`` (realtime): every message as it arrives, at the wall clock.

Both keep one copy of a re-send that changes nothing (the same bytes again on a key: the
lockstep heartbeats, the world's re-sent state). Thread-safe; ``add`` is a bus callback
and never raises for bad bytes.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import defaultdict
from typing import Callable

import msgpack

from swarm import protocol as P
from worldsim.recorder import Recorder

log = logging.getLogger(__name__)

Extras = Callable[[int], None]  # records a step's viewer messages at the given log time
_RANK = {P.Clock: 0, P.TargetStates: 1, P.AgentPose: 2, P.Measurement: 3, P.Waypoint: 4,
         P.TargetEstimates: 5, P.StepReport: 6, P.TruthReport: 7}
_BY_AGENT = (P.AgentPose, P.Measurement, P.Waypoint)
_OTHER = len(_RANK)


class _Resends:
    """The last bytes seen on every key: a message equal to them is a re-send."""

    def __init__(self) -> None:
        self._last: dict[str, bytes] = {}

    def is_new(self, key: str, data: bytes) -> bool:
        if self._last.get(key) == data:
            return False
        self._last[key] = data
        return True


DONE = "#done"  # marks the done clock among the keys a step has seen
# How far ahead of the step in progress a message may name its own step (further: garbage, logged
# in the step in progress, so a bogus step number is not held until the run reaches it). In
# lockstep, pose(k + 2) needs waypoint(k + 1), hence the world's state(k + 1), which the world
# publishes after report(k) and before it calls end_step(k) (worldsim.node: recording is off the
# next step's path); end_step(k - 1) came before, so the step in progress is at least k - 1: 3
# ahead. With 1, a leader's failover under load put two agents' pose(7) into step 5 (session 19).
LEAD = 3


def _step_of(data: bytes) -> tuple[int | None, bool]:
    """The ``step`` field of a msgpack map (None: not a map, no step, not msgpack) and
    whether it is a done clock (``done`` true)."""
    try:
        value = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception:  # noqa: BLE001 - garbage on the bus is logged as it is, never raised
        return None, False
    if not isinstance(value, dict):
        return None, False
    step = value.get("step")
    ok = isinstance(step, int) and not isinstance(step, bool) and step >= 0
    return (step if ok else None), value.get("done") is True


def _order(key: str) -> tuple[int, int]:
    """Where a message on ``key`` goes within its step: (type rank, agent id)."""
    kind = P.message_type_for_key(key)
    if kind is None:
        return _OTHER, -1
    agent = P.parse_agent_id(key) if kind in _BY_AGENT else -1
    return _RANK[kind], agent


class _Step:
    def __init__(self) -> None:
        self.messages: list[tuple[int, int, int, str, bytes]] = []  # rank, agent, seq, key, data
        self.named: set[str] = set()  # keys with a message naming this step
        self.expected: frozenset[str] | None = None  # known once the world ended the step
        self.extras: Extras | None = None


class StepLog:
    """sim and lockstep: step k at start_ns + k * dt_ns, in the order of a step (module doc)."""

    def __init__(self, recorder: Recorder, run: str, start_ns: int, dt_ns: int, estimating: bool = False) -> None:
        self.recorder, self.run, self.start_ns, self.dt_ns = recorder, run, start_ns, dt_ns
        self.estimating = estimating
        self._lock = threading.Condition()
        self._resends = _Resends()
        self._steps: defaultdict[int, _Step] = defaultdict(_Step)
        self._open = 0  # the step in progress: the lowest step not yet written
        self._seq = 0

    def add(self, key: str, data: bytes) -> None:
        """One bus message as received (a bus callback)."""
        with self._lock:
            if not self._resends.is_new(key, data):
                return
            named, done = _step_of(data)
            step = named if named is not None and self._open <= named <= self._open + LEAD \
                else self._open
            entry = self._steps[step]
            entry.messages.append((*_order(key), self._seq, key, data))
            self._seq += 1
            if named == step:
                entry.named.add(key + DONE if done else key)
            self._write_ready()
            self._lock.notify_all()

    def end_step(self, k: int, agents: tuple[int, ...], extras: Extras | None = None,
                 report: bool = True) -> None:
        """The world ended step k: it is written once the report and every agent's pose
        and waypoint are in (``report`` False: the run's last step, the final poses and the
        done clock); every earlier step is written now."""
        keys = {P.pose_key(self.run, i) for i in agents}
        if not report:
            keys.add(P.clock_key(self.run) + DONE)
        else:
            keys |= {P.waypoint_key(self.run, i) for i in agents} | {P.report_key(self.run)}
            if self.estimating:
                keys |= {P.measurement_key(self.run, i) for i in agents}
                keys |= {P.estimates_key(self.run), P.truth_key(self.run)}
        with self._lock:
            if k < self._open:  # written already (cannot happen in step order): extras only
                if extras is not None:
                    extras(self.start_ns + k * self.dt_ns)
                return
            entry = self._steps[k]
            entry.expected, entry.extras = frozenset(keys), extras
            while self._open < k:
                self._write(self._open)
            self._write_ready()

    def wait_poses(self, k: int, agents: tuple[int, ...], timeout_s: float) -> bool:
        """Block until every agent's pose naming step k is in (estimating: and its measurement
        of the final targets) and every earlier step is written (False after the timeout).
        The earlier steps too: the world ends step k - 1 on its own subscription's report, and
        the log's copy of that report may come later (zenoh orders neither subscription after
        the other); a run that ended at the poses alone wrote step k - 1 without its report,
        which then went to the last step."""
        keys = {P.pose_key(self.run, i) for i in agents}
        if self.estimating:
            keys |= {P.measurement_key(self.run, i) for i in agents}

        def arrived() -> bool:
            entry = self._steps.get(k)
            return self._open > k or (self._open == k and entry is not None and keys <= entry.named)
        with self._lock:
            return self._lock.wait_for(arrived, timeout_s)

    def close(self) -> None:
        """Write every step still open (the run ended or was stopped)."""
        with self._lock:
            while self._steps:
                self._write(self._open)

    def _write_ready(self) -> None:
        entry = self._steps.get(self._open)
        while entry is not None and entry.expected is not None and entry.expected <= entry.named:
            self._write(self._open)
            entry = self._steps.get(self._open)

    def _write(self, k: int) -> None:
        entry = self._steps.pop(k, None) or _Step()
        t_ns = self.start_ns + k * self.dt_ns
        for _rank, _agent, _seq, key, data in sorted(entry.messages):
            self.recorder.record_raw(key, data, t_ns)
        if entry.extras is not None:
            entry.extras(t_ns)
        self.recorder.flush()
        self._open = k + 1
        self._lock.notify_all()


class WallLog:
    """realtime: every message as it arrives, at the wall clock (module doc)."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder
        self._lock = threading.Lock()
        self._resends = _Resends()

    def add(self, key: str, data: bytes) -> None:
        with self._lock:
            if self._resends.is_new(key, data):
                self.recorder.record_raw(key, data, time.time_ns())

    def end_step(self, k: int, agents: tuple[int, ...], extras: Extras | None = None,
                 report: bool = True) -> None:
        if extras is not None:
            with self._lock:  # the log's time taken in order with the bus messages' (log check)
                extras(time.time_ns())
        self.recorder.flush()

    def wait_poses(self, k: int, agents: tuple[int, ...], timeout_s: float) -> bool:
        return True

    def close(self) -> None:
        pass
