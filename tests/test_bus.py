"""swarm.bus.LocalBus (the in-process bus) and worldsim.steplog (one clock per log), pure:
no zenoh, no processes."""

from __future__ import annotations

import pytest

from swarm import membership
from swarm import protocol as P
from swarm.bus import LocalBus, key_matches
from worldsim.logtools import iter_messages, log_metadata
from worldsim.recorder import Recorder
from worldsim.steplog import StepLog, WallLog

RUN = "t"


def test_delivery_is_fifo_in_declaration_order_and_never_nested():
    bus, seen = LocalBus(), []

    def first(key, data):
        seen.append(("first", key, data))
        if data == b"1":
            bus.put("a/c", b"3")  # joins the queue's end: delivered after b"2"
            assert seen[-1] == ("first", key, data)  # nothing delivered inside put

    bus.subscribe("a/*", first)
    bus.subscribe("a/**", lambda key, data: seen.append(("second", key, data)))
    bus.subscribe("b/*", lambda key, data: seen.append(("other", key, data)))
    bus.put("a/b", b"1")
    bus.publisher("a/b").put(b"2")
    assert seen == []
    assert bus.drain() == 3
    assert seen == [("first", "a/b", b"1"), ("second", "a/b", b"1"), ("first", "a/b", b"2"),
                    ("second", "a/b", b"2"), ("first", "a/c", b"3"), ("second", "a/c", b"3")]


class _ScanBus:
    """The reference: every message matched against every subscription, every query against
    every token (what LocalBus did before it filed subscriptions by key expression)."""

    def __init__(self) -> None:
        self.subs, self.tokens, self.watchers, self.queue, self.n = {}, {}, {}, [], 0

    def subscribe(self, expr, cb):
        self.n += 1
        self.subs[self.n] = (expr, cb)
        return self.n

    def drain(self):
        while self.queue:
            key, data = self.queue.pop(0)
            for expr, cb in list(self.subs.values()):
                if key_matches(expr, key):
                    cb(key, data)

    def query(self, expr):
        return sorted(k for k, c in self.tokens.items() if c and key_matches(expr, k))


EXPRS = ["r/agent/1/pose", "r/agent/*/pose", "r/agent/*", "r/**", "r/agent/1/*", "r/*/1/pose",
         "r/alive/agent/*", "r/alive/agent/3", "r/alive/**", "x/*", "r/agent/2/pose", "r/*/1/*", "r/alive/*/*"]
KEYS = ["r/agent/1/pose", "r/agent/2/pose", "r/agent/1/waypoint", "r/agent/x", "r/world/clock",
        "r/alive/agent/3", "r/alive/agent/4", "r/alive/worldsim/0", "x/y"]


@pytest.mark.parametrize("seed", range(40))
def test_filed_subscriptions_deliver_exactly_what_matching_every_one_delivers(seed):
    """Random declarations, closes (also from inside a callback), puts and token changes: the
    same deliveries in the same order, the same token answers and watcher calls, as matching
    every subscription (the reference above)."""
    import random

    rng = random.Random(seed)
    bus, ref = LocalBus(), _ScanBus()
    got, want = [], []
    handles, ref_ids = [], []
    tokens = []

    def recorder(log, tag, on_bus):
        def cb(key, data):
            log.append((tag, key, data))
            if data == b"close-me" and on_bus is not None:
                on_bus()
        return cb

    for step in range(60):
        op = rng.random()
        if op < 0.3:
            expr, tag = rng.choice(EXPRS), step
            h_box, r_box = [], []
            handles.append(bus.subscribe(expr, recorder(got, tag, lambda: h_box[0].close())))
            h_box.append(handles[-1])
            ref_ids.append(ref.subscribe(expr, recorder(want, tag, lambda: ref.subs.pop(r_box[0], None))))
            r_box.append(ref_ids[-1])
        elif op < 0.4 and handles:
            i = rng.randrange(len(handles))
            handles[i].close()
            ref.subs.pop(ref_ids[i], None)
        elif op < 0.75:
            key = rng.choice(KEYS)
            data = b"close-me" if rng.random() < 0.1 else bytes([step])
            bus.put(key, data)
            ref.queue.append((key, data))
        elif op < 0.85:
            key = rng.choice(KEYS)
            tokens.append((key, bus.declare_token(key)))
            ref.tokens[key] = ref.tokens.get(key, 0) + 1
        elif tokens:
            key, handle = tokens.pop(rng.randrange(len(tokens)))
            handle.close()
            ref.tokens[key] -= 1
        if rng.random() < 0.3:
            bus.drain()
            ref.drain()
        for expr in EXPRS:
            assert bus.query_tokens(expr) == ref.query(expr), (seed, step, expr)
    bus.drain()
    ref.drain()
    assert got == want


