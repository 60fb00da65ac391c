"""The world-sim node: owns time, moves the targets, records every message on the run's bus
(plus the viewer channels) to MCAP (DESIGN §2, §5), on any swarm.bus.Bus. ``swarm sim``
drives it on the in-process bus, the world-sim process (swarm.run.roles) on zenoh.

lockstep: declares the run-started token (protocol.run_start_key: start_ns, the time of
step 0) and publishes clock(k) and targets(k), stamped start_ns + k * dt_ns (a process
re-sends them until the coordinator answers); on report(k) it advances the targets given
the report's waypoints and publishes targets(k+1). The log is on the same clock
(worldsim.steplog.StepLog).
realtime: advances every dt of wall-clock time given the latest agent poses (one one-slot
ring per agent, drained at the tick, so poses are not decoded one by one as they come), and
gives up when the coordinator has been silent for ``timeout_s`` seconds. Wall-clock
stamps and log times (worldsim.steplog.WallLog).
Estimation runs (issue #15): step k also ends only once the coordinator's TargetEstimates(k)
are in; the world-sim then publishes its TruthReport(k) (worldsim.truth: coverage and the
estimates' errors measured on the truth) before it advances. When recording, the step's
/scene also shows the step's estimates and the agents' Measurements of the step (kept by
step until the scene of the step is recorded).
After the last step it declares the run-ended token (protocol.run_done_key), which ends
the agents, and publishes a clock with done = True.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from swarm import membership
from swarm import protocol as P
from swarm.bus import Bus, Latest, close_all
from swarm.inbox import DropCounter
from swarm.scenario import Scenario
from worldsim.recorder import Recorder
from worldsim.steplog import StepLog, WallLog
from worldsim.truth import truth_report
from worldsim.viewer import ViewerModel
from worldsim.world import World

log = logging.getLogger(__name__)
RESEND_S = 0.05
FINAL_POSES_S = 2.0  # lockstep: how long the last step's log waits for the final poses


class WorldNode:
    def __init__(self, bus: Bus, scenario: Scenario, run: str, mode: str, stop: threading.Event,
                 recorder: Recorder | None, start_ns: int | None = None) -> None:
        self.bus, self.sc, self.run, self.mode, self.stop = bus, scenario, run, mode, stop
        self.world = World(scenario)
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        self.log = None if recorder is None else (
            StepLog(recorder, run, self.start_ns, self.world.dt_ns, scenario.estimating) if mode == "lockstep"
            else WallLog(recorder))
        self.recorder = recorder
        self.viewer = ViewerModel(scenario) if recorder else None
        self.drops = DropCounter()
        self.cond = threading.Condition()
        self.reports: dict[int, P.StepReport] = {}
        self.epoch = 0  # the highest leader epoch of the reports in
        self.epoch_mark: tuple[int, object] | None = None  # (epoch, its token: protocol.run_epoch_key)
        self.poses: dict[int, np.ndarray] = {}
        # lockstep: every message is part of the log that equals sim's, so none may be dropped
        # under congestion; realtime keeps zenoh's drop (a stale state is replaced next tick)
        lockstep = mode == "lockstep"
        self.targets_pub = bus.publisher(P.targets_key(run), reliable=lockstep)
        self.clock_pub = bus.publisher(P.clock_key(run), reliable=lockstep)
        self.subs = [bus.subscribe(P.report_key(run), self._on_report)]
        self.estimates: dict[int, P.TargetEstimates] = {}
        self.truths: dict[int, P.TruthReport] = {}  # estimation: what this world-sim reported, by step
        self.truth_pub = None
        # recording an estimation run: what the step's scene shows, by step (until it is recorded)
        self.viewed: dict[int, tuple[P.TargetEstimates | None, dict[int, P.Measurement]]] = {}
        if scenario.estimating:
            self.truth_pub = bus.publisher(P.truth_key(run), reliable=True)
            self.subs.append(bus.subscribe(P.estimates_key(run), self._on_estimates))
            if recorder is not None:  # before the log's subscription, which may record the step
                self.subs.append(bus.subscribe(P.all_agents_key(run, "measurement"), self._on_measurement))
        self.rings: dict[int, Latest] = {}
        self.last_report_s = time.monotonic()
        if mode == "realtime":
            self.rings = {i: bus.latest(P.pose_key(run, i)) for i in range(scenario.n_agents)}
        if self.log is not None:
            self.subs.append(bus.subscribe(P.run_prefix_key(run), self.log.add))
        self.tokens = [membership.declare_alive(bus, run, "worldsim", 0)]
        if mode == "lockstep":
            self.tokens.append(bus.declare_token(P.run_start_key(run, self.start_ns)))
        self.last_agents: tuple[int, ...] = ()
        self.last_waypoints: dict[int, np.ndarray] | None = None  # the viewer's speeds

    # -- inputs (bus threads) ------------------------------------------------------------
    def _on_report(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.StepReport)
        if msg is None:
            return
        with self.cond:
            # a fence against a deposed coordinator (coordinator.leader): once a report of
            # epoch e is in, one of an older epoch is dropped; the first report of a step stands
            if msg.epoch < self.epoch:
                self.drops.drop("stale_epoch", f"report of step {msg.step} from epoch {msg.epoch}")
                return
            self.epoch = msg.epoch
            self.reports.setdefault(msg.step, msg)
            self.last_report_s = time.monotonic()
            self.cond.notify_all()

    def _on_estimates(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.TargetEstimates)
        if msg is None:
            return
        if len(msg.tracked) != self.sc.n_targets or (msg.positions and len(msg.positions[0]) != self.sc.dim):
            self.drops.drop("bad_shape", "estimates of the wrong shape")
            return
        with self.cond:
            self.estimates.setdefault(msg.step, msg)
            if self.recorder is not None:  # the scene's copy: the first of the step, as above
                est, readings = self.viewed.get(msg.step, (None, {}))
                self.viewed[msg.step] = (est or msg, readings)
            self.cond.notify_all()

    def _on_measurement(self, _key: str, data: bytes) -> None:
        msg = self.drops.decode(data, P.Measurement)
        if msg is None:
            return
        with self.cond:
            self.viewed.setdefault(msg.step, (None, {}))[1][msg.agent_id] = msg

    def _take_viewed(self, step: int) -> tuple[P.TargetEstimates | None, list[P.Measurement]]:
        """The step's estimates (None: none came) and measurements by agent id, for its
        scene; what earlier steps left is let go."""
        with self.cond:
            for k in [k for k in self.viewed if k < step]:
                del self.viewed[k]
            est, readings = self.viewed.pop(step, (None, {}))
        return est, [readings[i] for i in sorted(readings)]

    def _step_in(self, k: int) -> bool:
        """Report(k) is in (and, estimating, the estimates of step k)."""
        return k in self.reports and (self.truth_pub is None or k in self.estimates)

    def _report_truth(self, report: P.StepReport, truth: np.ndarray, truth_next: np.ndarray) -> None:
        """Estimation: the step's TruthReport (the targets at step k and k + 1), published (and
        kept for the run's summary)."""
        if self.truth_pub is None:
            return
        with self.cond:
            est = self.estimates.pop(report.step, None)
        msg = truth_report(self.sc, report.step, report.t_ns, np.array(report.waypoints, dtype=float),
                           truth, truth_next, est)
        self.truths[report.step] = msg
        self.truth_pub.put(msg.encode())

    def _drain_rings(self) -> None:
        for ring in self.rings.values():
            sample = ring.take()
            msg = None if sample is None else self.drops.decode(sample[1], P.AgentPose)
            if msg is not None and len(msg.position) == self.sc.dim:
                self.poses[msg.agent_id] = np.array(msg.position)

    def _mark_epoch(self) -> None:
        """Keep the epoch mark token at the highest epoch seen (declared from the loop, not
        the report callback)."""
        with self.cond:
            epoch = self.epoch
        if epoch and (self.epoch_mark is None or self.epoch_mark[0] != epoch):
            token = self.bus.declare_token(P.run_epoch_key(self.run, epoch))
            if self.epoch_mark is not None:
                self.epoch_mark[1].close()
            self.epoch_mark = (epoch, token)

    # -- outputs -------------------------------------------------------------------------
    def now_ns(self) -> int:
        """The time of the current step: start_ns + k * dt_ns (lockstep), or the wall clock."""
        return self.start_ns + self.world.time_ns if self.mode == "lockstep" else time.time_ns()

    def publish_state(self, done: bool = False) -> None:
        w = self.world
        t_ns = self.now_ns()
        rows = tuple(tuple(float(v) for v in row) for row in w.targets())
        self.clock_pub.put(P.Clock(step=w.step, t_ns=t_ns, dt_ns=w.dt_ns, mode=self.mode, done=done).encode())
        if not done:
            self.targets_pub.put(P.TargetStates(step=w.step, t_ns=t_ns, positions=rows).encode())

    def _extras(self, report: P.StepReport, targets_before: np.ndarray):
        """What records the step's viewer messages (/scene, /report) at a given log time;
        estimating, the scene shows the step's estimates and measurements (taken when the
        step is recorded: the log has them by then, or the next step has ended)."""
        agents = np.array(report.waypoints, dtype=float)
        speeds = self._speeds(report.agents, agents)

        def record(log_time_ns: int) -> None:
            vis, net = self.viewer.weights(agents, targets_before)
            view = self.viewer.estimation(*self._take_viewed(report.step)) if self.sc.estimating else None
            self.recorder.record_viewer(report.step, report.t_ns, agents, targets_before, vis, net,
                                        self.viewer.band, log_time_ns=log_time_ns, estimation=view)
            self.recorder.record_report_json(report.to_dict(), log_time_ns, speeds)
        return record if report.waypoints else None

    def _speeds(self, ids: tuple[int, ...], waypoints: np.ndarray) -> np.ndarray | None:
        """Each planned agent's speed over the step (m/s): the distance from its previous
        waypoint (the scenario's start before the first) to this one, over dt."""
        if not ids:
            return None
        if self.last_waypoints is None:
            start = self.sc.initial_agent_positions()
            self.last_waypoints = {i: start[i] for i in range(len(start))}
        before = np.array([self.last_waypoints.get(i, w) for i, w in zip(ids, waypoints)])
        self.last_waypoints.update(zip(ids, waypoints))
        return np.linalg.norm(waypoints - before, axis=1) / self.sc.dt

    # -- lockstep ------------------------------------------------------------------------
    def poll(self, k: int) -> bool:
        """lockstep: if report(k) is in, end step k (advance, publish step k+1); True then."""
        with self.cond:
            report = self.reports.get(k) if self._step_in(k) else None
        if report is None:
            return False
        before = self.world.targets()
        agents = np.array(report.waypoints, dtype=float) if report.waypoints else np.zeros((0, self.sc.dim))
        self.world.advance(agents)
        self._report_truth(report, before, self.world.targets())
        self.publish_state()  # step k+1 may start; recording step k is off its path
        self._mark_epoch()
        self.last_agents = report.agents
        if self.log is not None:
            self.log.end_step(k, report.agents, self._extras(report, before))
        return True

    def run_lockstep(self, steps: int) -> int:
        """Publish the state, re-sent every RESEND_S until report(k) comes, for every step."""
        self.publish_state()
        for k in range(steps):
            while not self.poll(k):
                if self.stop.is_set():
                    return k
                with self.cond:
                    self.cond.wait_for(lambda: self._step_in(k) or self.stop.is_set(), RESEND_S)
                if not self._step_in(k):
                    self.publish_state()  # a re-send: the same bytes, logged once
        return steps

    # -- realtime ------------------------------------------------------------------------
    def run_realtime(self, steps: int, timeout_s: float) -> int:
        """Tick every dt until the coordinator has reported its last step, or has been
        silent for ``timeout_s`` (from the start, or from its latest report). The clock starts
        when the coordinator plans (its first report: its team has assembled, or its join
        timeout passed); until then the targets stay where they start and the state is
        re-published every dt (issue #17: the targets used to move off while the team joined)."""
        self.clock_wait_s = self._hold_clock(timeout_s)
        next_tick = time.monotonic()
        self.last_report_s = next_tick
        recorded = 0
        while time.monotonic() < self.last_report_s + timeout_s:
            self.publish_state()
            next_tick += self.sc.dt
            if self.stop.wait(max(0.0, next_tick - time.monotonic())):
                break
            self._drain_rings()
            self._mark_epoch()
            agents = np.array(list(self.poses.values())) if self.poses else np.zeros((0, self.sc.dim))
            with self.cond:
                new = [self.reports[k] for k in sorted(self.reports) if k >= recorded]
            before = self.world.targets()
            self.world.advance(agents)
            for report in new:
                self._report_truth(report, before, self.world.targets())
                if self.log is not None:
                    self.log.end_step(report.step, report.agents, self._extras(report, before))
                recorded = report.step + 1
            if recorded >= steps:
                return steps
        return recorded

    def _hold_clock(self, timeout_s: float) -> float:
        """realtime: publish step 0's state every dt, without moving the targets, until the
        coordinator's first report (or ``timeout_s``, or stop); the seconds waited."""
        start = time.monotonic()
        while not self.stop.is_set() and time.monotonic() - start < timeout_s:
            with self.cond:
                if self.reports:
                    break
            self.publish_state()
            with self.cond:
                self.cond.wait_for(lambda: bool(self.reports) or self.stop.is_set(), self.sc.dt)
        waited = time.monotonic() - start
        log.info("realtime clock started after %.2f s (the coordinator's first plan)", waited)
        return waited

    # -- the end -------------------------------------------------------------------------
    def wait_final_poses(self, timeout_s: float = FINAL_POSES_S) -> bool:
        """Before the run-ended token (which makes the agents leave): wait until the poses
        the agents published on the last waypoints are in the log (False after the timeout)."""
        return self.log is None or self.log.wait_poses(self.world.step, self.last_agents, timeout_s)

    def finish(self) -> None:
        """The run is over: the run-ended token (what agents watch) and a done clock; the
        log's last step (the final poses and the done clock) ends."""
        self.tokens.append(self.bus.declare_token(P.run_done_key(self.run)))
        self.publish_state(done=True)
        if self.log is not None:
            self.log.end_step(self.world.step, self.last_agents, report=False)

    def close(self) -> None:
        close_all((*self.subs, *self.rings.values(), self.targets_pub, self.clock_pub,
                   *([self.truth_pub] if self.truth_pub is not None else [])))
        if self.log is not None:
            self.log.close()
        close_all(self.tokens)
        if self.epoch_mark is not None:
            self.epoch_mark[1].close()
