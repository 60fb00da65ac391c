"""swarm.agent: the pure AgentNode rules, and a real agent process (swarm.agent_main)
driven over zenoh."""

from __future__ import annotations

import os
import queue
import signal
import struct
import subprocess
import sys
import tempfile
import time

import msgpack
import numpy as np
import pytest

from conftest import REPO, free_port, python_env, stop_process
from swarm import membership, protocol, transport
from swarm.agent import AgentNode
from swarm.kinematics import step_toward
from swarm.protocol import AgentPose, Clock, Waypoint


def _bits(values) -> list[bytes]:
    return [struct.pack("<d", float(v)) for v in values]


# --------------------------------------------------------------------------- pure rules
def test_lockstep_node_moves_exactly_and_ignores_stale_steps():
    node = AgentNode(2, (0.0, 0.0), speed=1.0, dt=0.5)
    assert node.on_waypoint(Waypoint(2, 0, 0, (0.3, 0.1)), now_s=0.1)  # within reach
    assert (node.step, node.waypoint_step, node.position) == (1, 0, (0.3, 0.1))
    assert node.on_waypoint(Waypoint(2, 1, 0, (3.3, 4.1)), now_s=0.2)  # beyond: 0.5 along
    assert _bits(node.position) == _bits(step_toward((0.3, 0.1), (3.3, 4.1), 0.5))
    before = node.position
    assert not node.on_waypoint(Waypoint(2, 1, 0, (9.0, 9.0)), now_s=0.3)  # duplicate
    assert not node.on_waypoint(Waypoint(2, 0, 0, (9.0, 9.0)), now_s=0.3)  # stale
    assert not node.on_waypoint(Waypoint(3, 2, 0, (9.0, 9.0)), now_s=0.3)  # not mine
    assert not node.on_waypoint(Waypoint(2, 2, 0, (9.0, 9.0, 9.0)), now_s=0.3)  # 3-d
    assert node.position == before and node.step == 2
    assert node.dropped == {"stale_step": 2, "wrong_agent": 1, "dimension": 1}
    assert node.on_waypoint(Waypoint(2, 7, 0, before), now_s=0.4)  # rejoin: resync step
    assert node.step == 8 and node.pose().step == 8


def test_realtime_node_integrates_at_speed_and_holds_after_timeout():
    node = AgentNode(0, (0.0, 0.0), speed=2.0, dt=0.1, mode="realtime",
                     waypoint_timeout_s=1.0, now_s=0.0)
    node.on_waypoint(Waypoint(0, 4, 0, (100.0, 0.0)), now_s=0.0)
    assert node.pose().step == 5
    node.advance(0.25)
    assert node.position == pytest.approx((0.5, 0.0))
    node.advance(0.75)
    assert node.position == pytest.approx((1.5, 0.0)) and not node.holding
    node.advance(1.5)  # no waypoint for > 1 s: hold, no drift
    held = node.position
    node.advance(3.0)
    assert node.holding and node.position == held
    node.on_waypoint(Waypoint(0, 5, 0, (100.0, 0.0)), now_s=3.0)  # resumes from where it held
    node.advance(3.5)
    assert not node.holding and node.position == pytest.approx((held[0] + 1.0, 0.0))
    assert not node.on_waypoint(Waypoint(0, 5, 0, (0.0, 0.0)), now_s=3.6)  # duplicate step


def test_lockstep_node_keeps_the_worlds_time():
    node = AgentNode(0, (0.0, 0.0), speed=1.0, dt=0.25)
    assert not node.can_publish  # no start time yet: nothing to stamp a pose with
    with pytest.raises(RuntimeError, match="no start time"):
        node.pose()
    assert node.set_start(5_000) and not node.set_start(9_000)  # the first one stands
    assert node.on_waypoint(Waypoint(0, 0, 123, (0.1, 0.0)), now_s=1.0)
    assert node.pose().t_ns == 5_000 + 250_000_000  # step 1 at start + 1 * dt
    late = AgentNode(1, (0.0, 0.0), speed=1.0, dt=0.25)  # a waypoint gives the time too
    assert late.on_waypoint(Waypoint(1, 4, 7_000_000_000, (0.1, 0.0)), now_s=1.0)
    assert late.pose().t_ns == 7_000_000_000 + 250_000_000
    realtime = AgentNode(2, (0.0, 0.0), speed=1.0, dt=0.25, mode="realtime")
    assert realtime.can_publish and abs(realtime.pose().t_ns - time.time_ns()) < 10**9


