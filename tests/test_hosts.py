"""Several hosts (issue #17): three network namespaces on a bridge (tests/netns.py,
scripts/hosts.sh), a zenoh router on each, meshed (each lists the others), the world-sim and
the coordinator on host 1, agents 0-4 on host 2 and 5-9 on host 3, each agent a client of
its own host's router with the other routers as failover endpoints. Real processes, real
zenoh, the real solver, real MCAP files; only the namespaces' own addresses are used.

- lockstep over the mesh: the log equals `swarm sim`'s message by message (1e-9);
- a router killed mid-run (lockstep): its agents are on another router within 1 s, no step is
  lost, and the log still equals `swarm sim`'s;
- a partition (realtime): host 3's link down for 4 s: its agents hold, are reported lost
  within the lease while the rest is planned for, rejoin and are planned for again once the
  link is back; the log holds all of it.
"""

from __future__ import annotations

import time
import uuid

import pytest

import netns
from test_one_path import assert_one_pose_per_step, assert_same_log
from swarm.run.sim import run_sim
from swarm.scenario import load_scenario

SCENARIO = "fig8-ring"
HOST_AGENTS = {2: range(0, 5), 3: range(5, 10)}  # host -> agent ids


@pytest.fixture
def hosts(tmp_path):
    reason = netns.unavailable()
    if reason is not None:
        pytest.skip(reason)
    with netns.Hosts.made(3, tmp_path) as made:
        made.mesh()
        yield made


def start_run(hosts: netns.Hosts, run: str, steps: int, mode: str, log) -> None:
    """World-sim and coordinator on host 1, the agents on hosts 2 and 3."""
    common = ["--run", run, "--mode", mode, "--steps", str(steps)]
    hosts.role(1, "worldsim", ["worldsim", SCENARIO, *common, "--log", str(log),
                               "--connect", hosts.endpoints_for(1)])
    hosts.role(1, "coordinator", ["coordinator", SCENARIO, *common,
                                  "--connect", hosts.endpoints_for(1)])
    for host, ids in HOST_AGENTS.items():
        for i in ids:
            hosts.role(host, f"agent-{i}", ["agent", "--id", str(i), "--scenario", SCENARIO,
                                            "--run", run, "--mode", mode,
                                            "--connect", hosts.endpoints_for(host)])


def wait_worldsim(hosts: netns.Hosts, timeout_s: float) -> None:
    rc = hosts.procs["worldsim"].wait(timeout_s)
    assert rc == 0, hosts.output("worldsim")[-2000:]


def test_lockstep_over_three_hosts_equals_sim(hosts, tmp_path):
    steps = 30
    start_run(hosts, f"h{uuid.uuid4().hex[:8]}", steps, "lockstep", tmp_path / "up.mcap")
    wait_worldsim(hosts, 180)
    sc = load_scenario(SCENARIO).with_overrides(steps=steps)
    run_sim(sc, log=tmp_path / "sim.mcap", progress=False)
    assert_same_log(tmp_path / "sim.mcap", tmp_path / "up.mcap")
    assert_one_pose_per_step(tmp_path / "up.mcap", sc.n_agents, steps)


def kill_router(hosts: netns.Hosts, workdir, steps: int = 40, kill_at: int = 10,
                mode: str = "lockstep") -> dict:
    """A run; router 2 SIGKILLed once step ``kill_at`` is reported. What happened: ``killed``
    (wall clock), ``moved`` (agent -> s until it had a link to another router), ``reports``
    (the watcher's, host 1), ``table`` (netns.step_table of the log)."""
    run = f"h{uuid.uuid4().hex[:8]}"
    watch = netns.Watch(hosts, 1, run)
    start_run(hosts, run, steps, mode, workdir / "up.mcap")
    assert watch.wait(lambda e: e["kind"] == "report" and e["step"] >= kill_at, 120)
    victims = {f"agent-{i}": hosts.procs[f"agent-{i}"].pid for i in HOST_AGENTS[2]}
    assert all(hosts.addr(2) in hosts.routers_of(2)[pid] for pid in victims.values())
    hosts.procs["router-2"].kill()
    killed = time.time()
    moved = hosts.wait_moved(2, victims, away_from=hosts.addr(2))
    wait_worldsim(hosts, 120)
    watch.wait(lambda e: e["kind"] == "report" and e["step"] == steps - 1, 5)
    return {"killed": killed, "moved": moved, "reports": watch.reports(),
            "table": netns.step_table(workdir / "up.mcap")}


