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

import dataclasses
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass

import numpy as np

from coordinator.leader import START_SETTLE_S, STALL_S, Leadership, LeaderWatch, NotLeader, try_lead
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
RESYNC_STEPS = 3  # a lockstep standby this many steps behind the world gives up the step it waits for
LEADERLESS_S = 3.0  # a standby that never saw a leader token claims the lead after this without reports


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
    def __init__(self, bus: Bus, scenario: Scenario, run: str, mode: str, stop: threading.Event,
                 *, name: str = "coordinator", elect: bool = False, standby: bool = False,
                 stall_s: float = STALL_S) -> None:
        """``elect``: take part in the run's leader election (coordinator.leader; the
        coordinator process does, ``swarm sim``'s single coordinator does not); ``standby``:
        if another coordinator leads, shadow it (``stand_by``) instead of leaving; ``stall_s``:
        a leader frozen this long steps down (about half the zenoh lease)."""
        self.stall_s = stall_s
        self.bus, self.sc, self.run, self.mode, self.stop = bus, scenario, run, mode, stop
        self.name = P.StepReport(0, 0, "x", coordinator=name).coordinator  # validates the name
        self.leadership: Leadership | None = None
        self.takeover_from: float | None = None  # monotonic time the old leader was lost
        self.standing_by = standby
        # lockstep standby: step k's snapshot, kept the moment it is complete (bus threads)
        self.capture_k: int | None = -1 if standby and mode == "lockstep" else None
        self.captured: dict[int, Snapshot] = {}
        self.inbox: dict[int, _State] = {}  # the inputs by step, while capturing (_inbox)
        self._captured_ids: frozenset[int] | None = None
        self.team_ready = False
        self.leader_reports: dict[int, P.StepReport] = {}
        self.shadow_k = 0  # lockstep standby: the step its shadow is at
        self.last_report_s = time.monotonic()  # the latest step report on the bus
        self.diverged = 0  # lockstep standby: steps whose shadow plan differs from the leader's
        self.die_at: tuple[int, int] | None = None  # fault injection (_fault_point)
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
        # lockstep: a waypoint dropped under congestion is a step missing from the log that equals
        # sim's, so they block; realtime keeps zenoh's drop: a blocked put towards a cut-off host
        # would hold up every other agent's waypoint (docs/runtime.md, faults over several hosts)
        self.waypoint_pubs = {i: bus.publisher(P.waypoint_key(run, i), reliable=mode == "lockstep")
                              for i in range(scenario.n_agents)}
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
        self.watch: LeaderWatch | None = None
        self.wp_rings: dict[int, Latest] = {}
        if elect:
            # who is there: alive/coordinator/{name} (the leader also holds leader-{epoch})
            self.name_token = membership.declare_alive(bus, run, "coordinator", self.name)
            self.watch = LeaderWatch(bus, run, on_change=self._notify)
            self.subs.append(bus.subscribe(P.report_key(run), self._on_leader_report))
            if standby and mode == "realtime":  # the leader's waypoints, newest per agent
                self.wp_rings = {i: bus.latest(P.waypoint_key(run, i)) for i in range(scenario.n_agents)}

    # -- inputs (bus threads) ------------------------------------------------------------
    def _on_pose(self, key: str, data: bytes) -> None:
        msg = self._checked_pose(key, data)
        if msg is None:
            return
        with self.cond:
            if self.capture_k is not None:
                self._inbox(msg.step).poses.setdefault(msg.agent_id, msg)
            reason = self._reject(self.state.poses.get(msg.agent_id), msg)
            if reason == "heartbeat":
                self._resend_missed(msg)
                return
            if reason:
                self.drops.drop(reason, f"agent {msg.agent_id} step {msg.step}")
                return
            self.state.poses[msg.agent_id] = msg
            self._capture()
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
            if self.capture_k is not None and self._inbox(msg.step).targets is None:
                self._inbox(msg.step).targets = msg
            self._capture()
            self.cond.notify_all()

    def _on_clock(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.Clock)
        if msg is None or msg.done:
            return
        with self.cond:
            if self.capture_k is not None and self._inbox(msg.step).clock is None:
                self._inbox(msg.step).clock = msg
            if self.state.clock is None or msg.step >= self.state.clock.step:
                self.state.clock = msg
                self._capture()
                self.cond.notify_all()

    def _checked_measurement(self, key: str, data: bytes) -> P.Measurement | None:
        return self._from_agent(key, data, P.Measurement, "measurement")

    def _on_measurement(self, key: str, data: bytes) -> None:
        msg = self._checked_measurement(key, data)
        if msg is None:
            return
        with self.cond:
            if self.capture_k is not None:
                self._inbox(msg.step).measurements.setdefault(msg.agent_id, msg)
            old = self.state.measurements.get(msg.agent_id)
            if old is None or msg.step > old.step:
                self.state.measurements[msg.agent_id] = msg
            self._capture()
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
        self._notify()

    def _notify(self) -> None:
        with self.cond:
            self.cond.notify_all()

    def _on_leader_report(self, _key: str, data: bytes) -> None:
        """A step report on the bus (the leader's; this one's own once it leads): the
        standby's view of the steps done, the epochs, and in realtime the waypoints sent."""
        msg = self.drops.decode(data, P.StepReport)
        if msg is None:
            return
        self.watch.saw_epoch(msg.epoch)
        with self.cond:
            self.last_report_s = time.monotonic()
            self.leader_reports.setdefault(msg.step, msg)
            # kept from the step the shadow is at (lockstep) or the last three (realtime)
            keep = self.shadow_k if self.mode == "lockstep" else msg.step - 2
            for k in [k for k in self.leader_reports if k < keep]:
                del self.leader_reports[k]
            if self.standing_by and self.mode == "realtime":
                self.sent.update((i, (msg.step, np.array(w))) for i, w in zip(msg.agents, msg.waypoints))
            self.cond.notify_all()

    def _capture(self) -> None:
        """Lockstep standby (holding self.cond): keep step k's snapshot the moment its last
        input is in, then look out for step k + 1. The leader's step k + 1 may start (the
        world's targets(k + 1) replacing targets(k)) before this standby has planned step k,
        so the snapshot is taken here, on the bus thread, not when the loop gets to it."""
        if self.capture_k is None:
            return
        frame = self.state.frame
        if frame is None:
            return
        if self.capture_k < 0:  # from the first step seen
            self.capture_k = frame.step
        elif frame.step >= self.capture_k + RESYNC_STEPS:  # inputs missed (it hung, or lost its link)
            log.warning("standby: the run is at step %d, step %d was never complete here: shadowing "
                        "from step %d (its plans may differ from the leader's now)",
                        frame.step, self.capture_k, frame.step)
            self.capture_k = frame.step
        while (box := self.inbox.get(self.capture_k)) is not None and (
                snap := self.ready_snapshot(self.capture_k, self._captured_ids, box)) is not None:
            if not self.team_ready and len(snap[0]) < self.sc.n_agents:
                break  # before its own team wait ends, only a whole team's step is the leader's
            self.captured[self.capture_k] = snap
            self._captured_ids = frozenset(snap[0])
            self.capture_k += 1
        for old in [j for j in self.inbox if j < self.capture_k]:
            del self.inbox[old]

    def _inbox(self, k: int) -> _State:
        """A lockstep standby's inputs of step k, kept by step: zenoh orders the messages of
        one sender, not of two, so under load an agent's measurement of step k can come after
        the world's clock of step k + 1 (seen: 1 run in 6 of the estimation failover test)."""
        box = self.inbox.get(k)
        if box is None:
            box = self.inbox[k] = _State(poses={}, measurements={} if self.tracker else None)
        return box

    # -- the loop ----------------------------------------------------------------------
    def live_agents(self) -> tuple[int, ...]:
        alive = {a for a in self.watcher.alive() if isinstance(a, int) and a < self.sc.n_agents}
        self.ever_alive |= alive
        if self.mode == "lockstep":  # REJOIN_GRACE_S: vanished a moment ago, maybe failing over
            now = time.monotonic()
            alive |= {a for a, t in self.gone_at.items()  # only agents that vanished: not O(team) per wake
                      if now - t < REJOIN_GRACE_S and a in self.last_planned}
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

    def ready_snapshot(self, k: int, planned: frozenset[int] | None = None,
                       state: _State | None = None) -> Snapshot | None:
        """lockstep: targets(k) (estimation: clock(k)) and pose(k) of every live agent (and its
        measurement of step k), if all are in (else None). ``planned``: the agents planned at
        step k - 1 (default: the last step this node planned); ``state``: the inputs to look
        in (default: the newest of each; a standby's capture: those of step k)."""
        planned = self.last_planned if planned is None else planned
        st = self.state if state is None else state
        with self.cond:
            ids = self.live_agents()
            t = st.frame
            poses = [st.poses.get(i) or (self.state.poses.get(i) if i not in planned else None) for i in ids]
            if not (self._team_ok(ids) and t is not None and t.step == k
                    and all(self._ready(i, p, k, planned) for i, p in zip(ids, poses))):
                return None
            if self.tracker is None:
                return ids, poses, t, None
            ms = [st.measurements.get(i) for i in ids]
            if all(m is not None and m.step == p.step for m, p in zip(ms, poses)):
                return ids, poses, t, ms
        return None

    def snapshot_lockstep(self, k: int) -> Snapshot | None:
        """Block until ready_snapshot(k) holds, or a standby's capture has step k (None if
        stopped). A leader that sees a later epoch meanwhile raises NotLeader."""
        with self.cond:
            while not self.stop.is_set():
                snap = self.captured.pop(k, None) or (None if self.capture_k is not None
                                                      else self.ready_snapshot(k))
                if snap is not None:
                    for old in [j for j in self.captured if j < k]:
                        del self.captured[old]
                    return snap
                self._check_deposed(k)
                self.cond.wait(0.05)
        return None

    def _check_deposed(self, k: int | None = None) -> None:
        """An elected leader leaves (NotLeader) when a later epoch's token is there, when it
        was frozen past most of the lease (coordinator.leader.STALL_S), or in lockstep when
        the world is past the step k it waits for (another coordinator reported step k)."""
        lead = self.leadership
        if lead is None:
            return
        why = ""
        if self.watch is not None and self.watch.max_epoch > lead.epoch:
            why = f"epoch {self.watch.max_epoch} leads"
        elif lead.frozen_s() >= lead.stall_s:
            why = f"this process was frozen for {lead.frozen_s():.1f} s"
        elif k is not None and self.state.frame is not None and self.state.frame.step > k:
            why = f"the world is at step {self.state.frame.step}, past step {k}"
        if why:
            raise NotLeader(f"lost the lead of run {self.run!r} (epoch {lead.epoch}): {why}; leaving")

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

    def _ready(self, agent_id: int, pose: P.AgentPose | None, k: int, planned: frozenset[int]) -> bool:
        """pose(k) is in; an agent that (re)joined since the last step counts with any pose."""
        if pose is None:
            return False
        return pose.step == k or agent_id not in planned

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
        return self.publish(self.plan(k, snap))

    def plan(self, k: int, snap: Snapshot) -> StepResult:
        """Plan step k from ``snap`` (the filter and the planner move on), publish nothing:
        what a lockstep standby does every step (its shadow plan), and the leader before
        ``publish``."""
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
        if self.mode == "realtime":
            self.sent.update((i, (k, wp)) for i, wp in zip(ids, res.waypoints))
        self.last_planned = frozenset(ids)
        return res

    def publish(self, res: StepResult) -> StepResult:
        """Publish a planned step: one waypoint per agent, (estimating) the estimates, then the
        report, naming this coordinator, its epoch and (first step after a takeover) the
        takeover time. An elected leader first checks with the router that it still leads
        (coordinator.leader): a deposed one publishes nothing and raises NotLeader."""
        if self.leadership is not None and not self.leadership.still_leader():
            raise NotLeader(f"no longer the leader of run {self.run!r} (epoch {self.leadership.epoch}) "
                            f"at step {res.report.step}: publishing nothing, leaving")
        r = res.report
        takeover_ms = None
        if self.takeover_from is not None:
            takeover_ms = max(0.0, (time.monotonic() - self.takeover_from) * 1e3)
            self.takeover_from = None
        epoch = self.leadership.epoch if self.leadership is not None else 1
        report = dataclasses.replace(r, coordinator=self.name, epoch=epoch, takeover_ms=takeover_ms)
        hold = res.plan.status.startswith("hold")
        sent_at, sent = time.monotonic(), {}
        for n, (i, data) in enumerate(zip(r.agents, P.encode_waypoints(r.step, r.t_ns, r.agents, res.waypoints,
                                                                      hold))):
            self._fault_point(r.step, n)
            self.waypoint_pubs[i].put(data)
            sent[i] = (r.step, data, sent_at)
        if self.mode == "lockstep":  # re-sent to an agent that missed it (_resend_missed); one lock a step
            with self.cond:
                self.last_sent.update(sent)
        self._fault_point(r.step, len(r.agents))
        if self.tracker is not None:  # before the report: the world-sim ends the step on it
            self.estimates_pub.put(self.tracker.message(r.step, r.t_ns).encode())
        self.report_pub.put(report.encode())
        if takeover_ms is not None:
            log.warning("%s took over run %r at step %d (epoch %d), %.0f ms after the leader was lost",
                        self.name, self.run, r.step, epoch, takeover_ms)
        return dataclasses.replace(res, report=report)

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
            self._check_deposed()
            self.step(k, snap)
            if self.mode == "realtime":
                self.stop.wait(max(0.0, next_tick - time.monotonic()))
        return steps

    def _fault_point(self, step: int, sent: int) -> None:
        """Fault injection for the failover tests: with ``die_at = (k, n)`` this process
        SIGKILLs itself in step k once n of its waypoints are out (n = all of them: before the
        report), after a moment for zenoh to send them."""
        if self.die_at == (step, sent):
            time.sleep(0.3)
            os.kill(os.getpid(), signal.SIGKILL)

    # -- leadership (coordinator.leader) ---------------------------------------------------
    def try_lead(self) -> bool:
        """Lead the run if no leader is alive (the election at start); True if this leads."""
        self.leadership = try_lead(self.bus, self.run, self.watch, self.stall_s, START_SETTLE_S)
        if self.leadership is not None:
            self._lead()
        return self.leadership is not None

    def _lead(self) -> None:
        with self.cond:
            self.standing_by = False
            self.capture_k = None  # what was captured is planned from (snapshot_lockstep)
            self.inbox.clear()
        log.info("%s leads run %r (epoch %d)", self.name, self.run, self.leadership.epoch)

    def start_shadow(self) -> None:
        """Lockstep standby, once its team wait is over: capture steps of fewer agents too
        (planning the captured steps is the loop's: ``stand_by``)."""
        with self.cond:
            self.team_ready = True
            self._capture()

    def _take_over(self) -> bool:
        """The leader is gone: claim the next epoch; True if this coordinator now leads."""
        lost_at = self.watch.lost_at
        lead = try_lead(self.bus, self.run, self.watch, self.stall_s)  # asks the router first: none left?
        if lead is None:
            return False
        self.leadership, self.takeover_from = lead, (lost_at if lost_at is not None else time.monotonic())
        self._lead()
        return True

    def _wait_leader(self, k: int) -> str:
        """'report' once the leader's report(k) is in, 'lost' when no leader token is left,
        'stop' when stopped."""
        with self.cond:
            while not self.stop.is_set():
                if k in self.leader_reports:
                    return "report"
                if self._leader_lost():
                    return "lost"
                self.cond.wait(STOP_POLL_S)
        return "stop"

    def _leader_lost(self) -> bool:
        """No leader token alive, and this standby saw one vanish; or, never having seen one
        (the watch's history can be missed: zenoh's liveliness answers glitch, see
        coordinator.leader.CHECK_TRIES), no step report for LEADERLESS_S. (Going by the
        absence of a token alone made a standby take over from a live leader, 1 run in ~4.)"""
        if self.watch.leader_alive():
            return False
        return self.watch.lost_at is not None or time.monotonic() - self.last_report_s > LEADERLESS_S

    def _compare(self, k: int, res: StepResult) -> None:
        """Lockstep standby: the shadow plan of step k against the leader's (they are equal
        when the standby has shadowed every step); a difference is logged and counted."""
        theirs = self.leader_reports[k]
        same = theirs.agents == res.report.agents and np.allclose(
            np.array(theirs.waypoints, dtype=float).reshape(res.waypoints.shape), res.waypoints, rtol=0, atol=1e-9)
        if not same:
            self.diverged += 1
            log.warning("standby: the shadow plan of step %d differs from the leader's", k)

    def stand_by(self, steps: int, start: int) -> int:
        """Shadow the leader from step ``start``, take over when it is lost and plan the rest
        of the run; the steps done (as run_steps)."""
        k = self._shadow_lockstep(steps, start) if self.mode == "lockstep" else self._standby_realtime(steps)
        if k is None:
            return start
        return self.run_steps(steps, k)

    def _shadow_lockstep(self, steps: int, start: int) -> int | None:
        """Plan every step in the shadow; when the leader is lost before its report(k), take
        over and publish the shadow plan of step k (the leader's own, to the bit). The step
        to go on from, or None (stopped, or the run ended under the leader)."""
        self.start_shadow()
        with self.cond:
            k = self.shadow_k = min(self.captured, default=start)
        if k:
            log.warning("standby joined run %r at step %d: its plans follow the leader's only if it "
                        "shadowed every step", self.run, k)
        while k < steps:
            got_step = self._next_capture(k)
            if got_step is None:
                return None
            k, snap = got_step
            if k >= steps:  # the world's state after the last step: nothing to plan
                return None
            res = self.plan(k, snap)
            while (got := self._wait_leader(k)) == "lost" and not self._take_over():
                self.stop.wait(STOP_POLL_S)  # another standby won: its report(k) will come
            if got == "stop":
                return None
            if got == "lost":
                self.publish(res)
                return k + 1
            self._compare(k, res)
            k += 1
            with self.cond:
                self.shadow_k = k
        return None

    def _next_capture(self, k: int) -> tuple[int, Snapshot] | None:
        """Lockstep standby: the captured snapshot of step k, or of the first step after it
        that was (after a gap: see _capture); None if stopped."""
        with self.cond:
            while not self.stop.is_set():
                later = [j for j in self.captured if j >= k]
                if later:
                    j = min(later)
                    snap = self.captured.pop(j)
                    for old in [i for i in self.captured if i < j]:
                        del self.captured[old]
                    self.shadow_k = j
                    return j, snap
                self.cond.wait(STOP_POLL_S)
        return None

    def _standby_realtime(self, steps: int) -> int | None:
        """Realtime standby: no shadow plan (the planner would cost a second core's share; a
        realtime plan depends on when its inputs are drained, so it would not be the
        leader's anyway). On the leader's loss: take over after its last reported step; a
        step it published only partly gets a report of what went out."""
        self._warm_up()
        with self.cond:
            while not self.stop.is_set() and max(self.leader_reports, default=-1) < steps - 1:
                if self._leader_lost():
                    self.cond.release()
                    try:
                        won = self._take_over()
                    finally:
                        self.cond.acquire()
                    if won:
                        break
                self.cond.wait(STOP_POLL_S)
            else:
                return None
            start = max(self.leader_reports, default=-1) + 1
        if self._report_partial(start):
            start += 1
        return start

    def _warm_up(self) -> None:
        """Realtime standby: plan one step from the scenario's start and throw it away, so the
        first plan after a takeover is not a cold one (in a fresh process the first plan of
        fig6 takes ~280 ms, the next ones 4-12 ms; the planner's state after it is about a
        fresh planner's, and the leader's state is not known in realtime anyway)."""
        t0 = time.monotonic()
        targets = self.sc.initial_target_positions()
        covariances = np.tile(np.eye(self.sc.dim) * 1e-2, (len(targets), 1, 1)) if self.tracker else None
        try:
            self.planner.plan(0, 0, tuple(range(self.sc.n_agents)), self.sc.initial_agent_positions(), targets,
                              covariances=covariances)
        except Exception:  # noqa: BLE001 - a warm-up only: the takeover then plans cold
            log.exception("standby: the planner's warm-up failed")
        log.info("standby warmed up its planner in %.0f ms", (time.monotonic() - t0) * 1e3)

    def _report_partial(self, k: int) -> bool:
        """Realtime takeover: if the old leader sent waypoints of step k and no report (it
        died mid-step), publish a report of them (status "failover:partial", no guarantee
        measured) and return True: the new leader plans from step k + 1, so no agent gets a
        second plan for step k."""
        sent = {}
        for i, ring in self.wp_rings.items():
            sample = ring.take()
            msg = None if sample is None else self.drops.decode(sample[1], P.Waypoint)
            if msg is not None and msg.step == k and msg.agent_id == i:
                sent[i] = msg
        if not sent:
            return False
        ids = tuple(sorted(sent))
        rows = tuple(sent[i].position for i in ids)
        self.sent.update((i, (k, np.array(sent[i].position))) for i in ids)
        report = P.StepReport(step=k, t_ns=sent[ids[0]].t_ns, status="failover:partial", agents=ids,
                              waypoints=rows, coordinator=self.name, epoch=self.leadership.epoch,
                              dropped=self.drops.snapshot())
        self.report_pub.put(report.encode())
        log.warning("step %d: the old leader sent %d of its waypoints and no report; reported as "
                    "failover:partial", k, len(ids))
        return True

    def close(self) -> None:
        close_all((*self.subs, *self.rings.values(), *self.sensor_rings.values(), *self.waypoint_pubs.values(),
                   *self.wp_rings.values(), self.report_pub,
                   *([self.estimates_pub] if self.tracker is not None else [])))
        self.watcher.close()
        if self.watch is not None:
            self.watch.close()
            self.name_token.close()
        if self.leadership is not None:
            self.leadership.close()
        self.token.close()


def _key_agent(key: str) -> int | None:
    try:
        return P.parse_agent_id(key)
    except (P.ProtocolError, ValueError):
        return None