def test_node_rejects_bad_configuration():
    with pytest.raises(ValueError, match="speed"):
        AgentNode(0, (0.0, 0.0), speed=0.0, dt=0.1)
    with pytest.raises(ValueError, match="position"):
        AgentNode(0, (0.0, float("nan")), speed=1.0, dt=0.1)
    with pytest.raises(ValueError, match="dt"):
        AgentNode(0, (0.0, 0.0), speed=1.0, dt=0.0)
    with pytest.raises(ValueError, match="mode"):
        AgentNode(0, (0.0, 0.0), speed=1.0, dt=0.1, mode="fast")


# --------------------------------------------------------------------------- real process
class Agent:
    """A ``python -m swarm.agent_main`` child with its log in a temporary file."""

    def __init__(self, endpoint: str, *args: str) -> None:
        self.log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "swarm.agent_main", "--connect", endpoint, *args], cwd=REPO,
            env=python_env(), stdout=self.log, stderr=subprocess.STDOUT)

    def text(self) -> str:
        self.log.seek(0)
        return self.log.read().decode(errors="replace")

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout_s)

    def close(self) -> None:
        stop_process(self.proc)
        self.log.close()


START_NS = 1_700_000_000_000_000_000  # the run's start, as a world-sim would declare it
DT_NS = 100_000_000  # the agents' default dt, 0.1 s


class Coordinator:
    """The test's session: collects an agent's poses and sends it waypoints; declares the
    run-started token a world-sim declares (a lockstep agent waits for it)."""

    def __init__(self, session, run: str, agent_id: int = 0) -> None:
        self.session, self.run, self.agent_id = session, run, agent_id
        self.started = session.liveliness().declare_token(protocol.run_start_key(run, START_NS))
        self.poses: queue.Queue[AgentPose] = queue.Queue()
        self.sub = session.declare_subscriber(
            protocol.pose_key(run, agent_id),
            lambda s: self.poses.put(protocol.decode(s.payload.to_bytes(), AgentPose)))

    def wait_pose(self, step: int, timeout_s: float = 10.0) -> AgentPose:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                pose = self.poses.get(timeout=0.1)
            except queue.Empty:
                continue
            if pose.step == step:
                return pose
            assert pose.step < step, f"pose for step {pose.step} while waiting for {step}"
        raise AssertionError(f"no pose for step {step} within {timeout_s}s")

    def send(self, payload: bytes) -> None:
        self.session.put(protocol.waypoint_key(self.run, self.agent_id), payload)

    def waypoint(self, step: int, position) -> None:
        self.send(Waypoint(self.agent_id, step, time.time_ns(), tuple(position)).encode())


@pytest.fixture
def bus(router):
    opts = transport.TransportOptions(connect=(router,), open_timeout_s=10)
    with transport.open_session(opts) as session:
        yield router, session


def _lockstep_round(coord: Coordinator, pose: AgentPose, step: int, target, speed_dt: float):
    coord.waypoint(step, target)
    nxt = coord.wait_pose(step + 1)
    expected = step_toward(np.array(pose.position), np.array(target), speed_dt)
    assert _bits(nxt.position) == _bits(expected), (step, nxt.position, expected)
    assert nxt.waypoint_step == step
    assert nxt.t_ns == START_NS + (step + 1) * DT_NS  # simulated time, not the wall clock
    return nxt


def test_lockstep_answers_each_waypoint_with_the_exact_next_pose(bus):
    endpoint, session = bus
    coord = Coordinator(session, "a1")
    agent = Agent(endpoint, "--id", "0", "--run", "a1", "--position", "0.1,0.2",
                  "--speed", "0.5", "--dt", "0.1", "--waypoint-timeout", "0.6")
    try:
        pose = coord.wait_pose(0)
        assert pose.position == (0.1, 0.2) and pose.speed == 0.5 and pose.waypoint_step == -1
        assert pose.t_ns == START_NS
        rng = np.random.default_rng(7)
        for step in range(12):  # alternately within reach (exact copy) and beyond it
            reach = 0.05 * (0.3 if step % 2 else 3.0)
            target = np.array(pose.position) + rng.normal(size=2) * reach
            pose = _lockstep_round(coord, pose, step, target, 0.5 * 0.1)
        coord.waypoint(5, (9.0, 9.0))  # stale: ignored
        time.sleep(1.0)  # > waypoint timeout: the agent holds and keeps heart-beating
        beats = [coord.poses.get(timeout=1.0) for _ in range(5)]
        assert all(b.step == 12 and b.position == pose.position for b in beats)
        assert "holding position" in agent.text()
        _lockstep_round(coord, pose, 12, (0.0, 0.0), 0.05)  # and resumes
    finally:
        agent.close()