def test_killed_router_its_agents_fail_over_and_lockstep_still_equals_sim(hosts, tmp_path):
    steps = 40
    got = kill_router(hosts, tmp_path, steps)
    print("router 2 killed after step 10: its agents on another router after", got["moved"], "s")
    assert all(s is not None and s < 1.0 for s in got["moved"].values()), got["moved"]
    table = got["table"]  # the log's reports
    assert [r["step"] for r in table] == list(range(steps))  # no step lost
    assert all(r["agents"] == list(range(10)) and r["lost"] == [] for r in table)
    assert all(r["reports"] == 1 and r["waypoints"] == list(range(10)) for r in table)
    sc = load_scenario(SCENARIO).with_overrides(steps=steps)
    run_sim(sc, log=tmp_path / "sim.mcap", progress=False)
    assert_same_log(tmp_path / "sim.mcap", tmp_path / "up.mcap")


def partition(hosts: netns.Hosts, workdir, cut_s: float = 4.0, steps: int = 110,
              cut_at: int = 20) -> dict:
    """A realtime run; host 3's link down for ``cut_s`` once step ``cut_at`` is planned for
    the whole team. What happened: ``down``/``up`` (wall clock), ``table`` (netns.step_table
    of the log), ``summary`` (netns.fault_summary), ``local`` (the watcher on host 3)."""
    run = f"h{uuid.uuid4().hex[:8]}"
    watch = netns.Watch(hosts, 1, run)
    local = netns.Watch(hosts, 3, run, "watch-3", poses=True)  # on host 3: cut off with it
    start_run(hosts, run, steps, "realtime", workdir / "up.mcap")
    assert watch.wait(lambda e: e["kind"] == "report" and e["step"] >= cut_at
                      and len(e["agents"]) == 10, 120)
    hosts.link(3, up=False)
    down = time.time()
    time.sleep(cut_s)
    hosts.link(3, up=True)
    up = time.time()
    wait_worldsim(hosts, 60)
    table = netns.step_table(workdir / "up.mcap")
    summary = netns.fault_summary(table, range(10), HOST_AGENTS[3], down, up)
    return {"down": down, "up": up, "table": table, "summary": summary, "local": local}


def test_partition_agents_hold_are_lost_then_rejoin_and_the_log_holds_it(hosts, tmp_path):
    cut_s, lease_s, hold_s = 4.0, 2.0, 2.0  # the lease and the agents' waypoint timeout: defaults
    got = partition(hosts, tmp_path, cut_s)
    down, up, table, summary, local = (got[k] for k in ("down", "up", "table", "summary", "local"))
    print(f"partition of host 3 for {cut_s:g} s:", summary)
    # the log holds every step once, with a waypoint for every agent planned
    assert summary["missing_steps"] == summary["duplicate_steps"] == []
    assert summary["steps_short_of_waypoints"] == []
    # ... and on time: no router held the coordinator's messages back for long (with zenoh's
    # default runtime router 1 mostly did, from the lease's end until after the link was back:
    # 2.2-6.5 s; with swarm.transport.ROUTER_RUNTIME 0.03-0.5 s, once 1.2 s: docs/runtime.md)
    assert summary["delivery_lag_max_s"] < 1.5
    # host 3's agents are reported lost after the lease, the rest is planned for meanwhile.
    # (Not before lease - lease / 4: zenoh's keep-alives go out 4 times a lease, so the last
    # one through may be up to a quarter lease older than the cut, and `down` is stamped once
    # `ip link` returned. Seen under load: 1.998 s.)
    lost = summary["lost_after_s"]
    assert lost is not None and 0.75 * lease_s - 0.05 <= lost < lease_s + 1.0, lost
    lost_rows = [r for r in table if set(HOST_AGENTS[3]) <= set(r["lost"])]
    assert all(r["agents"] == list(HOST_AGENTS[2]) for r in lost_rows)
    assert len(lost_rows) >= 5 and all(down < r["t"] < up + 2.0 for r in lost_rows)
    # they rejoin and are planned for again, with every guarantee held (docs/runtime.md has
    # the times; here only that it happens, well before the run's end)
    assert summary["planned_again_after_s"] is not None and summary["planned_again_after_s"] < 2.0
    assert summary["held_again_after_s"] is not None
    assert table[-1]["agents"] == list(range(10))
    # cut off, host 3's agents hold position once their waypoint timeout has passed (seen on
    # host 3: every pose they send from then on, until a waypoint comes, is the same one)
    for i in HOST_AGENTS[3]:
        after = [e for e in local.poses(i) if e["t"] > down + hold_s]
        assert after, f"agent {i}: no pose seen on host 3 after the waypoint timeout"
        held = {tuple(e["position"]) for e in after if e["step"] == after[0]["step"]}
        assert len(held) == 1, (i, held)
        assert "holding position" in hosts.output(f"agent-{i}")


