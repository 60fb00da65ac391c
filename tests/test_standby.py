"""A hot standby coordinator (issue #17): real processes on a real router (loopback, a free
port). The leader is killed in the middle of a step, raced, or frozen past its lease; the
standby takes over, the run is complete in the log, every step has one plan, and a lockstep
run still equals ``swarm sim`` (the reports' who-planned fields aside)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections import Counter, defaultdict
from pathlib import Path

import pytest

from conftest import REPO, python_env, spawn_router, stop_process
from logcompare import differences, entries
from coordinator import leader
from swarm import membership
from swarm import protocol as P
from swarm import transport
from swarm.run.roles import DIE_AT_ENV
from swarm.run.sim import run_sim
from swarm.scenario import load_scenario
from worldsim.logtools import iter_messages

CLI = [sys.executable, "-m", "swarm.run.cli"]
WHO = frozenset({"coordinator", "epoch", "takeover_ms"})  # the report's who-planned fields


class Cluster:
    """A run whose roles are started by hand, and a listener on its bus: every report and
    every waypoint, with the time it came."""

    def __init__(self, tmp_path, scenario: str, steps: int, mode: str) -> None:
        self.tmp, self.scenario, self.steps, self.mode = tmp_path, scenario, steps, mode
        self.port = transport.free_port()
        self.router = spawn_router(self.port)
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.run = f"sb{uuid.uuid4().hex[:8]}"
        self.log = tmp_path / "run.mcap"
        self.procs: dict[str, subprocess.Popen] = {}
        self.session = transport.connect(transport.TransportOptions(connect=(self.endpoint,)))
        self.bus = transport.ZenohBus(self.session)
        self.cond = threading.Condition()
        self.reports: list[tuple[float, P.StepReport]] = []
        self.waypoints: list[tuple[float, P.Waypoint]] = []
        self.subs = [self.bus.subscribe(P.report_key(self.run), self._on_report),
                     self.bus.subscribe(P.all_agents_key(self.run, "waypoint"), self._on_waypoint)]

    def _on_report(self, _key, data) -> None:
        with self.cond:
            self.reports.append((time.monotonic(), P.decode(data, P.StepReport)))
            self.cond.notify_all()

    def _on_waypoint(self, _key, data) -> None:
        with self.cond:
            self.waypoints.append((time.monotonic(), P.decode(data, P.Waypoint)))

    def spawn(self, name: str, *args: str, env: dict | None = None) -> subprocess.Popen:
        err = open(self.tmp / f"{name}.log", "wb")
        self.procs[name] = subprocess.Popen([*CLI, *args], cwd=REPO, env={**python_env(), **(env or {})},
                                            stdout=subprocess.DEVNULL, stderr=err)
        return self.procs[name]

    def stderr(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def common(self) -> list[str]:
        return ["--run", self.run, "--connect", self.endpoint, "--mode", self.mode, "--steps", str(self.steps)]

    def worldsim(self) -> subprocess.Popen:
        return self.spawn("worldsim", "worldsim", self.scenario, "--log", str(self.log), *self.common())

    def coordinator(self, name: str, *flags: str, env: dict | None = None) -> subprocess.Popen:
        return self.spawn(name, "coordinator", self.scenario, "--name", name, *flags, *self.common(), env=env)

    def agents(self, n: int) -> None:
        for i in range(n):
            self.spawn(f"agent-{i}", "agent", "--id", str(i), "--scenario", self.scenario, "--run", self.run,
                       "--connect", self.endpoint, "--mode", self.mode, "--waypoint-timeout", "1.0")

    def tokens(self) -> set[str]:
        keys = self.bus.query_tokens(P.alive_prefix(self.run, "coordinator"), 1.0)
        return {k.rsplit("/", 1)[-1] for k in keys}

    def wait_token(self, member: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while member not in self.tokens():
            assert time.monotonic() < deadline, f"no coordinator token {member!r} after {timeout_s} s"
            time.sleep(0.1)

    def wait_report(self, predicate, timeout_s: float = 90.0) -> P.StepReport:
        with self.cond:
            ok = self.cond.wait_for(lambda: any(predicate(r) for _, r in self.reports), timeout_s)
            assert ok, f"no such report in {timeout_s} s; last {self.reports[-1:]}"
            return next(r for _, r in self.reports if predicate(r))

    def wait_exit(self, name: str, timeout_s: float = 120.0) -> int:
        return self.procs[name].wait(timeout_s)

    def close(self) -> None:
        for sub in self.subs:
            sub.close()
        self.session.close()
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)
        stop_process(self.router)


@pytest.fixture
def cluster(tmp_path):
    made = []

    def make(*args, **kw) -> Cluster:
        made.append(Cluster(tmp_path, *args, **kw))
        return made[-1]

    yield make
    for c in made:
        c.close()


def one_plan_per_step(c: Cluster) -> None:
    """No agent got two different waypoints for one step (equal re-sends are one plan)."""
    got = defaultdict(set)
    for _, wp in c.waypoints:
        got[(wp.agent_id, wp.step)].add(wp.position)
    assert not {k: v for k, v in got.items() if len(v) > 1}


def logged_reports(path) -> dict[int, list[dict]]:
    out = defaultdict(list)
    for m in iter_messages(path):
        if m.topic.endswith("/coordinator/report"):
            r = P.decode(m.data, P.StepReport)
            out[r.step].append(r)
    return out


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in WHO}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def assert_same_log_but_who(sim_path, up_path) -> None:
    """test_one_path's comparison, without the fields that say which coordinator planned."""
    _, sim = entries(sim_path)
    _, up = entries(up_path)
    assert [(e.topic, e.encoding) for e in sim] == [(e.topic, e.encoding) for e in up]
    for i, (a, b) in enumerate(zip(sim, up)):
        assert a.offset_ns == b.offset_ns, (i, a.topic, a.offset_ns, b.offset_ns)
        diff = differences(_strip(a.payload), _strip(b.payload), atol=1e-9)
        assert not diff, (i, a.topic, diff[:5])