def test_token_watchers_by_kind_of_key_expression():
    bus, seen = LocalBus(), []
    bus.declare_token("r/alive/agent/1")
    for expr in ("r/alive/agent/1", "r/alive/agent/*", "r/alive/**", "r/*/agent/1"):
        bus.watch_tokens(expr, lambda key, alive, e=expr: seen.append((e, key, alive)))
    two = bus.declare_token("r/alive/agent/2")
    two.close()
    assert seen == [("r/alive/agent/1", "r/alive/agent/1", True), ("r/alive/agent/*", "r/alive/agent/1", True),
                    ("r/alive/**", "r/alive/agent/1", True), ("r/*/agent/1", "r/alive/agent/1", True),
                    ("r/alive/agent/*", "r/alive/agent/2", True), ("r/alive/**", "r/alive/agent/2", True),
                    ("r/alive/agent/*", "r/alive/agent/2", False), ("r/alive/**", "r/alive/agent/2", False)]


def test_closed_subscription_and_latest_ring():
    bus, seen = LocalBus(), []
    handle = bus.subscribe("k", lambda key, data: seen.append(data))
    ring = bus.latest("k")
    for data in (b"1", b"2"):
        bus.put("k", data)
    bus.drain()
    assert ring.take() == ("k", b"2") and ring.take() is None  # only the newest, once
    handle.close()
    handle.close()  # idempotent
    bus.put("k", b"3")
    bus.drain()
    assert seen == [b"1", b"2"] and ring.take() == ("k", b"3")


def test_tokens_watched_with_history_and_membership_on_the_local_bus():
    bus = LocalBus()
    first = membership.declare_alive(bus, RUN, "agent", 0)
    gone = []
    watcher = membership.AliveWatcher(bus, RUN, "agent", on_gone=gone.append)
    assert watcher.alive() == {0}  # history: declared before the watcher
    second = membership.declare_alive(bus, RUN, "agent", 1)
    assert watcher.alive() == {0, 1} and membership.alive_members(bus, RUN, "agent") == {0, 1}
    first.close()
    assert watcher.alive() == {1} and gone == [0]
    with pytest.raises(membership.DuplicateIdError):
        membership.claim_id(bus, RUN, "agent", 1, settle_s=0)
    second.close()
    watcher.close()


def test_key_matches_zenoh_chunks():
    assert key_matches("swarm/r/agent/*/pose", "swarm/r/agent/12/pose")
    assert not key_matches("swarm/r/agent/*/pose", "swarm/r/agent/1/2/pose")
    assert key_matches("swarm/r/**", "swarm/r/world/clock") and not key_matches("swarm/x/**", "swarm/r/a")


# --------------------------------------------------------------------------- the log's clock
def _pose(i, k, t):
    return P.pose_key(RUN, i), P.AgentPose(i, k, t, (0.1 * i, 0.0), k - 1, 1.0).encode()


def _waypoint(i, k, t):
    return P.waypoint_key(RUN, i), P.Waypoint(i, k, t, (0.1 * i, 0.0)).encode()


def _report(k, t, agents):
    rows = tuple((0.1 * i, 0.0) for i in agents)
    return P.report_key(RUN), P.StepReport(k, t, "optimal", agents=agents, waypoints=rows).encode()


def _state(k, t):
    return [(P.clock_key(RUN), P.Clock(k, t, 10, "lockstep").encode()),
            (P.targets_key(RUN), P.TargetStates(k, t, ((0.0, 0.0),)).encode())]


@pytest.fixture
def recorder(tmp_path):
    rec = Recorder(tmp_path / "log.mcap", scenario_text="", scenario_name="x", run=RUN,
                   clock="sim", start_ns=1000, fsync="off").open()
    yield rec
    rec.close()


def _logged(rec):
    rec.close()
    return [(m.topic.rsplit("/", 2)[-2:], m.log_time) for m in iter_messages(rec.path)
            if m.message_encoding == "msgpack"]