def test_agent_survives_garbage_on_its_waypoint_key(bus):
    endpoint, session = bus
    coord = Coordinator(session, "a2", agent_id=3)
    agent = Agent(endpoint, "--id", "3", "--run", "a2", "--position", "1,1,1", "--speed", "1")
    try:
        pose = coord.wait_pose(0)
        good = msgpack.unpackb(Waypoint(3, 0, 1, (1.0, 1.0, 1.5)).encode())
        garbage = [b"", b"\xff" * 64, os.urandom(300), b"\x91" * 4000,
                   msgpack.packb({**good, "position": [float("nan"), 1.0, 1.0]}),
                   msgpack.packb({**good, "position": [1.0, float("inf"), 1.0]}),
                   msgpack.packb({**good, "position": [1.0, 1.0]}),
                   msgpack.packb({**good, "agent_id": 4}), msgpack.packb({**good, "v": 9}),
                   msgpack.packb({**good, "step": True}), b"\x00" * (protocol.MAX_MESSAGE_BYTES + 1),
                   Clock(0, 0, 1, "lockstep").encode()]
        for payload in garbage:
            coord.send(payload)
        time.sleep(0.5)
        assert agent.proc.poll() is None
        assert coord.poses.get(timeout=1.0).step == 0  # nothing moved it
        pose = _lockstep_round(coord, pose, 0, (1.0, 1.0, 1.5), 0.1)
        assert "dropped a message" in agent.text()
    finally:
        agent.close()


def test_realtime_agent_holds_position_when_waypoints_stop(bus):
    endpoint, session = bus
    coord = Coordinator(session, "a3")
    agent = Agent(endpoint, "--id", "0", "--run", "a3", "--mode", "realtime", "--speed", "1",
                  "--waypoint-timeout", "0.5", "--rate", "40")
    try:
        coord.wait_pose(0)
        coord.waypoint(0, (50.0, 0.0))
        moving = coord.wait_pose(1)
        time.sleep(1.0)  # beyond the timeout
        while not coord.poses.empty():
            coord.poses.get()
        held = coord.poses.get(timeout=1.0).position
        time.sleep(0.5)
        later = [coord.poses.get(timeout=1.0).position for _ in range(5)]
        assert all(p == held for p in later)
        assert 0.2 < held[0] < 1.0  # it moved at ~1 m/s for about the timeout, then stopped
        assert moving.position[0] <= held[0]
        assert "holding position" in agent.text()
    finally:
        agent.close()


def test_realtime_agent_answers_each_waypoint_with_one_pose_and_ticks_only_when_idle(bus):
    endpoint, session = bus
    coord = Coordinator(session, "a6")
    agent = Agent(endpoint, "--id", "0", "--run", "a6", "--mode", "realtime", "--speed", "1",
                  "--dt", "0.2")
    try:
        coord.wait_pose(0)
        for k in range(8):  # one waypoint per Δt, as the coordinator sends them
            coord.waypoint(k, (0.01 * (k + 1), 0.0))
            answer = coord.wait_pose(k + 1, timeout_s=5.0)
            assert answer.waypoint_step == k
            time.sleep(0.2)
        time.sleep(0.1)
        during = []
        while not coord.poses.empty():
            during.append(coord.poses.get())
        assert len(during) <= 1, [p.step for p in during]  # no tick pose while waypoints flow
        time.sleep(1.5)  # waypoints stopped: a pose per tick (default min(1/Δt, 2 Hz) = 2 Hz)
        idle = []
        while not coord.poses.empty():
            idle.append(coord.poses.get())
        assert 2 <= len(idle) <= 4 and all(p.step == 8 for p in idle), [p.step for p in idle]
        session.put(protocol.clock_key("a6"), Clock(10, 0, 1, "realtime", done=True).encode())
        time.sleep(1.0)
        assert agent.proc.poll() is None  # a clock is not what ends an agent any more
        ended = session.liveliness().declare_token(protocol.run_done_key("a6"))
        assert agent.wait(10) == 0
        ended.undeclare()
    finally:
        agent.close()