def start_leader_and_standby(c: Cluster, die_at: str | None = None) -> None:
    c.worldsim()
    c.coordinator("first", env={DIE_AT_ENV: die_at} if die_at else None)
    c.wait_token("leader-1")
    c.coordinator("second", "--standby")
    c.wait_token("second")
    c.agents(load_scenario(c.scenario).n_agents)


# --------------------------------------------------------------------------- lockstep
@pytest.mark.parametrize("die_at", ["8:2"])
def test_lockstep_leader_killed_mid_step_standby_takes_over_at_that_step_and_equals_sim(
        cluster, tmp_path, die_at, scenario="fig6"):
    """The leader dies after 2 of the 4 waypoints of step 8: the standby, which planned every
    step in the shadow, publishes its plan of step 8 (the same one) and runs the rest."""
    steps = 16
    c = cluster(scenario, steps, "lockstep")
    start_leader_and_standby(c, die_at)
    assert c.wait_exit("worldsim") == 0, c.stderr("worldsim")[-2000:]
    assert c.wait_exit("second", 30) == 0, c.stderr("second")[-2000:]
    assert c.procs["first"].poll() == -signal.SIGKILL
    assert "differs from the leader's" not in c.stderr("second")
    sc = load_scenario(scenario).with_overrides(steps=steps)
    run_sim(sc, log=tmp_path / "sim.mcap", progress=False)
    assert_same_log_but_who(tmp_path / "sim.mcap", c.log)
    reports = logged_reports(c.log)
    assert sorted(reports) == list(range(steps)) and all(len(v) == 1 for v in reports.values())
    step = int(die_at.split(":")[0])
    who = [(reports[k][0].coordinator, reports[k][0].epoch) for k in range(steps)]
    assert who == [("first", 1)] * step + [("second", 2)] * (steps - step)
    takeover = reports[step][0].takeover_ms
    assert takeover is not None and all(reports[k][0].takeover_ms is None for k in range(steps) if k != step)
    one_plan_per_step(c)
    print(f"lockstep takeover at step {step}: {takeover:.0f} ms from the leader's loss to its waypoints")