def test_steplog_writes_a_step_in_the_order_of_a_step_at_simulated_time(recorder):
    log = StepLog(recorder, RUN, start_ns=1000, dt_ns=10)
    arrivals = [_report(0, 1000, (0, 1)), _pose(1, 1, 1010), _waypoint(1, 0, 1000), _pose(1, 0, 1000),
                *_state(0, 1000), _pose(0, 0, 1000), _pose(0, 0, 1000), _waypoint(0, 0, 1000),
                (P.pose_key(RUN, 3), b"\xc1garbage")]
    for key, data in arrivals:
        log.add(key, data)
    log.end_step(0, (0, 1))  # complete: written now
    assert log.wait_poses(0, (0, 1), 0.0)
    for key, data in [*_state(1, 1010), _pose(0, 1, 1010)]:
        log.add(key, data)
    log.close()
    assert log_metadata(recorder.path)["clock"] == "sim" and log_metadata(recorder.path)["start_ns"] == "1000"
    assert _logged(recorder) == [
        (["world", "clock"], 1000), (["world", "targets"], 1000), (["0", "pose"], 1000),
        (["1", "pose"], 1000), (["3", "pose"], 1000), (["0", "waypoint"], 1000),
        (["1", "waypoint"], 1000), (["coordinator", "report"], 1000),
        (["world", "clock"], 1010), (["world", "targets"], 1010), (["0", "pose"], 1010),
        (["1", "pose"], 1010)]  # the re-sent pose(0) of agent 0 is there once


def test_steplog_waits_for_a_late_pose_then_the_next_step_forces_it_out(recorder):
    log = StepLog(recorder, RUN, start_ns=1000, dt_ns=10)
    for key, data in [*_state(0, 1000), _pose(0, 0, 1000), _waypoint(0, 0, 1000), _waypoint(1, 0, 1000),
                      _report(0, 1000, (0, 1))]:
        log.add(key, data)
    log.end_step(0, (0, 1))
    assert not log.wait_poses(0, (0, 1), 0.0)  # agent 1's pose(0) is late: step 0 waits
    log.add(*_pose(1, 0, 1000))  # it comes: step 0 is written, agent 1 in its place
    assert log.wait_poses(0, (0, 1), 0.0)
    log.end_step(1, (0,))  # nothing of step 1 came
    log.end_step(2, (0,))  # step 1 written now, empty
    log.close()
    assert [t for t, _ in _logged(recorder)][:6] == [["world", "clock"], ["world", "targets"], ["0", "pose"],
                                                     ["1", "pose"], ["0", "waypoint"], ["1", "waypoint"]]


def test_steplog_final_poses_wait_for_the_last_report_in_the_log(recorder):
    """The world ends the last step on its own copy of the report; the log's copy may come
    after the final poses. Waiting for the final poses waits for it too, so the last step
    is written whole and the report stays in its step."""
    log = StepLog(recorder, RUN, start_ns=1000, dt_ns=10)
    for key, data in [*_state(0, 1000), _pose(0, 0, 1000), _waypoint(0, 0, 1000)]:
        log.add(key, data)
    log.end_step(0, (0,))  # the world has the report; the log has not
    for key, data in [*_state(1, 1010), _pose(0, 1, 1010)]:
        log.add(key, data)
    assert not log.wait_poses(1, (0,), 0.0)  # the final poses are in, step 0's report is not
    log.add(*_report(0, 1000, (0,)))
    assert log.wait_poses(1, (0,), 0.0)
    log.end_step(1, (0,), report=False)
    log.close()
    assert _logged(recorder) == [
        (["world", "clock"], 1000), (["world", "targets"], 1000), (["0", "pose"], 1000),
        (["0", "waypoint"], 1000), (["coordinator", "report"], 1000),
        (["world", "clock"], 1010), (["world", "targets"], 1010), (["0", "pose"], 1010)]


def test_wall_log_keeps_arrival_order_and_drops_resends(recorder):
    log = WallLog(recorder)
    for key, data in [_pose(0, 0, 5), _pose(0, 0, 5), _pose(0, 0, 6)]:
        log.add(key, data)
    log.end_step(0, (0,))
    times = [t for _, t in _logged(recorder)]
    assert len(times) == 2 and times[0] <= times[1] and times[0] > 10**18  # the wall clock
