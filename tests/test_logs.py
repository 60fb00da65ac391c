"""Logs of real runs: `swarm sim --log` and `swarm up --log` hold every pose, waypoint,
target and report message of every step, in the same layout; `swarm plot` draws them."""

import signal
import subprocess
import sys
import time
import uuid
from collections import defaultdict

import pytest
from matplotlib import image

from swarm import protocol as P
from worldsim.logtools import iter_messages, log_info

CLI = [sys.executable, "-m", "swarm.run.cli"]


def per_step(path):
    """{step: {"pose": {ids}, "waypoint": {ids}, "targets": n, "report": n}} from the raw channels."""
    seen = defaultdict(lambda: {"pose": set(), "waypoint": set(), "targets": 0, "report": 0})
    for msg in iter_messages(path):
        if msg.message_encoding != "msgpack":
            continue
        m = P.decode(msg.data)
        if isinstance(m, P.AgentPose):
            seen[m.step]["pose"].add(m.agent_id)
        elif isinstance(m, P.Waypoint):
            seen[m.step]["waypoint"].add(m.agent_id)
        elif isinstance(m, P.TargetStates):
            seen[m.step]["targets"] += 1
        elif isinstance(m, P.StepReport):
            seen[m.step]["report"] += 1
    return seen


@pytest.mark.parametrize("command", ["sim", "up"])
def test_log_holds_every_message_of_every_step(tmp_path, command):
    log = tmp_path / f"{command}.mcap"
    extra = ["--run", f"t{uuid.uuid4().hex[:6]}"] if command == "up" else []
    res = subprocess.run([*CLI, command, "fig6", "--steps", "12", "--log", str(log), *extra],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.splitlines()[-1] == f"  log: {log}", res.stdout  # the summary says where the run went
    seen = per_step(log)
    for k in range(12):
        assert seen[k]["pose"] == {0, 1, 2, 3}, (k, seen[k])
        assert seen[k]["waypoint"] == {0, 1, 2, 3}, (k, seen[k])
        assert seen[k]["targets"] >= 1 and seen[k]["report"] >= 1, (k, seen[k])
    info = log_info(log)
    topics = {c["topic"] for c in info["channels"]} if isinstance(info["channels"], list) else set(info["channels"])
    assert "/scene" in topics and "/report" in topics
    assert 0 < info["duration_s"] < 300  # one clock for every channel (the run took seconds)
    out = tmp_path / "fig.png"
    res = subprocess.run([*CLI, "plot", str(log), "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert image.imread(out).shape[:2] == (1000, 1600)


def test_plot_of_an_r3_run(tmp_path):
    log = tmp_path / "fig3.mcap"
    assert subprocess.run([*CLI, "sim", "fig3", "--steps", "5", "--log", str(log)], timeout=300).returncode == 0
    out = tmp_path / "fig3.png"
    res = subprocess.run([*CLI, "plot", str(log), "-o", str(out), "--width", "800", "--height", "600"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert image.imread(out).shape[:2] == (600, 800)


def test_sim_stopped_by_sigterm_leaves_a_complete_log(tmp_path):
    log = tmp_path / "sim.mcap"
    proc = subprocess.Popen([*CLI, "sim", "fig6", "--steps", "100000", "--log", str(log)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 20000):
            time.sleep(0.2)
        assert log.exists() and log.stat().st_size >= 20000, "the run never got going"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 128 + signal.SIGTERM
    finally:
        proc.kill()
        proc.wait()
    info = log_info(log)
    assert info["complete"], info["stopped"]
    assert max(per_step(log)) >= 1  # the steps it ran are in it