@pytest.mark.slow
@pytest.mark.parametrize("die_at", ["5:0", "8:4"])
def test_lockstep_leader_killed_between_steps_or_before_its_report(cluster, tmp_path, die_at):
    """Before any waypoint of step 5, and after all of step 8's but before its report."""
    test_lockstep_leader_killed_mid_step_standby_takes_over_at_that_step_and_equals_sim(cluster, tmp_path, die_at)


@pytest.mark.slow
def test_lockstep_failover_of_an_estimation_run_equals_sim(cluster, tmp_path):
    """track-ring (the coordinator filters the agents' measurements): the standby's filter,
    fed the same measurements in the shadow, publishes the leader's estimates of step 8."""
    test_lockstep_leader_killed_mid_step_standby_takes_over_at_that_step_and_equals_sim(
        cluster, tmp_path, "8:2", scenario="track-ring")


def test_coordinators_started_at_once_only_one_publishes(cluster):
    """Three coordinators at once, no leader yet: one wins the election and publishes; the
    standbys publish nothing; a plain coordinator that loses is refused (exit 3, one line)."""
    steps = 10
    c = cluster("fig6", steps, "lockstep")
    c.worldsim()
    for name, flags in (("a", ("--standby",)), ("b", ("--standby",)), ("c", ())):  # -v: they say what they chose
        c.spawn(name, "-v", "coordinator", c.scenario, "--name", name, *flags, *c.common())
    # the agents (and so the run) only once each has chosen: a run of fig6 takes well under a
    # second, and a coordinator whose process started after it ended found no leader left
    deadline = time.monotonic() + 60.0
    for name in "abc":
        while not any(w in c.stderr(name) for w in ("leads run", "stands by", "already has a leading")):
            assert c.procs[name].poll() is None and time.monotonic() < deadline, c.stderr(name)[-2000:]
            time.sleep(0.05)
    c.agents(4)
    assert c.wait_exit("worldsim") == 0, c.stderr("worldsim")[-2000:]
    with c.cond:
        names = Counter(r.coordinator for _, r in c.reports)
        per_step = Counter((wp.agent_id, wp.step) for _, wp in c.waypoints)
    logs = "\n".join(f"--- {n}:\n{c.stderr(n)[-3000:]}" for n in "abc")
    assert len(names) == 1 and sum(names.values()) == steps, (names, logs)
    assert set(per_step.values()) == {1} and len(per_step) == 4 * steps, logs  # one waypoint per agent and step
    leader = next(iter(names))
    for name in "abc":
        status = c.wait_exit(name, 30)
        if name == leader:
            assert status == 0, c.stderr(name)[-2000:]
        elif name == "c":
            err = c.stderr("c")
            assert status == 3 and "already has a leading coordinator" in err and "Traceback" not in err
        else:
            assert status == 0, c.stderr(name)[-2000:]


@pytest.mark.slow
def test_a_coordinator_restarted_after_two_losses_claims_the_next_epoch(cluster):
    """The leader dies at step 5, its standby takes over and is SIGKILLed at step 10; a plain
    coordinator started then claims epoch 3 (above the world-sim's epoch mark), so the
    world-sim's epoch fence takes its reports and the run completes, one report a step."""
    steps = 20
    c = cluster("fig6", steps, "lockstep")
    start_leader_and_standby(c, "5:0")
    c.wait_report(lambda r: r.step >= 10 and r.coordinator == "second")
    c.procs["second"].kill()
    c.coordinator("third")
    assert c.wait_exit("worldsim") == 0, c.stderr("worldsim")[-2000:]
    reports = logged_reports(c.log)
    assert sorted(reports) == list(range(steps)) and all(len(v) == 1 for v in reports.values())
    assert reports[steps - 1][0].coordinator == "third" and reports[steps - 1][0].epoch == 3
    one_plan_per_step(c)


