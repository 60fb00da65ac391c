"""swarm.transport against a real router process on 127.0.0.1 (see conftest.router)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from conftest import REPO, free_port, python_env, spawn_router, stop_process
from swarm import membership, protocol, transport
from swarm.protocol import AgentPose

HOLDER = """
import sys, time
from swarm import membership, transport
opts = transport.TransportOptions(connect=(sys.argv[1],), open_timeout_s=10)
with transport.open_session(opts) as session:
    token = membership.declare_alive(session, sys.argv[2], "agent", int(sys.argv[3]))
    print("ready", flush=True)
    time.sleep(60)
"""


def _opts(endpoint: str, **kw) -> transport.TransportOptions:
    return transport.TransportOptions(connect=(endpoint,), open_timeout_s=10, **kw)


def _holder(endpoint: str, run: str, agent_id: int) -> subprocess.Popen:
    """A separate process holding alive/agent/{agent_id}; returns once it is declared."""
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, endpoint, run, str(agent_id)],
                            cwd=REPO, env=python_env(), stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def test_make_config_sets_the_documented_keys():
    opts = transport.TransportOptions(connect=("tcp/127.0.0.1:1234",), lease_ms=1500)
    conf = transport.make_config(opts)
    assert json.loads(conf.get_json("mode")) == "client"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1234"]
    assert json.loads(conf.get_json("listen/endpoints")) == []
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 1500


def test_options_from_flags():
    parser = argparse.ArgumentParser()
    transport.add_transport_arguments(parser)
    ns = parser.parse_args(["--connect", "tcp/127.0.0.1:1,tcp/127.0.0.1:2", "--connect",
                            "tcp/127.0.0.1:3", "--lease-ms", "900", "--connect-timeout", "4"])
    opts = transport.options_from_args(ns)
    assert opts.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2", "tcp/127.0.0.1:3")
    assert (opts.mode, opts.lease_ms, opts.open_timeout_s) == ("client", 900, 4.0)
    assert not opts.multicast_scouting
    assert transport.options_from_args(parser.parse_args([])).connect == (
        transport.DEFAULT_ENDPOINT,)


@pytest.mark.parametrize("kw, field", [({"mode": "mesh"}, "mode"), ({"lease_ms": 0}, "lease_ms"),
                                       ({"connect": ("127.0.0.1:7447",)}, "connect"),
                                       ({"open_timeout_s": -1}, "open_timeout_s")])
def test_bad_options_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        transport.TransportOptions(**kw)


def test_two_clients_exchange_a_message(router):
    pose = AgentPose(1, 2, 3, (0.5, 0.25), 1, 1.0)
    got: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample):
        got.append(sample.payload.to_bytes())
        arrived.set()

    with transport.open_session(_opts(router)) as a, transport.open_session(_opts(router)) as b:
        sub = b.declare_subscriber(protocol.all_poses_key("t1"), on_sample)
        deadline = time.monotonic() + 5
        while not arrived.is_set() and time.monotonic() < deadline:
            a.put(protocol.pose_key("t1", 1), pose.encode())  # until the route exists
            arrived.wait(0.1)
        sub.undeclare()
    assert got and protocol.decode(got[0], AgentPose) == pose


def test_watcher_sees_a_sigkilled_process_vanish_within_1s(router):
    gone_at: dict[int, float] = {}
    with transport.open_session(_opts(router)) as session:
        watcher = membership.AliveWatcher(session, "t2", "agent",
                                         on_gone=lambda i: gone_at.setdefault(i, time.monotonic()))
        proc = _holder(router, "t2", 4)
        try:
            assert watcher.wait_for(lambda ids: 4 in ids, 5.0)
            killed = time.monotonic()
            os.kill(proc.pid, signal.SIGKILL)
            assert watcher.wait_for(lambda ids: 4 not in ids, 1.0), "token still alive after 1 s"
            assert gone_at[4] - killed < 1.0
        finally:
            stop_process(proc)
        watcher.close()


def test_watcher_sees_a_hung_process_go_after_the_lease(router):
    with transport.open_session(_opts(router)) as session:
        watcher = membership.AliveWatcher(session, "t3", "agent")
        proc = _holder(router, "t3", 2)
        try:
            assert watcher.wait_for(lambda ids: 2 in ids, 5.0)
            os.kill(proc.pid, signal.SIGSTOP)
            stopped = time.monotonic()
            assert not watcher.wait_for(lambda ids: 2 not in ids, 1.0), "gone before the lease"
            assert watcher.wait_for(lambda ids: 2 not in ids, 3.0), "hung process never gone"
            assert 1.0 < time.monotonic() - stopped < 4.0
        finally:
            os.kill(proc.pid, signal.SIGCONT)
            stop_process(proc)
        watcher.close()


def test_duplicate_id_refused(router):
    with transport.open_session(_opts(router)) as a, transport.open_session(_opts(router)) as b:
        with membership.claim_id(a, "t4", "agent", 5) as claim:
            assert claim.member_id == 5
            with pytest.raises(transport.DuplicateIdError, match="agent id 5 is already taken"):
                membership.claim_id(b, "t4", "agent", 5)
            assert membership.alive_members(b, "t4", "agent") == {5}
        time.sleep(0.2)
        with membership.claim_id(b, "t4", "agent", 5):  # free again once released
            pass


def test_duplicate_id_held_by_another_process_refused(router):
    proc = _holder(router, "t5", 1)
    try:
        with transport.open_session(_opts(router)) as session:
            with pytest.raises(transport.DuplicateIdError):
                membership.claim_id(session, "t5", "agent", 1)
            with membership.claim_agent_id(session, "t5") as claim:
                assert claim.member_id == 0
    finally:
        stop_process(proc)


def test_concurrent_auto_claims_get_distinct_ids(router):
    sessions = [transport.connect(_opts(router)) for _ in range(6)]
    claims: list[membership.IdClaim] = []
    lock = threading.Lock()

    def claim(session):
        got = membership.claim_agent_id(session, "t6")
        with lock:
            claims.append(got)

    try:
        threads = [threading.Thread(target=claim, args=(s,)) for s in sessions]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        assert sorted(c.member_id for c in claims) == list(range(6))
        assert membership.alive_members(sessions[0], "t6", "agent") == set(range(6))
    finally:
        for s in sessions:
            s.close()


def test_no_router_logs_retry_line_and_gives_up(caplog):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    opts = transport.TransportOptions(connect=(endpoint,), open_timeout_s=1.0)
    started = time.monotonic()
    with caplog.at_level(logging.WARNING, logger="swarm.transport"):
        with pytest.raises(transport.TransportError, match="cannot reach router at"):
            with transport.open_session(opts):
                pass
    elapsed = time.monotonic() - started
    assert 0.9 < elapsed < 3.0
    retries = [r.getMessage() for r in caplog.records if "retrying in" in r.getMessage()]
    assert retries and retries[0].startswith(f"cannot reach router at {endpoint}: retrying in")


def test_client_started_before_the_router_connects_when_it_comes():
    port = free_port()
    result: dict[str, object] = {}

    def client():
        opts = transport.TransportOptions(connect=(f"tcp/127.0.0.1:{port}",), open_timeout_s=15)
        with transport.open_session(opts) as session:
            result["zid"] = str(session.zid())

    thread = threading.Thread(target=client)
    thread.start()
    time.sleep(0.7)
    proc = spawn_router(port)
    try:
        thread.join(20)
        assert "zid" in result
    finally:
        stop_process(proc)


def test_port_in_use_is_a_clear_error(router):
    with pytest.raises(transport.TransportError, match="already in use"):
        with transport.router_session([router]):
            pass
    done = subprocess.run([sys.executable, "-m", "swarm.transport", "--listen", router],
                          cwd=REPO, env=python_env(), capture_output=True, text=True, timeout=20)
    assert done.returncode == 1
    assert "already in use" in done.stderr and "Traceback" not in done.stderr


def test_zenoh_bus_is_the_bus_the_nodes_take(router):
    """ZenohBus: the swarm.bus.Bus interface over a session (what LocalBus is in process)."""
    got, tokens = [], []
    with transport.open_bus(_opts(router)) as a, transport.open_bus(_opts(router)) as b:
        sub = b.subscribe("t7/*/pose", lambda key, data: got.append((key, data)))
        ring = b.latest("t7/1/pose")
        pub = a.publisher("t7/1/pose", reliable=True)
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:  # until the route exists
            pub.put(b"first")
            time.sleep(0.1)
        pub.put(b"newest")
        time.sleep(0.3)
        assert got[0] == ("t7/1/pose", b"first") and ring.take() == ("t7/1/pose", b"newest")
        assert ring.take() is None
        token = a.declare_token("t7/alive/x")
        time.sleep(0.3)
        watch = b.watch_tokens("t7/alive/*", lambda key, alive: tokens.append((key, alive)))
        time.sleep(0.3)
        assert b.query_tokens("t7/alive/*") == ["t7/alive/x"] and tokens == [("t7/alive/x", True)]
        token.close()
        time.sleep(0.3)
        assert tokens[-1] == ("t7/alive/x", False) and a.id != b.id
        for handle in (sub, ring, pub, watch):
            handle.close()


def test_routers_get_the_fleet_settings_and_the_deploy_file_matches():
    """A router (embedded or `swarm router`) is configured for a large fleet (issue #17): shared
    memory off (zenoh 1.10.2 refuses same-host clients past ~350 with it on), a burst of
    handshakes accepted, sessions past 1000; deploy/zenoh/router-fleet.json5 says the same."""
    import json
    from pathlib import Path

    import zenoh

    from swarm.transport import FLEET_ROUTER, TransportOptions, make_config

    router = make_config(TransportOptions(connect=(), listen=("tcp/127.0.0.1:0",), mode="router"))
    client = make_config(TransportOptions(connect=("tcp/127.0.0.1:7447",)))
    for key, value in FLEET_ROUTER.items():
        assert json.loads(router.get_json(key)) == value, key
    assert json.loads(client.get_json("transport/shared_memory/enabled")) is False
    assert json.loads(client.get_json("transport/unicast/accept_pending")) == 100  # a client: zenoh's default
    shipped = zenoh.Config.from_file(str(Path(__file__).resolve().parents[1] / "deploy/zenoh/router-fleet.json5"))
    for key, value in FLEET_ROUTER.items():
        assert json.loads(shipped.get_json(key)) == value, key
    assert json.loads(shipped.get_json("transport/link/tx/lease")) == TransportOptions().lease_ms


def _mesh_router(port: int, *peers: int) -> subprocess.Popen:
    """`swarm router` on 127.0.0.1:port, connecting to the routers on ``peers``."""
    args = [sys.executable, "-m", "swarm.transport", "--listen", f"tcp/127.0.0.1:{port}"]
    args += [a for p in peers for a in ("--connect", f"tcp/127.0.0.1:{p}")]
    proc = subprocess.Popen(args, cwd=REPO, env=python_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    from swarm.transport import wait_port

    if not wait_port(port, 10.0):
        stop_process(proc)
        raise AssertionError(f"router on {port} did not start: {proc.stderr.read()[-500:]}")
    return proc


def test_meshed_routers_carry_data_and_tokens_between_their_clients():
    """Two routers, B listing A (`swarm router --connect`): a client of B publishes and
    declares a token, a client of A receives the data and sees the token (issue #17)."""
    pa, pb = free_port(), free_port()
    ra = _mesh_router(pa)
    rb = _mesh_router(pb, pa)
    got = threading.Event()
    try:
        with transport.open_bus(_opts(f"tcp/127.0.0.1:{pa}")) as a, \
                transport.open_bus(_opts(f"tcp/127.0.0.1:{pb}")) as b:
            sub = a.subscribe("t8/data", lambda _k, _d: got.set())
            watcher = membership.AliveWatcher(a, "t8", "agent")
            token = membership.declare_alive(b, "t8", "agent", 5)
            deadline = time.monotonic() + 10
            while not got.is_set() and time.monotonic() < deadline:
                b.put("t8/data", b"x")
                got.wait(0.1)
            assert got.is_set(), "no data across the mesh"
            assert watcher.wait_for(lambda ids: 5 in ids, 5.0), "no token across the mesh"
            for handle in (sub, token, watcher):
                handle.close()
    finally:
        stop_process(rb)
        stop_process(ra)


def test_mesh_routers_redial_fast_and_the_deploy_file_matches():
    """A router dials the others of its mesh every 100-500 ms while they are away (zenoh's
    default backs off to 4 s); clients keep zenoh's default; deploy/zenoh/router-mesh.json5
    sets the same, with the fleet settings."""
    from pathlib import Path

    import zenoh

    from swarm.transport import FLEET_ROUTER, MESH_ROUTER, TransportOptions, make_config

    router = make_config(TransportOptions(connect=("tcp/127.0.0.1:1",), listen=("tcp/127.0.0.1:0",),
                                          mode="router"))
    client = make_config(TransportOptions(connect=("tcp/127.0.0.1:1",)))
    assert json.loads(router.get_json("connect/retry")) == MESH_ROUTER["connect/retry"]
    assert json.loads(router.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]
    assert json.loads(client.get_json("connect/retry")) is None
    shipped = zenoh.Config.from_file(str(Path(__file__).resolve().parents[1] / "deploy/zenoh/router-mesh.json5"))
    for key, value in {**FLEET_ROUTER, **MESH_ROUTER}.items():
        assert json.loads(shipped.get_json(key)) == value, key
    assert len(json.loads(shipped.get_json("connect/endpoints"))) == 2
