"""The coordinator node: gathers the snapshot of step k, plans, publishes waypoints and
the step report (DESIGN §2), on any swarm.bus.Bus. Thin: the planning is
coordinator.stepper.RunPlanner. ``swarm sim`` drives it on the in-process bus, the
coordinator process (swarm.run.roles) on zenoh: the same class, the same messages.

lockstep: step k is planned once every live agent's pose(k) and targets(k) are in.
realtime: every dt of wall-clock time with the latest data; its age goes in the report.
  Poses come through one one-slot ring per agent (Bus.latest), drained at the tick: an
  older pose is overwritten inside zenoh and never reaches Python, so a busy
  coordinator never works through a backlog (each pose decoded in a callback, 100 agents,
  was 10-25 % of a core and let the data age grow to seconds).
Membership is by liveliness: a lost agent is reported and planning goes on without it.
  lockstep: an agent planned for at the last step whose token vanished is waited for
  REJOIN_GRACE_S first (a router failover: its zenoh client is on another router within
  milliseconds, issue #17), and a waypoint it missed meanwhile is sent again when its
  heartbeat shows it is still at that step; so a lost router costs no step.

Estimation runs (the scenario has a [measurement] table, issue #15): the coordinator never
subscribes to the targets' true states. Step k starts with clock(k); it is planned once
every live agent's pose(k) and Measurement(k) are in; the measurements go to the filter
(coordinator.tracking.Tracker), the planner plans from its estimates, and the step's
TargetEstimates go out before the report. Realtime: the newest measurement of each agent
since the last tick (one ring per agent), like the poses.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from coordinator.stepper import RunPlanner, StepResult
from coordinator.tracking import Tracker
from swarm import protocol as P
from swarm import membership
from swarm.bus import Bus, Latest, close_all
from swarm.inbox import DropCounter
from swarm.kinematics import step_toward_all
from swarm.scenario import Scenario

log = logging.getLogger(__name__)
STOP_POLL_S = 0.05  # how often a wait looks at the stop event (SIGTERM / SIGINT)
FIRST_POSES_S = 2.0  # realtime: how long the first plan waits for a pose of every agent alive
REJOIN_GRACE_S = 0.5  # lockstep: a planned agent whose token vanished is waited for this long
RESEND_AFTER_S = 0.2  # lockstep: a heartbeat this long after its step's waypoint re-sends it


@dataclass
class _State:
    poses: dict[int, P.AgentPose]
    targets: P.TargetStates | None = None  # known targets: the step's truth; estimation: None
    clock: P.Clock | None = None  # estimation: the step's clock
    measurements: dict[int, P.Measurement] | None = None  # estimation: the newest per agent

    @property
    def frame(self) -> P.TargetStates | P.Clock | None:
        """What says step k has begun (its step and t_ns): targets(k), or clock(k) when estimating."""
        return self.clock if self.measurements is not None else self.targets


# ids, poses, the step's frame (targets(k) or clock(k)), the measurements (estimation) or None
Snapshot = tuple[tuple[int, ...], list[P.AgentPose], "P.TargetStates | P.Clock", "list[P.Measurement] | None"]


class CoordinatorNode:
    def __init__(self, bus: Bus, scenario: Scenario, run: str, mode: str, stop: threading.Event) -> None:
        self.bus, self.sc, self.run, self.mode, self.stop = bus, scenario, run, mode, stop
        self.planner = RunPlanner(scenario, time_limit_s=0.8 * scenario.dt if mode == "realtime" else None)
        self.drops = DropCounter()
        self.cond = threading.Condition()
        self.tracker = Tracker(scenario, self.drops) if scenario.estimating else None
        # the planner's input of each step, (positions, targets, covariances, target_ids), kept
        # when a list is given here (`swarm bench --scenario` times the steps of a run on them)
        self.inputs: list | None = None
        self.state = _State(poses={}, measurements={} if self.tracker else None)
        self.ever_alive: set[int] = set()
        self.alive_now: set[int] = set()
        self.sent: dict[int, tuple[int, np.ndarray]] = {}  # realtime: last waypoint per agent
        cov = self.planner.config.coverage  # k-coverage cannot be planned for fewer than k agents
        self.min_team = max(cov.k_per_target(scenario.n_targets)) if cov is not None else 1
        self._waiting_logged = False
        self.last_planned: frozenset[int] = frozenset()
        self.gone_at: dict[int, float] = {}  # when each agent's token last vanished (monotonic)
        self.last_sent: dict[int, tuple[int, bytes, float]] = {}  # lockstep: (step, waypoint, when)
        self.waypoint_pubs = {i: bus.publisher(P.waypoint_key(run, i)) for i in range(scenario.n_agents)}
        # reliable: the launcher and the recorder count reports; one must never be dropped.
        self.report_pub = bus.publisher(P.report_key(run), reliable=True)
        self.rings: dict[int, Latest] = {}
        self.sensor_rings: dict[int, Latest] = {}
        if self.tracker is None:
            self.subs = [bus.subscribe(P.targets_key(run), self._on_targets)]
        else:  # the truth is never subscribed to: the clock, and the agents' measurements
            self.estimates_pub = bus.publisher(P.estimates_key(run), reliable=True)
            self.subs = [bus.subscribe(P.clock_key(run), self._on_clock)]
            if mode == "realtime":
                self.sensor_rings = {i: bus.latest(P.measurement_key(run, i)) for i in range(scenario.n_agents)}
            else:
                self.subs.append(bus.subscribe(P.all_agents_key(run, "measurement"), self._on_measurement))
        if mode == "realtime":
            self.rings = {i: bus.latest(P.pose_key(run, i)) for i in range(scenario.n_agents)}
        else:
            self.subs.append(bus.subscribe(P.all_poses_key(run), self._on_pose))
        self.watcher = membership.AliveWatcher(bus, run, "agent", on_gone=self._on_gone)
        self.token = membership.declare_alive(bus, run, "coordinator", 0)

    # -- inputs (bus threads) ------------------------------------------------------------
    def _on_pose(self, key: str, data: bytes) -> None:
        msg = self._checked_pose(key, data)
        if msg is None:
            return
        with self.cond:
            reason = self._reject(self.state.poses.get(msg.agent_id), msg)
            if reason == "heartbeat":
                self._resend_missed(msg)
                return
            if reason:
                self.drops.drop(reason, f"agent {msg.agent_id} step {msg.step}")
                return
            self.state.poses[msg.agent_id] = msg
            self.cond.notify_all()

    def _from_agent(self, key: str, data: bytes, kind: type, what: str):
        """The message of type ``kind`` in ``data`` if it decodes and comes from an agent of the
        scenario on that agent's own key, else None (counted)."""
        msg = self.drops.decode(data, kind)
        if msg is None:
            return None
        if msg.agent_id >= self.sc.n_agents or _key_agent(key) != msg.agent_id:
            self.drops.drop("unknown_agent", f"{what} of agent {msg.agent_id} on {key}")
            return None
        return msg

    def _checked_pose(self, key: str, data: bytes) -> P.AgentPose | None:
        """The pose in ``data`` if it decodes and fits the scenario, else None (counted)."""
        msg = self._from_agent(key, data, P.AgentPose, "pose")
        if msg is None:
            return None
        if len(msg.position) != self.sc.dim:
            self.drops.drop("bad_dim", f"agent {msg.agent_id}: {len(msg.position)}-D position")
            return None
        return msg

    def _drain_rings(self) -> None:
        """realtime: take the newest pose of every agent that sent one since the last tick."""
        fresh = {}
        for i, ring in self.rings.items():
            sample = ring.take()
            if sample is not None and (msg := self._checked_pose(*sample)) is not None:
                fresh[i] = msg
        with self.cond:
            for i, msg in fresh.items():
                if not self._reject(self.state.poses.get(i), msg):
                    self.state.poses[i] = msg

    def _reject(self, old: P.AgentPose | None, new: P.AgentPose) -> str:
        """Why a pose is not taken ('' if it is): an older step, or in lockstep a second,
        different pose for a step already in (the first one of a step stands)."""
        if old is None or new.step > old.step:
            return ""
        if new.step < old.step:
            return "stale_step"
        if self.mode == "realtime":
            return ""
        return "heartbeat" if new.position == old.position else "conflicting_duplicate"

    def _on_targets(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.TargetStates)
        if msg is None:
            return
        if len(msg.positions) != self.sc.n_targets or any(len(p) != self.sc.dim for p in msg.positions):
            self.drops.drop("bad_shape", "targets of the wrong shape")
            return
        with self.cond:
            self.state.targets = msg
            self.cond.notify_all()

    def _on_clock(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.Clock)
        if msg is None or msg.done:
            return
        with self.cond:
            if self.state.clock is None or msg.step >= self.state.clock.step:
                self.state.clock = msg
                self.cond.notify_all()

    def _checked_measurement(self, key: str, data: bytes) -> P.Measurement | None:
        return self._from_agent(key, data, P.Measurement, "measurement")

    def _on_measurement(self, key: str, data: bytes) -> None:
        msg = self._checked_measurement(key, data)
        if msg is None:
            return
        with self.cond:
            old = self.state.measurements.get(msg.agent_id)
            if old is None or msg.step > old.step:
                self.state.measurements[msg.agent_id] = msg
                self.cond.notify_all()

    def _resend_missed(self, pose: P.AgentPose) -> None:
        """lockstep, a heartbeat of pose(k) after waypoint(k) went out: the agent missed it (it
        was changing routers); the same bytes again, at most every RESEND_AFTER_S."""
        sent = self.last_sent.get(pose.agent_id)
        now = time.monotonic()
        if sent is not None and sent[0] == pose.step and now - sent[2] > RESEND_AFTER_S:
            self.waypoint_pubs[pose.agent_id].put(sent[1])
            self.last_sent[pose.agent_id] = (sent[0], sent[1], now)

    def _on_gone(self, member) -> None:
        log.warning("agent %s lost", member)
        with self.cond:
            if isinstance(member, int):
                self.gone_at[member] = time.monotonic()
            self.cond.notify_all()

    # -- the loop ----------------------------------------------------------------------
    def live_agents(self) -> tuple[int, ...]:
        alive = {a for a in self.watcher.alive() if isinstance(a, int) and a < self.sc.n_agents}
        self.ever_alive |= alive
        if self.mode == "lockstep":  # REJOIN_GRACE_S: vanished a moment ago, maybe failing over
            now = time.monotonic()
            alive |= {a for a in self.last_planned
                      if a in self.gone_at and now - self.gone_at[a] < REJOIN_GRACE_S}
        return tuple(sorted(alive))

    def wait_for_team(self, timeout_s: float) -> bool:
        """Wait until every agent of the scenario is alive (or the timeout, then go on; or the
        stop event: a SIGTERM while waiting ends the wait at once)."""
        def full(alive) -> bool:
            return len({a for a in alive if isinstance(a, int)}) >= self.sc.n_agents

        deadline = time.monotonic() + timeout_s
        while not self.stop.is_set():
            left = deadline - time.monotonic()
            if self.watcher.wait_for(full, max(min(left, STOP_POLL_S), 0.0)):
                return True
            if left <= STOP_POLL_S:
                return False
        return False

    def ready_snapshot(self, k: int) -> Snapshot | None:
        """lockstep: targets(k) (estimation: clock(k)) and pose(k) of every live agent (and its
        measurement of step k), if all are in (else None)."""
        with self.cond:
            ids = self.live_agents()
            t = self.state.frame
            poses = [self.state.poses.get(i) for i in ids]
            if not (self._team_ok(ids) and t is not None and t.step == k
                    and all(self._ready(i, p, k) for i, p in zip(ids, poses))):
                return None
            if self.tracker is None:
                return ids, poses, t, None
            ms = [self.state.measurements.get(i) for i in ids]
            if all(m is not None and m.step == p.step for m, p in zip(ms, poses)):
                return ids, poses, t, ms
        return None

    def snapshot_lockstep(self, k: int) -> Snapshot | None:
        """Block until ready_snapshot(k) holds (None if stopped)."""
        with self.cond:
            while not self.stop.is_set():
                snap = self.ready_snapshot(k)
                if snap is not None:
                    return snap
                self.cond.wait(0.05)
        return None

    def _team_ok(self, ids: tuple[int, ...]) -> bool:
        """Enough agents to plan for: one, or k for k-coverage (else wait, said once)."""
        if len(ids) >= self.min_team:
            self._waiting_logged = False
            return True
        if ids and not self._waiting_logged:
            log.warning("%d live agent(s) with a pose, k-coverage needs %d: waiting for more",
                        len(ids), self.min_team)
            self._waiting_logged = True
        return False

    def _ready(self, agent_id: int, pose: P.AgentPose | None, k: int) -> bool:
        """pose(k) is in; an agent that (re)joined since the last step counts with any pose."""
        if pose is None:
            return False
        return pose.step == k or agent_id not in self.last_planned

    def first_step(self, timeout_s: float) -> int:
        """lockstep: the world's current step (0 for a new run, later for a restarted coordinator)."""
        deadline = time.monotonic() + timeout_s
        with self.cond:  # the stop event does not notify the condition: poll it
            while self.state.frame is None and not self.stop.is_set() and time.monotonic() < deadline:
                self.cond.wait(STOP_POLL_S)
            return 0 if self.state.frame is None else self.state.frame.step

    def snapshot_realtime(self) -> Snapshot | None:
        self._drain_rings()
        fresh = []  # estimation: the newest measurement of each agent since the last tick
        for i, ring in self.sensor_rings.items():
            sample = ring.take()
            if sample is not None and (msg := self._checked_measurement(*sample)) is not None:
                fresh.append(msg)
        with self.cond:
            self.alive_now = set(self.live_agents())
            ids = tuple(i for i in sorted(self.alive_now) if i in self.state.poses)
            if not self._team_ok(ids) or self.state.frame is None:
                return None
            ms = None if self.tracker is None else sorted(fresh, key=lambda m: m.agent_id)
            return ids, [self.state.poses[i] for i in ids], self.state.frame, ms

    def predicted(self, poses: list[P.AgentPose], now_ns: int) -> np.ndarray:
        """realtime: where each agent is at ``now_ns``, from its last pose and the waypoint it
        was heading to then (the agent's own kinematics: straight at full speed, stopping on
        it), i.e. latency compensation. A pose whose waypoint is not the last one sent to that
        agent (none yet, holding, a restart) is taken as it is."""
        positions = np.array([p.position for p in poses], dtype=float)
        rows, goals, reach = [], [], []
        for row, p in enumerate(poses):
            sent = self.sent.get(p.agent_id)
            if sent is not None and sent[0] == p.waypoint_step:
                elapsed = min(max(now_ns - p.t_ns, 0) / 1e9, 2.0 * self.sc.dt)
                rows.append(row)
                goals.append(sent[1])
                reach.append(p.speed * elapsed)
        if rows:
            positions[rows] = step_toward_all(positions[rows], np.array(goals), np.array(reach))
        return positions

    def step(self, k: int, snap: Snapshot) -> StepResult:
        """Plan step k from ``snap``; publish one waypoint per agent, then the report."""
        ids, poses, frame, measurements = snap
        if self.mode == "realtime":
            positions = self.predicted(poses, time.time_ns())
        else:
            positions = np.array([p.position for p in poses], dtype=float)
        # lost: seen alive once, gone now (an agent alive but without a pose yet is not lost)
        alive = self.alive_now if self.mode == "realtime" else set(ids)
        lost = tuple(sorted(self.ever_alive - alive))
        age = None
        if self.mode == "realtime":
            age = max(0.0, (time.time_ns() - min(p.t_ns for p in poses)) / 1e6)
        t_ns = frame.t_ns if self.mode == "lockstep" else time.time_ns()
        covariances, target_ids = None, None
        if self.tracker is None:
            targets = np.array(frame.positions, dtype=float)
        else:
            if self.mode == "lockstep":
                self.tracker.update(frame.t_ns, measurements)
            elif measurements:  # realtime: at the time of the newest state measured
                self.tracker.update(max(m.t_ns for m in measurements), measurements)
            tracked, targets, covariances = self.tracker.plan_inputs()
            target_ids = tuple(int(j) for j in tracked)
        if self.inputs is not None:
            self.inputs.append((positions.copy(), np.array(targets, dtype=float), covariances, target_ids))
        if len(targets):
            res = self.planner.plan(k, t_ns, ids, positions, targets, covariances=covariances,
                                    target_ids=target_ids, lost=lost, data_age_ms=age,
                                    dropped=self.drops.snapshot())
        else:  # estimation: no target has had its first fix yet
            res = self.planner.hold(k, t_ns, ids, positions, "no_estimates", lost=lost, data_age_ms=age,
                                    dropped=self.drops.snapshot())
        hold = res.plan.status.startswith("hold")
        sent_at = time.monotonic()
        for i, data in zip(ids, P.encode_waypoints(k, t_ns, ids, res.waypoints, hold)):
            self.waypoint_pubs[i].put(data)
            if self.mode == "lockstep":
                with self.cond:
                    self.last_sent[i] = (k, data, sent_at)
        if self.mode == "realtime":
            self.sent.update((i, (k, wp)) for i, wp in zip(ids, res.waypoints))
        if self.tracker is not None:  # before the report: the world-sim ends the step on it
            self.estimates_pub.put(self.tracker.message(k, t_ns).encode())
        self.report_pub.put(res.report.encode())
        self.last_planned = frozenset(ids)
        return res

    def run_steps(self, steps: int, start: int = 0) -> int:
        dt = self.sc.dt
        next_tick = time.monotonic()
        for k in range(start, steps):
            if self.mode == "lockstep":
                snap = self.snapshot_lockstep(k)
            else:
                next_tick += dt
                snap = None
                first_by = time.monotonic() + FIRST_POSES_S if k == start else 0.0
                while not self.stop.is_set():
                    snap = self.snapshot_realtime()
                    # the first plan waits (a little) for a pose of every agent alive
                    if snap is not None and (len(snap[0]) >= len(self.alive_now) or time.monotonic() > first_by):
                        break
                    snap = None
                    self.stop.wait(0.01)
                next_tick = max(next_tick, time.monotonic())
            if snap is None:
                return k
            self.step(k, snap)
            if self.mode == "realtime":
                self.stop.wait(max(0.0, next_tick - time.monotonic()))
        return steps

    def close(self) -> None:
        close_all((*self.subs, *self.rings.values(), *self.sensor_rings.values(), *self.waypoint_pubs.values(),
                   self.report_pub, *([self.estimates_pub] if self.tracker is not None else [])))
        self.watcher.close()
        self.token.close()


def _key_agent(key: str) -> int | None:
    try:
        return P.parse_agent_id(key)
    except (P.ProtocolError, ValueError):
        return None