@pytest.mark.slow
def test_lockstep_frozen_leader_is_fenced_and_the_run_still_equals_sim(cluster, tmp_path):
    """Lockstep: SIGSTOP the leader past its lease, SIGCONT it once the standby leads. The
    zombie publishes nothing more and leaves; the standby took over at the step the leader
    did not finish, with the leader's plan, so the log still equals sim's."""
    steps = 30
    c = cluster("fig6", steps, "lockstep")
    start_leader_and_standby(c)
    c.wait_report(lambda r: r.step >= 5)
    c.procs["first"].send_signal(signal.SIGSTOP)
    c.wait_report(lambda r: r.coordinator == "second", 30)
    time.sleep(0.3)
    c.procs["first"].send_signal(signal.SIGCONT)
    assert c.wait_exit("worldsim") == 0, c.stderr("worldsim")[-2000:]
    assert c.wait_exit("first", 30) == 3 and "Traceback" not in c.stderr("first")
    reports = logged_reports(c.log)
    assert sorted(reports) == list(range(steps)) and all(len(v) == 1 for v in reports.values())
    with c.cond:
        steps_of = Counter(r.step for _, r in c.reports)
    assert set(steps_of.values()) == {1}
    run_sim(load_scenario("fig6").with_overrides(steps=steps), log=tmp_path / "sim.mcap", progress=False)
    assert_same_log_but_who(tmp_path / "sim.mcap", c.log)


# --------------------------------------------------------------------------- realtime
def test_realtime_leader_killed_mid_step_standby_takes_over_and_reports_the_partial_step(cluster):
    """Realtime: the leader dies after 2 of the 4 waypoints of step 15. The standby reports
    that step as it went out (failover:partial), plans from step 16 on, every step has one
    report in the log, and no agent gets two plans for a step."""
    steps, k = 40, 15
    c = cluster("fig6", steps, "realtime")
    start_leader_and_standby(c, f"{k}:2")
    assert c.wait_exit("worldsim", 120) == 0, c.stderr("worldsim")[-2000:]
    assert c.procs["first"].poll() == -signal.SIGKILL
    reports = logged_reports(c.log)
    assert sorted(reports) == list(range(steps)) and all(len(v) == 1 for v in reports.values())
    partial = reports[k][0]
    assert partial.status == "failover:partial" and len(partial.agents) == 2 and partial.coordinator == "second"
    assert [reports[j][0].coordinator for j in range(steps)] == ["first"] * k + ["second"] * (steps - k)
    first_new = reports[k + 1][0]
    assert first_new.takeover_ms is not None and first_new.agents == (0, 1, 2, 3)
    one_plan_per_step(c)
    with c.cond:
        last_old = max(t for t, wp in c.waypoints if wp.step == k)
        first_wp = min(t for t, wp in c.waypoints if wp.step == k + 1)
    # the leader died 0.3 s after its last waypoint (the fault point waits for zenoh to send)
    print(f"realtime takeover: {first_new.takeover_ms:.0f} ms from the leader's loss to the first "
          f"waypoint of the new leader; {1e3 * (first_wp - last_old) - 300:.0f} ms from its death, seen here")


def test_frozen_leader_is_fenced_after_its_lease(cluster):
    """SIGSTOP the leader past its lease: the standby takes over; SIGCONT: the old leader
    (a zombie) publishes nothing more and leaves (exit 3, one line)."""
    steps = 120
    c = cluster("fig6", steps, "realtime")
    start_leader_and_standby(c)
    c.wait_report(lambda r: r.step >= 10)
    c.procs["first"].send_signal(signal.SIGSTOP)
    stopped = time.monotonic()
    c.wait_report(lambda r: r.coordinator == "second", 30)
    time.sleep(0.5)
    resumed = time.monotonic()
    c.procs["first"].send_signal(signal.SIGCONT)
    time.sleep(1.5)
    with c.cond:
        after = [r for t, r in c.reports if t > resumed]
        took = min(t for t, r in c.reports if r.coordinator == "second")
        steps_of = Counter(r.step for _, r in c.reports)
    assert after and all(r.coordinator == "second" for r in after), Counter(r.coordinator for r in after)
    assert set(steps_of.values()) == {1}, [s for s, n in steps_of.items() if n > 1]
    one_plan_per_step(c)
    assert c.wait_exit("first", 30) == 3
    err = c.stderr("first")
    assert ("no longer the leader" in err or "lost the lead" in err) and "Traceback" not in err
    print(f"frozen leader: the standby planned {took - stopped:.2f} s after the SIGSTOP (lease 2 s)")


