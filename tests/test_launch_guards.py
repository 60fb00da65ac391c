"""`swarm up` checks a team before it starts a process: a team whose agent processes would not
fit in this machine's memory, or whose step the size guard refuses, is refused in one line
with nothing started; SIGTERM while the team is starting stops the starting too."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import uuid

import pytest

from swarm.errors import ScenarioError
from swarm.run import launch
from swarm.scenario import load_scenario
from test_runtime import run_processes, wait_gone

TEAM = """name = "team"
dim = 2
dt = 0.1
steps = 50
formulation = "socp"
[sensing]
standoff = 0.2
tolerance = 0.1
[agents]
speed = 0.2
random = {{ count = {count}, center = [0.0, 0.0], sigma = {sigma} }}
[[targets]]
position = [0.0, 0.0]
"""


def _team(tmp_path, count, sigma=30.0, extra=""):
    path = tmp_path / f"team-{count}.toml"
    path.write_text(TEAM.format(count=count, sigma=sigma) + extra)
    return path


def _up(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "swarm.run.cli", "up", *args], capture_output=True, text=True,
                          timeout=timeout)


def _refused_before_anything_started(tmp_path, path):
    run, logs = f"t{uuid.uuid4().hex[:8]}", tmp_path / "logs"
    # A refusal takes under a second; the short timeout bounds what a regression would start
    # (the agents die with their launcher: PR_SET_PDEATHSIG).
    out = _up(str(path), "--run", run, "--process-logs", str(logs), timeout=30)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    assert not logs.exists() and run_processes(run) == []  # no process was started
    return lines[0]


def test_a_team_whose_processes_do_not_fit_is_refused_before_any_starts(tmp_path):
    """20,000 agent processes need ~264 GiB of their own (13.5 MiB each): refused, not left to
    the kernel's OOM killer. The agents are spread out: the crowd guard has nothing to say."""
    path = _team(tmp_path, 20000)
    line = _refused_before_anything_started(tmp_path, path)
    assert line.startswith("swarm up: error: ") and str(path) in line and "agents:" in line
    assert "agents as processes on this machine" in line and "swarm sim" in line and line.endswith("got 20000")


def test_a_step_the_size_guard_refuses_is_refused_before_any_process_starts(tmp_path):
    """Before, the coordinator process refused it, after every agent process had started."""
    extra = '[network]\nq_min = 0.1\nq_max = 0.6\nmethod = "lmi"\n[collision]\nd_min = 0.01\n[solver]\nname = "CLARABEL"\n'
    path = _team(tmp_path, 150, sigma=0.3, extra=extra)
    line = _refused_before_anything_started(tmp_path, path)
    assert str(path) in line and "solver.name = 'CLARABEL'" in line and "at most" in line


SENSOR = ('[measurement]\nmodel = "range_bearing"\nsigma_range = 0.05\nsigma_bearing = 0.01\n'
          '[estimation]\nprocess_noise = 0.0005\ninitial_sigma = 0.1\n')


@pytest.mark.parametrize("available,refused", [(None, False), (2**40, False), (2 * 2**30, True)])
@pytest.mark.parametrize("sensor", [False, True])
def test_the_fleet_check_holds_the_processes_to_the_memory_available(tmp_path, available, refused, sensor):
    """200 agents: 2.6 GiB of their own, 4.3 GiB with a sensor (an agent with one loads numpy)."""
    sc = load_scenario(_team(tmp_path, 200, extra=SENSOR if sensor else ""))
    assert (sc.measurement is not None) == sensor
    if not refused:
        launch.check_fleet(sc, available)
        return
    with pytest.raises(ScenarioError) as err:
        launch.check_fleet(sc, available)
    each = launch.AGENT_SENSOR_PRIVATE_MIB if sensor else launch.AGENT_PRIVATE_MIB
    fit = int(launch.FLEET_SHARE * available / (each * 2**20))
    total = "~4 GiB" if sensor else "~3 GiB"  # 200 x 22 MiB = 4.3 GiB, 200 x 13.5 MiB = 2.6 GiB
    assert f"at most {fit:,} agents" in str(err.value) and f"{total}, with 2 GiB available" in str(err.value)
    assert f"~{each:g} MiB of its own" in str(err.value)
    launch.check_fleet(load_scenario(_team(tmp_path, fit, extra=SENSOR if sensor else "")), available)  # it fits


@pytest.mark.parametrize("sensor", [False, True])
def test_a_team_of_exactly_the_share_fits_and_one_agent_more_does_not(tmp_path, sensor):
    """The share is the most the processes may take: 200 agents in exactly FLEET_SHARE of the
    memory fit; 201 are refused, though they fit in all of it."""
    each = (launch.AGENT_SENSOR_PRIVATE_MIB if sensor else launch.AGENT_PRIVATE_MIB) * 2**20
    available = int(200 * each / launch.FLEET_SHARE)
    assert launch.FLEET_SHARE * available == 200 * each  # exactly the share, no rounding
    extra = SENSOR if sensor else ""
    launch.check_fleet(load_scenario(_team(tmp_path, 200, extra=extra)), available)
    assert 201 * each < available
    with pytest.raises(ScenarioError, match="at most 200 agents"):
        launch.check_fleet(load_scenario(_team(tmp_path, 201, extra=extra)), available)


def test_available_memory_is_read_from_the_kernel(tmp_path):
    got = launch.available_bytes()
    assert got is None or 2**26 < got < 2**50
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24683532 kB\nMemFree:        22682204 kB\nMemAvailable:   1000 kB\n")
    assert launch.available_bytes(str(meminfo)) == 1_024_000  # kB of 1024 bytes
    meminfo.write_text("MemAvailable:\n")  # a line without its value
    assert launch.available_bytes(str(meminfo)) is None
    meminfo.write_text("MemTotal:       24683532 kB\n")  # an old kernel: no MemAvailable
    assert launch.available_bytes(str(meminfo)) is None
    assert launch.available_bytes(str(tmp_path / "none")) is None


def test_sigterm_while_the_team_starts_stops_the_starting_and_every_process(tmp_path):
    """400 agent processes take tens of seconds to start on two cores; a signal in the middle
    ends the run: no more agents started, every process of the run gone."""
    run, logs = f"t{uuid.uuid4().hex[:8]}", tmp_path / "logs"
    proc = subprocess.Popen([sys.executable, "-m", "swarm.run.cli", "up", str(_team(tmp_path, 400)), "--run", run,
                             "--process-logs", str(logs)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and len(list(logs.glob("agent-*.log"))) < 10:
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    started = len(list(logs.glob("agent-*.log")))
    assert proc.returncode == 130 and "interrupted" in err, err
    assert 10 <= started < 400, started
    assert wait_gone(run) == []
