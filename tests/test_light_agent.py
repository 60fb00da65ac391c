"""Light agents (issue #17): an agent process of a run imports only what it needs — no numpy,
cvxpy, scipy or matplotlib — so that hundreds fit on one machine.

The check runs the real path: `swarm up` (its router, world-sim, coordinator and agent
processes on loopback) with PYTHONPROFILEIMPORTTIME=1 in the environment, which every child
inherits, so each agent's own stderr (``--process-logs``) lists every module that process
imported, at start and during the run. The agent flags `swarm up` passes (its start, speed
and Δt as numbers) keep the bits of the scenario's values.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import time
import uuid

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import REPO, python_env
from swarm import agent_main
from swarm.kinematics import step_toward_all
from swarm.point import step_toward_point
from swarm.run.launch import agent_args
from swarm.scenario import load_scenario

HEAVY = ("numpy", "scipy", "cvxpy", "matplotlib", "clarabel")
_IMPORT_LINE = re.compile(r"^import time:\s+\d+ \|\s+\d+ \|(\s*)(\S+)\s*$")


def imported(log_text: str) -> set[str]:
    """The modules a process imported, from its ``-X importtime`` lines."""
    return {m.group(2) for line in log_text.splitlines() if (m := _IMPORT_LINE.match(line))}


def test_agent_processes_of_a_run_import_no_numpy(tmp_path):
    logs = tmp_path / "logs"
    env = {**python_env(), "PYTHONPROFILEIMPORTTIME": "1"}
    run = f"light{uuid.uuid4().hex[:8]}"
    done = subprocess.run([sys.executable, "-m", "swarm.run.cli", "up", "fig7", "--steps", "3", "--run", run,
                           "--process-logs", str(logs), "--json"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert len(json.loads(done.stdout)["history"]) == 3
    agent_logs = sorted(logs.glob("agent-*.log"))
    assert len(agent_logs) == load_scenario("fig7").n_agents
    for path in agent_logs:
        mods = imported(path.read_text(errors="replace"))
        assert {"zenoh", "msgpack", "swarm.agent_main", "swarm.agent"} <= mods, path.name  # the parse works
        heavy = sorted(m for m in mods if m.split(".")[0] in HEAVY)
        assert not heavy, f"{path.name} imported {heavy[:5]}"
    # the same hook sees numpy where it is loaded: the coordinator's process
    assert "numpy" in imported((logs / "coordinator.log").read_text(errors="replace"))


def _parsed(flags: list[str]):
    return agent_main.build_parser().parse_args([*flags, "--run", "r"])


def test_agent_flags_carry_the_scenarios_bits():
    """Random starts (large-socp, re-drawn with a seed), negative coordinates, 3-D (fig3): the
    numbers the launcher writes parse back to the same floats, and no scenario is read."""
    for name, seed in (("large-socp", 7), ("fig3", None), ("fig8-cross", None)):
        sc = load_scenario(name).with_overrides(seed=seed)
        for i in range(sc.n_agents):
            ns = _parsed(agent_args(sc, name, i, seed))
            assert ns.scenario is None and ns.agent_id == i
            assert ns.position == tuple(float(x) for x in sc.agents.initial_positions[i])
            assert ns.speed == float(sc.agents.speeds[i]) and ns.dt == sc.dt
        assert any(x < 0 for p in sc.agents.initial_positions for x in p)  # "--position=-0.9,..." parses


def test_a_sensing_agent_gets_the_scenario():
    sc = load_scenario("track-bearing")
    ns = _parsed(agent_args(sc, "track-bearing", 2, 5))
    assert (ns.scenario, ns.seed, ns.position, ns.agent_id) == ("track-bearing", 5, None, 2)


_coord = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.integers(2, 3).flatmap(lambda d: st.tuples(st.lists(_coord, min_size=d, max_size=d),
                                                     st.lists(_coord, min_size=d, max_size=d))),
       st.floats(0, 2e3, allow_nan=False))
def test_the_agents_step_is_a_row_of_the_teams_bit_for_bit(pw, reach):
    p, w = pw
    got = step_toward_point(tuple(p), tuple(w), reach)
    team = step_toward_all(np.array([p]), np.array([w]), reach)[0]
    assert type(got) is tuple and all(type(x) is float for x in got)
    assert np.array_equal(np.array(got), team)


def test_the_agents_step_names_a_bad_input():
    for args, name in ((((0.0, math.nan), (0.0, 0.0), 1.0), "position"), (((0.0, 0.0), (1.0,), 1.0), "waypoint"),
                       (((0.0, 0.0), (1.0, 0.0), -1.0), "max_step"), ((("a", 0.0), (1.0, 0.0), 1.0), "position"),
                       (((True, 0.0), (1.0, 0.0), 1.0), "position"), (((), (), 1.0), "position")):
        try:
            step_toward_point(*args)
        except ValueError as exc:
            assert str(exc).startswith(f"{name}: expected"), exc
        else:
            raise AssertionError(f"no error for {args}")


def test_a_lockstep_agent_backs_off_its_resends_and_restarts_on_a_waypoint(router):
    """A real agent process on a real router: with the run started and no waypoint, it re-sends
    its unchanged pose ever more rarely (after 0.05 s, 0.1 s more, 0.2 s more, ... up to 1 s),
    not every 0.05 s (50 re-sends in 2.5 s, which at 400 agents flooded the coordinator); once
    waypoints move it on at a quick pace, the next re-send comes again after a short gap."""
    from swarm import protocol as P
    from swarm import transport

    run = f"hb{uuid.uuid4().hex[:8]}"
    poses: list[tuple[float, P.AgentPose]] = []
    opts = transport.TransportOptions(connect=(router,))
    with transport.open_session(opts) as session:
        sub = session.declare_subscriber(P.pose_key(run, 0), lambda s: poses.append(
            (time.monotonic(), P.decode(s.payload.to_bytes(), P.AgentPose))))
        agent = subprocess.Popen([sys.executable, "-m", "swarm.run.cli", "agent", "--id", "0", "--position=0.5,-0.25",
                                  "--speed", "1", "--dt", "0.1", "--run", run, "--connect", router],
                                 cwd=REPO, env=python_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 60
            bus = transport.ZenohBus(session)
            while not bus.query_tokens(P.alive_key(run, "agent", 0), 0.5) and time.monotonic() < deadline:
                time.sleep(0.05)  # until the agent has claimed its id
            start_ns = time.time_ns()
            token = session.liveliness().declare_token(P.run_start_key(run, start_ns))
            while not poses and time.monotonic() < deadline:
                time.sleep(0.02)
            assert poses, "no pose(0) after the run started"
            time.sleep(2.5)
            quiet = [t for t, p in poses if p.step == 0]
            assert 3 <= len(quiet) <= 12, f"{len(quiet)} poses of step 0 in 2.5 s"
            gaps = [b - a for a, b in zip(quiet, quiet[1:])]
            assert gaps[-1] > 0.4 and gaps[-1] > 2 * gaps[0], gaps
            for k in range(5):  # five steps 0.05 s apart: the run's pace
                session.put(P.waypoint_key(run, 0), P.Waypoint(0, k, start_ns + k * 10**8, (0.5, -0.2)).encode())
                time.sleep(0.05)
            time.sleep(2.5)
            moved = [t for t, p in poses if p.step == 5]  # the fresh pose(5), then its re-sends
            assert len(moved) >= 3, f"{len(moved)} poses of step 5 within 2.5 s of its waypoint"
            gaps = [b - a for a, b in zip(moved[1:], moved[2:])]
            assert min(gaps) < 0.5, gaps  # the back-off started again (not 1 s apart)
            token.undeclare()
        finally:
            sub.undeclare()
            agent.terminate()
            agent.wait(10)


def test_a_closed_agent_link_publishes_nothing():
    """The run's end: a waypoint (or the world's truth) delivered while the link closes is
    dropped, not put on a closing session (zenoh's "session closed" traceback, seen at 200
    agents)."""
    from swarm import protocol as P
    from swarm.agent import AgentLink, AgentNode
    from swarm.bus import LocalBus

    bus = LocalBus()
    for mode in P.RUN_MODES:
        node = AgentNode(0, (0.0, 0.0), 1.0, 0.1, mode)
        node.set_start(0)
        link = AgentLink(node, bus, "closing")
        link.on_waypoint(P.Waypoint(0, 0, 0, (0.05, 0.0)).encode())
        assert bus.pending() == 1  # open: the waypoint is answered with a pose
        bus.drain()
        link.close()
        link.on_waypoint(P.Waypoint(0, 1, 10**8, (0.1, 0.0)).encode())
        link._publish(time.monotonic(), resend=True)
        assert bus.pending() == 0, mode