@pytest.mark.parametrize("name", ["a b", "leader-2", "leader", "7"])
def test_a_bad_coordinator_name_is_one_line(name):
    res = subprocess.run([*CLI, "coordinator", "fig6", "--name", name, "--connect", "tcp/127.0.0.1:1",
                          "--connect-timeout", "1"], capture_output=True, text=True, timeout=60, cwd=REPO,
                         env=python_env())
    assert res.returncode == 2 and "--name" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


# --------------------------------------------------------------------------- the election itself
def _buses(router: str, n: int):
    opts = transport.TransportOptions(connect=(router,), open_timeout_s=10)
    sessions = [transport.connect(opts) for _ in range(n)]
    return sessions, [transport.ZenohBus(s) for s in sessions]


def _eventually(check, timeout_s: float = 5.0) -> bool:
    """Whether check() holds within timeout_s (a token takes a moment to reach the others)."""
    deadline = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def test_claims_of_different_epochs_at_once_have_one_winner(router):
    """Two standbys that saw different epochs (one had seen epoch 1's token, one not) claim at
    once, epochs 1 and 2: they claim the one election id, so exactly one wins (when each epoch
    was its own id both won, and the run had two leaders)."""
    sessions, buses = _buses(router, 2)
    try:
        for attempt in range(4):
            run = f"el{uuid.uuid4().hex[:6]}"
            gate, won = threading.Barrier(2), [None, None]

            def claim(i):
                gate.wait()
                won[i] = leader.claim_leadership(buses[i], run, epoch=1 + i, settle_s=leader.START_SETTLE_S)

            threads = [threading.Thread(target=claim, args=(i,)) for i in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(30)
            winners = [w for w in won if w is not None]
            assert len(winners) == 1, (attempt, won)
            assert _eventually(lambda: leader.leader_epochs(buses[0], run) == [winners[0].epoch])
            winners[0].close()
    finally:
        for s in sessions:
            s.close()


def test_a_winner_that_meets_an_earlier_claim_late_steps_back(router, monkeypatch):
    """A claim that arrives after the winner's settle but carries an earlier stamp (its token
    was slow on a loaded machine): the winner's re-check sees it, and try_lead steps back."""
    sessions, buses = _buses(router, 2)
    try:
        run = f"el{uuid.uuid4().hex[:6]}"
        won = leader.claim_leadership(buses[0], run, epoch=1)
        assert won is not None and won.claim.still_first(buses[0])
        early = buses[1].declare_token(P.claim_key(run, "coordinator", leader.ELECTION, "1-early"))
        assert _eventually(lambda: not won.claim.still_first(buses[0]))
        early.close()
        assert _eventually(lambda: won.claim.still_first(buses[0]))
        won.close()
        # the same through try_lead: the rival's earlier claim arrives just after claim_id's check
        run = f"el{uuid.uuid4().hex[:6]}"
        watch, held = leader.LeaderWatch(buses[0], run), []
        real = membership.claim_id

        def slow_rival(*args, **kw):
            won = real(*args, **kw)
            held.append(buses[1].declare_token(P.claim_key(run, "coordinator", leader.ELECTION, "1-early")))
            time.sleep(0.1)
            return won

        monkeypatch.setattr(membership, "claim_id", slow_rival)
        try:
            assert leader.try_lead(buses[0], run, watch) is None
            time.sleep(0.1)
            assert leader.leader_epochs(buses[0], run) == [] and held
        finally:
            watch.close()
    finally:
        for s in sessions:
            s.close()


# --------------------------------------------------------------------------- swarm up --standby
def _pid_of(*words: str) -> int | None:
    """The process whose command line holds every one of ``words`` (under /proc)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        args = [a.decode(errors="replace") for a in argv]
        if all(w in args for w in words):
            return int(entry.name)
    return None


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the leader's process under /proc")
def test_swarm_up_standby_survives_the_leader_and_still_equals_sim(tmp_path):
    """`swarm up --standby`: two coordinators, one elected; the leader SIGKILLed after step 5's
    report; the launcher says so once, the standby runs the rest, `swarm up` exits 0, and the
    log equals `swarm sim` but for who planned (without --standby the same kill ends the run)."""
    steps, run, port = 16, f"ups{uuid.uuid4().hex[:6]}", transport.free_port()
    log = tmp_path / "up.mcap"
    up = subprocess.Popen([*CLI, "up", "fig6", "--mode", "lockstep", "--standby", "--steps", str(steps),
                           "--run", run, "--port", str(port), "--log", str(log), "--json",
                           "--process-logs", str(tmp_path / "procs")],
                          cwd=REPO, env=python_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: dict[int, P.StepReport] = {}
    cond = threading.Condition()

    def on_report(_key, data):
        r = P.decode(data, P.StepReport)
        with cond:
            seen.setdefault(r.step, r)
            cond.notify_all()

    try:
        session = None
        deadline = time.monotonic() + 60
        while session is None and time.monotonic() < deadline:
            try:
                session = transport.connect(transport.TransportOptions(connect=(f"tcp/127.0.0.1:{port}",),
                                                                       open_timeout_s=2))
            except transport.TransportError:
                time.sleep(0.2)
        assert session is not None, "the launcher's router never came up"
        sub = transport.ZenohBus(session).subscribe(P.report_key(run), on_report)
        with cond:
            assert cond.wait_for(lambda: 5 in seen, 120), sorted(seen)
            leader_name = seen[5].coordinator
        assert leader_name in ("coordinator", "standby")
        pid = _pid_of("coordinator", "--name", leader_name, run)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        out, err = up.communicate(timeout=120)
        sub.close()
        session.close()
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
    assert up.returncode == 0, err[-3000:]
    other = "standby" if leader_name == "coordinator" else "coordinator"
    assert f"swarm up: {leader_name} ended (exit -9)" in err and f"{other} goes on" in err, err[-3000:]
    assert err.count("goes on") == 1 and "Traceback" not in err
    assert json.loads(out)["steps"] == steps
    reports = logged_reports(log)
    assert sorted(reports) == list(range(steps)) and all(len(v) == 1 for v in reports.values())
    names = [reports[k][0].coordinator for k in range(steps)]
    switch = names.index(other)
    assert switch >= 6 and names == [leader_name] * switch + [other] * (steps - switch)
    sc = load_scenario("fig6").with_overrides(steps=steps)
    run_sim(sc, log=tmp_path / "sim.mcap", progress=False)
    assert_same_log_but_who(tmp_path / "sim.mcap", log)


def test_without_standby_the_loss_of_the_coordinator_ends_swarm_up():
    """The rule `swarm up` stops by: a dead coordinator is fatal unless another one runs."""
    from swarm.run.launch import fatal_deaths

    both = ["router", "worldsim", "coordinator", "standby", "agent-0"]
    assert fatal_deaths([("coordinator", -9)], both) == []
    assert fatal_deaths([("agent-0", 1)], both) == []
    assert fatal_deaths([("coordinator", -9), ("standby", 3)], both) == [("coordinator", -9), ("standby", 3)]
    assert fatal_deaths([("worldsim", 1)], both) == [("worldsim", 1)]
    one = ["router", "worldsim", "coordinator", "agent-0"]
    assert fatal_deaths([("coordinator", -9)], one) == [("coordinator", -9)]
