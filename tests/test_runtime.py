"""The distributed runtime with real processes and real zenoh on loopback (free ports):
realtime runs complete, nothing is left behind (lockstep reproducing the in-process run:
tests/test_one_path.py)."""

import json
import os
import signal
import subprocess
import sys
import time
import uuid

import numpy as np

from swarm import protocol as P
from swarm import transport
from swarm.transport import free_port

CLI = [sys.executable, "-m", "swarm.run.cli"]


def run_processes(run: str) -> list[int]:
    """pids of live processes whose command line names this run."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmd = f.read().split(b"\0")
            with open(f"/proc/{entry}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if run.encode() in cmd and state != "Z":
            pids.append(int(entry))
    return pids


def wait_gone(run: str, timeout: float = 10.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = run_processes(run)
        if not left:
            return []
        time.sleep(0.1)
    return run_processes(run)


def up(*args, timeout=600):
    run = f"t{uuid.uuid4().hex[:8]}"
    res = subprocess.run([*CLI, "up", *args, "--run", run, "--json"], capture_output=True, text=True,
                         timeout=timeout)
    return run, res


# lockstep reproducing the in-process run, log for log: tests/test_one_path.py


def test_realtime_ten_agents_complete_with_data_age(tmp_path):
    log = tmp_path / "rt.mcap"
    run, res = up("fig8-ring", "--steps", "20", "--mode", "realtime", "--log", str(log))
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads(res.stdout)
    assert len(summary["history"]) == 20
    assert all(h["agents"] == list(range(10)) for h in summary["history"][1:])
    assert all(isinstance(h.get("data_age_ms"), float) for h in summary["history"])
    # every agent applied waypoints: its poses in the log name the waypoint step it follows
    from swarm import protocol as P
    from worldsim.logtools import iter_messages
    last_wp = {}
    for message in iter_messages(log):  # the bus messages as they went over the wire
        if message.topic.endswith("/pose"):
            pose = P.decode(message.data, P.AgentPose)
            last_wp[pose.agent_id] = max(last_wp.get(pose.agent_id, -1), pose.waypoint_step)
    assert sorted(last_wp) == list(range(10))
    assert all(v >= 5 for v in last_wp.values()), last_wp
    assert wait_gone(run) == []


def _start_up(run, *extra):
    return subprocess.Popen([*CLI, "up", "fig8-ring", "--run", run, "--steps", "400", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_all_started(run, count, timeout=60):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and len(run_processes(run)) < count:
        time.sleep(0.2)
    time.sleep(3.0)  # let them connect
    return run_processes(run)


def test_sigint_stops_everything():
    run = f"t{uuid.uuid4().hex[:8]}"
    proc = _start_up(run)
    started = _wait_all_started(run, 13)
    assert len(started) >= 13  # launcher + router + world-sim + coordinator + 10 agents
    proc.send_signal(signal.SIGINT)
    proc.wait(30)
    assert proc.returncode != 0
    assert wait_gone(run) == []


def test_child_death_stops_everything():
    run = f"t{uuid.uuid4().hex[:8]}"
    proc = _start_up(run)
    _wait_all_started(run, 13)
    coord = [p for p in run_processes(run) if b"coordinator" in open(f"/proc/{p}/cmdline", "rb").read()]
    assert coord
    os.kill(coord[0], signal.SIGKILL)
    proc.wait(30)
    assert proc.returncode == 1 and "coordinator" in proc.stderr.read()
    assert wait_gone(run) == []


def test_roles_started_by_hand_form_a_run(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run = f"t{uuid.uuid4().hex[:8]}"
    log = tmp_path / "hand.mcap"
    procs = [subprocess.Popen([*CLI, "router", "--listen", endpoint])]
    try:
        time.sleep(1.0)
        common = ["--run", run, "--connect", endpoint]
        procs.append(subprocess.Popen([*CLI, "worldsim", "fig6", "--steps", "10", "--log", str(log), *common]))
        coord = subprocess.Popen([*CLI, "coordinator", "fig6", "--steps", "10", *common])
        procs.append(coord)
        for i in range(4):
            procs.append(subprocess.Popen([*CLI, "agent", "--id", "auto", "--scenario", "fig6", *common]))
        assert coord.wait(180) == 0
        assert procs[1].wait(30) == 0  # the world-sim ends after the last report
        for p in procs[3:]:
            assert p.wait(30) == 0  # agents end with the run (the world-sim's run-ended token)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    from worldsim.logtools import log_info
    info = log_info(log)
    assert info["messages"] > 0


def test_realtime_kcoverage_waits_for_k_agents_instead_of_failing():
    """fig6 asks 2-coverage: with one agent up the coordinator waits (no report, still
    running); a second agent lets the run go on and finish."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run = f"t{uuid.uuid4().hex[:8]}"
    procs = [subprocess.Popen([*CLI, "router", "--listen", endpoint])]
    reports = []
    try:
        time.sleep(1.0)
        common = ["--run", run, "--connect", endpoint, "--mode", "realtime", "--steps", "10"]
        opts = transport.TransportOptions(connect=(endpoint,), open_timeout_s=10)
        with transport.open_session(opts) as session:
            sub = session.declare_subscriber(P.report_key(run), lambda s: reports.append(s))
            procs.append(subprocess.Popen([*CLI, "worldsim", "fig6", *common]))
            coord = subprocess.Popen([*CLI, "coordinator", "fig6", "--team-timeout", "1", *common])
            procs.append(coord)
            procs.append(subprocess.Popen([*CLI, "agent", "--id", "0", "--scenario", "fig6",
                                           "--run", run, "--connect", endpoint, "--mode", "realtime"]))
            time.sleep(8.0)
            assert coord.poll() is None, "the coordinator gave up with one agent"
            assert reports == []
            procs.append(subprocess.Popen([*CLI, "agent", "--id", "1", "--scenario", "fig6",
                                           "--run", run, "--connect", endpoint, "--mode", "realtime"]))
            assert coord.wait(120) == 0
            assert len(reports) >= 10
            sub.undeclare()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def test_realtime_latency_compensation_moves_a_pose_along_its_waypoint():
    """CoordinatorNode.predicted: an agent's pose taken at t, heading at speed v to the last
    waypoint sent to it, is where the agent's own kinematics put it at the tick."""
    from types import SimpleNamespace

    from coordinator.node import CoordinatorNode

    node = SimpleNamespace(sent={0: (4, np.array([1.0, 0.0])), 1: (4, np.array([0.0, 0.02]))},
                           sc=SimpleNamespace(dt=0.1))
    t0 = 10**18
    poses = [P.AgentPose(0, 5, t0, (0.0, 0.0), 4, 0.5),   # far waypoint: 0.5 m/s for 60 ms
             P.AgentPose(1, 5, t0, (0.0, 0.0), 4, 0.5),   # within reach: lands on it
             P.AgentPose(2, 5, t0, (0.3, 0.3), 4, 0.5),   # nothing sent to it: as is
             P.AgentPose(0, 5, t0, (0.0, 0.0), 3, 0.5)]   # an older waypoint: as is
    got = CoordinatorNode.predicted(node, poses, t0 + 60_000_000)
    assert np.allclose(got, [[0.03, 0.0], [0.0, 0.02], [0.3, 0.3], [0.0, 0.0]])
    late = CoordinatorNode.predicted(node, poses[:1], t0 + 10**9)  # capped at 2 dt of motion
    assert np.allclose(late, [[0.1, 0.0]])
