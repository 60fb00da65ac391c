"""One code path (issue 14): a sim log and a lockstep log of the same scenario and seed are
the same log. `swarm up --mode lockstep` runs the world-sim, the coordinator and every agent
as processes on real zenoh (loopback, a free port); `swarm sim` runs the same node classes
on the in-process bus. Message by message: the same channels (modulo the run prefix), in
the same order, at the same offsets from the start, with the same payloads (positions to
1e-9; the measured solve time and the run's start and prefix may differ)."""

import json
import subprocess
import sys
import uuid
from collections import Counter

import numpy as np
import pytest

from logcompare import differences, entries
from swarm import protocol as P
from swarm.run.sim import run_sim
from swarm.run.summary import strip_timing, summarize
from swarm.scenario import load_scenario, shipped_scenarios

CLI = [sys.executable, "-m", "swarm.run.cli"]
STEPS = 30  # per scenario: enough for targets to move and the trust region to act, in seconds
# A run as processes starts one interpreter per agent: on the 2 cores CI has, a few dozen
# is the most that starts in seconds. Scenarios with more agents (large-socp; large-full and
# huge-full when they land) are chosen by agent count, not by name: up to 200 agents in the
# slow test below (150 processes take about a minute), beyond that not as processes at all
# (1000 interpreters do not fit one machine).
MAX_PROCESS_AGENTS, MAX_SLOW_PROCESS_AGENTS = 20, 200
_AGENTS = {n: load_scenario(n).n_agents for n in shipped_scenarios()}
SMALL = [n for n, count in _AGENTS.items() if count <= MAX_PROCESS_AGENTS]
LARGE = [n for n, count in _AGENTS.items() if MAX_PROCESS_AGENTS < count <= MAX_SLOW_PROCESS_AGENTS]


def lockstep_log(name: str, steps: int, path) -> dict:
    run = f"eq{uuid.uuid4().hex[:8]}"
    res = subprocess.run([*CLI, "up", name, "--steps", str(steps), "--mode", "lockstep", "--run", run,
                          "--log", str(path), "--json"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout)


def assert_same_log(sim_path, up_path) -> None:
    sim_meta, sim = entries(sim_path)
    up_meta, up = entries(up_path)
    assert sim_meta["clock"] == up_meta["clock"] == "sim"
    assert [(e.topic, e.encoding) for e in sim] == [(e.topic, e.encoding) for e in up]
    for i, (a, b) in enumerate(zip(sim, up)):
        assert a.offset_ns == b.offset_ns, (i, a.topic, a.offset_ns, b.offset_ns)
        diff = differences(a.payload, b.payload, atol=1e-9)
        assert not diff, (i, a.topic, diff[:5])


def assert_one_pose_per_step(path, n_agents: int, steps: int) -> None:
    """Poses 0..steps once per agent: no heartbeat re-send is in the log."""
    _, log = entries(path)
    poses = Counter((e.payload["agent_id"], e.payload["step"]) for e in log if e.topic.endswith("/pose"))
    assert set(poses.values()) == {1}
    assert sorted(poses) == [(i, k) for i in range(n_agents) for k in range(steps + 1)]


@pytest.mark.parametrize("name", SMALL)
def test_lockstep_log_equals_sim_log(tmp_path, name):
    sc = load_scenario(name)
    sc = sc.with_overrides(steps=min(STEPS, sc.steps))
    up_summary = lockstep_log(name, sc.steps, tmp_path / "up.mcap")
    sim = run_sim(sc, log=tmp_path / "sim.mcap", progress=False)
    assert_same_log(tmp_path / "sim.mcap", tmp_path / "up.mcap")
    assert_one_pose_per_step(tmp_path / "up.mcap", sc.n_agents, sc.steps)
    # and `swarm up --json` prints the summary `swarm sim --json` prints
    ref = strip_timing(summarize(sc, sim.reports, sim.agent_positions, sim.target_positions, truths=sim.truths))
    got = strip_timing(up_summary)
    assert not differences(got, json.loads(json.dumps(ref)), atol=1e-9)
    np.testing.assert_allclose(got["final"]["agent_positions"], sim.agent_positions, rtol=0, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("name", LARGE)
def test_lockstep_log_equals_sim_log_large(tmp_path, name):
    sc = load_scenario(name).with_overrides(steps=5)
    lockstep_log(name, sc.steps, tmp_path / "up.mcap")
    run_sim(sc, log=tmp_path / "sim.mcap", progress=False)
    assert_same_log(tmp_path / "sim.mcap", tmp_path / "up.mcap")


def test_two_sim_logs_differ_only_in_start_and_solve_time(tmp_path):
    """The comparison can fail: another seed is another log; the same seed the same log."""
    sc = load_scenario("fig8-ring").with_overrides(steps=3)
    run_sim(sc, log=tmp_path / "a.mcap", progress=False, start_ns=10**18)
    run_sim(sc, log=tmp_path / "b.mcap", progress=False, start_ns=2 * 10**18, run="other")
    run_sim(sc.with_overrides(seed=sc.seed + 1), log=tmp_path / "c.mcap", progress=False)
    assert_same_log(tmp_path / "a.mcap", tmp_path / "b.mcap")
    with pytest.raises(AssertionError):
        assert_same_log(tmp_path / "a.mcap", tmp_path / "c.mcap")


def test_a_sim_clock_log_replays_at_the_pace_of_its_steps(tmp_path):
    """Replay paces by log time: a sim-clock log plays step k at k * dt from the start."""
    from worldsim.replay import replay

    sc = load_scenario("fig7").with_overrides(steps=4)
    run_sim(sc, log=tmp_path / "sim.mcap", progress=False, start_ns=10**18)
    now, sent = [0.0], []

    def sleep(seconds):
        now[0] += seconds

    replay(lambda key, data: sent.append((now[0], P.decode(data).step)), tmp_path / "sim.mcap",
           clock=lambda: now[0], sleep=sleep)
    assert sent and all(t == pytest.approx(step * sc.dt, abs=1e-6) for t, step in sent)
