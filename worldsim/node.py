"""The world-sim process: owns time, moves the targets, records every message on the run's
bus (plus the viewer channels) to MCAP (DESIGN §2, §5).

lockstep: publishes clock(k) and targets(k) (re-sent until the coordinator answers); on
report(k) advances the targets given the report's waypoints and publishes targets(k+1).
realtime: advances every dt of wall-clock time given the latest agent poses (one one-slot
ring per agent, drained at the tick, so poses are not decoded one by one as they come), and
gives up when the coordinator has been silent for ``--realtime-timeout`` seconds.
After the last step it declares the run-ended token (protocol.run_done_key), which ends
the agents, and publishes a clock with done = True.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from typing import Sequence

import numpy as np
import zenoh

from swarm import protocol as P
from swarm import membership, transport
from swarm.inbox import DropCounter
from swarm.roles import role_parser, role_setup
from swarm.scenario import Scenario
from worldsim.recorder import Recorder
from worldsim.viewer import ViewerModel
from worldsim.world import World

log = logging.getLogger(__name__)
RESEND_S = 0.05


class WorldNode:
    def __init__(self, session, scenario: Scenario, run: str, mode: str, stop: threading.Event,
                 recorder: Recorder | None) -> None:
        self.session, self.sc, self.run, self.mode, self.stop = session, scenario, run, mode, stop
        self.world = World(scenario)
        self.recorder = recorder
        self.viewer = ViewerModel(scenario) if recorder else None
        self.drops = DropCounter()
        self.cond = threading.Condition()
        self.reports: dict[int, P.StepReport] = {}
        self.poses: dict[int, np.ndarray] = {}
        self.targets_pub = session.declare_publisher(P.targets_key(run))
        self.clock_pub = session.declare_publisher(P.clock_key(run))
        self.subs = [session.declare_subscriber(P.report_key(run), self._on_report)]
        self.rings: dict[int, object] = {}
        self.last_report_s = time.monotonic()
        if mode == "realtime":
            self.rings = {i: session.declare_subscriber(P.pose_key(run, i), zenoh.handlers.RingChannel(1))
                          for i in range(scenario.n_agents)}
        else:
            self.subs.append(session.declare_subscriber(P.all_poses_key(run), self._on_pose))
        if recorder is not None:
            self.subs.append(session.declare_subscriber(P.run_prefix_key(run), self._record))
        self.token = membership.declare_alive(session, run, "worldsim", 0)
        self.done_token = None

    def _record(self, sample) -> None:
        self.recorder.record_raw(str(sample.key_expr), bytes(sample.payload), time.time_ns())

    def _on_report(self, sample) -> None:
        msg = self.drops.decode(bytes(sample.payload), P.StepReport)
        if msg is None:
            return
        with self.cond:
            self.reports.setdefault(msg.step, msg)
            self.last_report_s = time.monotonic()
            self.cond.notify_all()

    def _on_pose(self, sample) -> None:
        msg = self.drops.decode(bytes(sample.payload), P.AgentPose)
        if msg is not None and len(msg.position) == self.sc.dim:
            with self.cond:
                self.poses[msg.agent_id] = np.array(msg.position)

    def _drain_rings(self) -> None:
        for ring in self.rings.values():
            sample = ring.try_recv()
            if sample is not None:
                self._on_pose(sample)

    def publish_state(self, done: bool = False) -> None:
        w = self.world
        t_ns = w.time_ns if self.mode == "lockstep" else time.time_ns()
        rows = tuple(tuple(float(v) for v in row) for row in w.targets())
        self.clock_pub.put(P.Clock(step=w.step, t_ns=t_ns, dt_ns=w.dt_ns, mode=self.mode, done=done).encode())
        if not done:
            self.targets_pub.put(P.TargetStates(step=w.step, t_ns=t_ns, positions=rows).encode())

    def wait_report(self, k: int) -> P.StepReport | None:
        """Re-send the current state until report(k) arrives (None if stopped)."""
        while not self.stop.is_set():
            with self.cond:
                if k in self.reports:
                    return self.reports[k]
            self.publish_state()
            with self.cond:
                self.cond.wait_for(lambda: k in self.reports or self.stop.is_set(), RESEND_S)
        return None

    def after_report(self, report: P.StepReport, targets_before: np.ndarray) -> None:
        """Record the step's viewer messages. They are logged on the clock of the raw
        messages (wall-clock receive time), while the scene's entities keep the step time."""
        if self.recorder is not None and report.waypoints:
            now = time.time_ns()
            agents = np.array(report.waypoints, dtype=float)
            vis, net = self.viewer.weights(agents, targets_before)
            self.recorder.record_viewer(report.step, report.t_ns, agents, targets_before, vis, net,
                                        self.viewer.band, log_time_ns=now)
            self.recorder.record_report_json(report.to_dict(), now)
            self.recorder.flush()

    def run_lockstep(self, steps: int) -> int:
        for k in range(steps):
            report = self.wait_report(k)
            if report is None:
                return k
            before = self.world.targets()
            agents = np.array(report.waypoints, dtype=float) if report.waypoints else np.zeros((0, self.sc.dim))
            self.world.advance(agents)
            self.publish_state()  # step k+1 may start; recording step k is off its path
            self.after_report(report, before)
        return steps

    def run_realtime(self, steps: int, timeout_s: float) -> int:
        """Tick every dt until the coordinator has reported its last step, or has been
        silent for ``timeout_s`` (from the start, or from its latest report)."""
        next_tick = time.monotonic()
        self.last_report_s = next_tick
        recorded = 0
        while time.monotonic() < self.last_report_s + timeout_s:
            self.publish_state()
            next_tick += self.sc.dt
            if self.stop.wait(max(0.0, next_tick - time.monotonic())):
                break
            self._drain_rings()
            with self.cond:
                agents = np.array(list(self.poses.values())) if self.poses else np.zeros((0, self.sc.dim))
                new = [self.reports[k] for k in sorted(self.reports) if k >= recorded]
            before = self.world.targets()
            self.world.advance(agents)
            for report in new:
                self.after_report(report, before)
                recorded = report.step + 1
            if recorded >= steps:
                return steps
        return recorded

    def finish(self) -> None:
        """The run is over: the run-ended token (what agents watch), and a done clock a few
        times (a late subscriber still hears it)."""
        self.done_token = self.session.liveliness().declare_token(P.run_done_key(self.run))
        for _ in range(5):
            self.publish_state(done=True)
            time.sleep(RESEND_S)

    def close(self) -> None:
        for sub in (*self.subs, *self.rings.values()):
            sub.undeclare()
        self.token.undeclare()
        if self.done_token is not None:
            self.done_token.undeclare()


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
    recorder = Recorder(ns.log, scenario_text=sc.text, scenario_name=sc.name, run=ns.run).open() if ns.log else None
    try:
        with transport.open_session(opts, stop) as session:
            node = WorldNode(session, sc, ns.run, ns.mode, stop, recorder)
            try:
                done = (node.run_lockstep(sc.steps) if ns.mode == "lockstep"
                        else node.run_realtime(sc.steps, ns.realtime_timeout))
                node.finish()
                log.info("world-sim finished %d/%d steps", done, sc.steps)
            finally:
                node.close()
    finally:
        if recorder is not None:
            recorder.close()
    return 0