@pytest.mark.slow
def test_leader_host_cut_off_standby_elsewhere_takes_over_and_the_old_leader_steps_down(hosts, tmp_path):
    """Realtime, the leading coordinator alone on host 3, a standby on host 1 beside the
    world-sim, the 10 agents on host 2. Host 3's link down for 4 s: after the lease the standby
    leads (epoch 2) and plans every agent; once the link is back the old leader sees the later
    epoch and leaves (exit 3). The log holds every step once, none planned by the old leader
    after the cut, every later one by the standby."""
    from test_standby import logged_reports

    run, steps = f"h{uuid.uuid4().hex[:8]}", 100
    common = ["--run", run, "--mode", "realtime", "--steps", str(steps)]
    log = tmp_path / "up.mcap"
    watch = netns.Watch(hosts, 1, run)
    hosts.role(1, "worldsim", ["worldsim", SCENARIO, *common, "--log", str(log), "--connect", hosts.endpoints_for(1)])
    hosts.role(3, "first", ["coordinator", SCENARIO, *common, "--name", "first", "--connect", hosts.endpoint(3)])
    assert watch.wait(lambda e: e["kind"] == "token" and e["key"] == "coordinator/leader-1" and e["alive"], 60)
    hosts.role(1, "second", ["coordinator", SCENARIO, *common, "--name", "second", "--standby",
                             "--connect", hosts.endpoints_for(1)])
    assert watch.wait(lambda e: e["kind"] == "token" and e["key"] == "coordinator/second", 60)
    for i in range(10):
        hosts.role(2, f"agent-{i}", ["agent", "--id", str(i), "--scenario", SCENARIO, "--run", run,
                                     "--mode", "realtime", "--connect", hosts.endpoints_for(2)])
    assert watch.wait(lambda e: e["kind"] == "report" and e["step"] >= 20 and len(e["agents"]) == 10, 120)
    hosts.link(3, up=False)
    down = time.time()
    time.sleep(4.0)
    hosts.link(3, up=True)
    wait_worldsim(hosts, 90)
    assert hosts.procs["first"].wait(30) == 3, hosts.output("first")[-2000:]
    assert "epoch 2 leads" in hosts.output("first") or "no longer the leader" in hosts.output("first")
    assert hosts.procs["second"].wait(30) == 0, hosts.output("second")[-2000:]
    reports = logged_reports(log)
    assert sorted(reports) == list(range(steps)) and all(len(v) == 1 for v in reports.values())
    who = [reports[k][0].coordinator for k in range(steps)]
    switch = who.index("second")
    assert who == ["first"] * switch + ["second"] * (steps - switch)
    first_second = reports[switch][0]
    assert first_second.epoch == 2 and first_second.takeover_ms is not None
    took = first_second.t_ns / 1e9 - down
    print(f"leader's host cut off: the standby planned step {switch} {took:.2f} s after the cut "
          f"(lease 2 s), takeover_ms {first_second.takeover_ms:.0f}")
    assert 1.5 <= took < 4.0  # after the lease, before the link came back
    assert all(len(reports[k][0].agents) == 10 for k in range(switch, steps))