def test_agent_rejects_a_bad_rate(bus):
    endpoint, _session = bus
    agent = Agent(endpoint, "--id", "0", "--run", "a7", "--mode", "realtime", "--rate", "-5")
    try:
        assert agent.wait(20) == 2
        assert "rate: expected a finite number > 0" in agent.text()
    finally:
        agent.close()


def test_agent_exits_0_when_the_run_ends(bus):
    endpoint, session = bus
    ended = session.liveliness().declare_token(protocol.run_done_key("a4"))  # before it joins
    agent = Agent(endpoint, "--id", "0", "--run", "a4")
    try:
        started = time.monotonic()
        assert agent.wait(30) == 0  # the marker is seen with history, at once
        assert time.monotonic() - started < 25
        assert "run ended" in agent.text()
        assert membership.alive_members(session, "a4", "agent") == set()
    finally:
        ended.undeclare()
        agent.close()


def test_agent_exits_0_on_sigterm(bus):
    endpoint, session = bus
    coord = Coordinator(session, "a5")
    agent = Agent(endpoint, "--id", "0", "--run", "a5")
    try:
        coord.wait_pose(0)
        agent.proc.send_signal(signal.SIGTERM)
        assert agent.wait(10) == 0
    finally:
        agent.close()


def test_duplicate_agent_id_exits_3_with_a_clear_message(bus):
    endpoint, session = bus
    coord = Coordinator(session, "a6", agent_id=2)
    first = Agent(endpoint, "--id", "2", "--run", "a6")
    second = None
    try:
        coord.wait_pose(0)
        second = Agent(endpoint, "--id", "2", "--run", "a6")
        assert second.wait(20) == 3
        assert "agent id 2 is already taken" in second.text()
        assert "Traceback" not in second.text()
        assert first.proc.poll() is None
    finally:
        first.close()
        if second is not None:
            second.close()


def test_auto_ids_are_distinct_and_scenario_places_the_agent(bus):
    from swarm.scenario import find_scenario, load_scenario
    endpoint, session = bus
    scenario = load_scenario(find_scenario("fig3"))
    coords = [Coordinator(session, "a7", i) for i in range(2)]
    agents = [Agent(endpoint, "--id", "auto", "--run", "a7", "--scenario", "fig3")
              for _ in range(2)]
    try:
        for i, coord in enumerate(coords):
            pose = coord.wait_pose(0, timeout_s=20)
            assert pose.agent_id == i
            assert pose.position == scenario.agents.initial_positions[i]
            assert pose.speed == scenario.agents.speeds[i]
        assert membership.alive_members(session, "a7", "agent") == {0, 1}
    finally:
        for agent in agents:
            agent.close()


def test_agent_without_router_says_so_and_exits_1():
    agent = Agent(f"tcp/127.0.0.1:{free_port()}", "--id", "0", "--run", "a8",
                  "--connect-timeout", "1")
    try:
        assert agent.wait(20) == 1
        text = agent.text()
        assert "cannot reach router at tcp/127.0.0.1:" in text and "retrying in" in text
        assert "Traceback" not in text
    finally:
        agent.close()


@pytest.mark.parametrize("args", [["--id", "x", "--run", "r"], ["--id", "0", "--run", "a/b"],
                                  ["--id", "0", "--run", "r", "--position", "1,nan"],
                                  ["--id", "0", "--run", "r", "--speed", "-1"]])
def test_bad_flags_exit_2(args):
    done = subprocess.run([sys.executable, "-m", "swarm.agent_main", "--connect",
                           f"tcp/127.0.0.1:{free_port()}", "--connect-timeout", "0", *args],
                          cwd=REPO, env=python_env(), capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr


def test_agent_imports_no_solver():
    code = ("import sys, swarm.agent_main; bad = [m for m in sys.modules if m.split('.')[0] in "
            "('cvxpy', 'clarabel', 'coordinator', 'worldsim') or m.startswith('swarm.run')]; "
            "sys.exit(str(bad) if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=python_env(),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
