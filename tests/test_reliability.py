"""Faults on real processes over real zenoh (loopback, free ports): garbage on every key,
lost and hung agents, a killed coordinator or recorder. The run keeps going, the result is
unchanged where it should be, and nothing is lost."""

import os
import signal
import subprocess
import sys
import threading
import time
import uuid

import msgpack
import numpy as np
import pytest

from swarm import protocol as P
from swarm import transport
from swarm.transport import free_port
from swarm.run.sim import run_sim
from swarm.scenario import load_scenario

CLI = [sys.executable, "-m", "swarm.run.cli"]


class Run:
    """A run whose roles are started by hand, as docker compose does."""

    def __init__(self, scenario: str, steps: int, tmp_path, mode: str = "lockstep"):
        self.scenario, self.steps, self.mode = scenario, steps, mode
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.run = f"r{uuid.uuid4().hex[:8]}"
        self.log = tmp_path / "run.mcap"
        self.procs: dict[str, subprocess.Popen] = {}
        self.spawn("router", "router", "--listen", self.endpoint)
        time.sleep(0.8)

    def common(self):
        return ["--run", self.run, "--connect", self.endpoint, "--mode", self.mode]

    def spawn(self, name, *args):
        self.procs[name] = subprocess.Popen([*CLI, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        return self.procs[name]

    def worldsim(self):
        return self.spawn("worldsim", "worldsim", self.scenario, "--steps", str(self.steps), "--log",
                          str(self.log), *self.common())

    def coordinator(self, name="coordinator"):
        return self.spawn(name, "coordinator", self.scenario, "--steps", str(self.steps), *self.common())

    def agent(self, i, name=None):
        return self.spawn(name or f"agent-{i}", "agent", "--id", str(i), "--scenario", self.scenario,
                          "--waypoint-timeout", "1.0", *self.common())

    def session(self):
        return transport.connect(transport.TransportOptions(connect=(self.endpoint,)))

    def close(self):
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
            p.wait()


@pytest.fixture
def make_run(tmp_path):
    runs = []

    def make(*args, **kw):
        runs.append(Run(*args, tmp_path=tmp_path, **kw))
        return runs[-1]

    yield make
    for r in runs:
        r.close()


class Reports:
    """Step reports as they arrive, with their wall-clock arrival time."""

    def __init__(self, session, run):
        self.items: list[tuple[float, P.StepReport]] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(P.report_key(run), self._on)

    def _on(self, sample):
        try:
            rep = P.decode(bytes(sample.payload), P.StepReport)
        except P.ProtocolError:
            return  # the chaos test's garbage
        with self.lock:
            self.items.append((time.monotonic(), rep))

    def wait(self, pred, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                for t, rep in self.items:
                    if pred(rep):
                        return t, rep
            time.sleep(0.02)
        return None

    def last(self):
        with self.lock:
            return self.items[-1][1] if self.items else None


GARBAGE = [b"", b"\xc1", b"\x00" * 10, msgpack.packb({"v": 1, "type": "AgentPose"}),
           msgpack.packb({"v": 1, "type": "AgentPose", "agent_id": 0, "step": 0, "t_ns": 0,
                          "position": [float("nan"), 0.0], "waypoint_step": -1, "speed": 1.0}),
           msgpack.packb({"v": 99, "type": "Waypoint"})]
OVERSIZED = b"\xff" * (2 * 1024 * 1024)


def chaos(session, run, stop, started):
    """Garbage, NaN, wrong shapes, unknown ids, stale steps and oversized payloads on every key."""
    keys = [P.pose_key(run, 0), P.pose_key(run, 3), P.waypoint_key(run, 1), P.targets_key(run),
            P.report_key(run), P.clock_key(run), f"swarm/{run}/agent/42/pose"]
    stale = P.AgentPose(agent_id=2, step=0, t_ns=0, position=(9.0, 9.0), waypoint_step=-1, speed=1.0).encode()
    unknown = P.AgentPose(agent_id=42, step=0, t_ns=0, position=(0.0, 0.0), waypoint_step=-1, speed=1.0).encode()
    wrong_dim = P.TargetStates(step=0, t_ns=0, positions=((0.0, 0.0, 0.0),)).encode()
    i = 0
    while not stop.is_set() and i < 5000:  # bounded in count and time
        for key in keys:
            session.put(key, GARBAGE[i % len(GARBAGE)])
        if i % 100 == 0:
            session.put(P.pose_key(run, 1), OVERSIZED)
        session.put(f"swarm/{run}/agent/42/pose", unknown)
        session.put(P.targets_key(run), wrong_dim)
        if started.is_set():
            session.put(P.pose_key(run, 2), stale)  # an old step of agent 2: must be dropped
        i += 1
        time.sleep(0.02)


def test_garbage_on_every_key_leaves_the_result_unchanged(make_run):
    steps = 20
    r = make_run("fig6", steps)
    session = r.session()
    reports = Reports(session, r.run)
    stop, started = threading.Event(), threading.Event()
    thread = threading.Thread(target=chaos, args=(session, r.run, stop, started), daemon=True)
    thread.start()
    try:
        r.worldsim()
        coord = r.coordinator()
        for i in range(4):
            r.agent(i)
        assert reports.wait(lambda rep: rep.step >= 2, 90)
        started.set()  # from now on step 0 is stale for everyone
        assert coord.wait(180) == 0, coord.stderr.read().decode()[-2000:]
    finally:
        stop.set()
        thread.join()
    got = {rep.step: rep for _, rep in reports.items}
    ref = run_sim(load_scenario("fig6").with_overrides(steps=steps), progress=False).reports
    for want in ref:
        np.testing.assert_allclose(got[want.step].waypoints, want.waypoints, rtol=0, atol=1e-9)
    dropped = dict(got[steps - 1].dropped)
    assert dropped, "the coordinator counted no dropped message"
    assert {"unknown_agent", "bad_AgentPose", "bad_TargetStates", "bad_shape", "stale_step"} <= set(dropped), dropped
    session.close()


def test_lost_agent_is_reported_within_a_second_and_the_run_completes(make_run):
    r = make_run("fig8-ring", 300)
    session = r.session()
    reports = Reports(session, r.run)
    r.worldsim()
    coord = r.coordinator()
    for i in range(10):
        r.agent(i)
    assert reports.wait(lambda rep: rep.step >= 5, 90)
    victim = r.procs["agent-3"]
    victim.kill()
    killed = time.monotonic()
    seen = reports.wait(lambda rep: 3 in rep.lost, 10)
    assert seen is not None
    assert seen[0] - killed < 1.0
    assert 3 not in seen[1].agents
    # a hung agent is noticed after the lease (about 2 s)
    hung = r.procs["agent-5"]
    os.kill(hung.pid, signal.SIGSTOP)
    stopped = time.monotonic()
    seen = reports.wait(lambda rep: 5 in rep.lost, 10)
    assert seen is not None and seen[0] - stopped < 4.0
    os.kill(hung.pid, signal.SIGKILL)
    # the same id restarted rejoins and is planned for again
    r.agent(3, name="agent-3b")
    assert reports.wait(lambda rep: 3 in rep.agents and rep.step > seen[1].step, 30)
    assert coord.wait(300) == 0
    session.close()


def _poses(session, run, count):
    latest = {}
    sub = session.declare_subscriber(P.all_poses_key(run), lambda s: latest.__setitem__(
        P.decode(bytes(s.payload), P.AgentPose).agent_id, P.decode(bytes(s.payload), P.AgentPose).position))
    return latest, sub


def test_killed_coordinator_agents_hold_and_a_new_one_resumes(make_run):
    r = make_run("fig8-ring", 200, mode="realtime")
    session = r.session()
    reports = Reports(session, r.run)
    latest, _sub = _poses(session, r.run, 10)
    r.worldsim()
    coord = r.coordinator()
    for i in range(10):
        r.agent(i)
    assert reports.wait(lambda rep: rep.step >= 10, 90)
    coord.kill()
    time.sleep(1.5)  # past the agents' 1 s waypoint timeout: they hold
    before = dict(latest)
    time.sleep(1.5)
    after = dict(latest)
    assert sorted(before) == list(range(10))
    for i in range(10):
        np.testing.assert_array_equal(before[i], after[i])  # no drift
    last = reports.last().step
    r.coordinator(name="coordinator-2")
    assert reports.wait(lambda rep: rep.step > last + 5, 60) is not None
    session.close()


def test_killed_recorder_log_recovers_to_the_last_step(make_run, tmp_path):
    r = make_run("fig6", 400)
    session = r.session()
    reports = Reports(session, r.run)
    world = r.worldsim()
    r.coordinator()
    for i in range(4):
        r.agent(i)
    assert reports.wait(lambda rep: rep.step >= 15, 90)
    last = reports.last().step  # before the kill: a step planned after the world died is in no log
    world.kill()
    world.wait()
    from worldsim.logtools import recover

    out = tmp_path / "recovered.mcap"
    result = recover(r.log, out)
    assert result.last_step is not None and result.last_step >= last - 1
    session.close()


def test_duplicate_agent_id_is_refused(make_run):
    r = make_run("fig6", 50)
    first = r.agent(0)
    time.sleep(2.0)
    second = r.agent(0, name="agent-0-dup")
    assert second.wait(30) == 3
    err = second.stderr.read().decode()
    assert "0" in err and "Traceback" not in err
    assert first.poll() is None
