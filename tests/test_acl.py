"""The locked-down bus, with real processes: a zenoh router (deploy/zenoh_router.py, its
own process) running the access-control policy of deploy/gen_acl.py or the TLS configs of
deploy/zenoh/, and client sessions authenticated as swarm roles. Loopback only, free ports.

Every "never arrives" below is checked after a later authorised message on the same path
has arrived (so the bus was demonstrably delivering), and test_forged_flows_leak_without_acl
shows that the very same forged messages do arrive when the policy is switched off -- the
negative results come from the ACL, not from timing.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import load_deploy_module
from swarm.transport import free_port

zenoh = pytest.importorskip("zenoh")

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
RUN = "acltest"
P = f"swarm/{RUN}"
N_AGENTS = 2
GRACE_S = 0.4  # how long "never arrives" waits after the control message arrived
WAIT_S = 5.0


def _load(name: str):
    return load_deploy_module(name)


gen_acl = _load("gen_acl")


class Router:
    """A zenoh router in its own process, on a free loopback port."""

    def __init__(self, conf: dict | str, tmp: Path, scheme: str = "tcp"):
        """`conf`: a config dict, or the text of a JSON5 config file."""
        self.port = free_port()
        self.endpoint = f"{scheme}/127.0.0.1:{self.port}"
        path = tmp / f"router-{self.port}.json5"
        path.write_text(conf if isinstance(conf, str) else json.dumps(conf))
        self.proc = subprocess.Popen(
            [sys.executable, str(DEPLOY / "zenoh_router.py"), str(path), "--listen", self.endpoint],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "RUST_LOG": "error"},
        )
        # zenoh logs to stdout too: keep draining it, note the "ready" line
        self.output: list[str] = []
        self._ready = threading.Event()
        threading.Thread(target=self._drain, daemon=True).start()
        if not self._ready.wait(20.0):
            self.close()
            raise RuntimeError("router did not start:\n" + "".join(self.output))

    def _drain(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)
            if line.startswith("ready"):
                self._ready.set()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class Inbox:
    """Collects (key, payload) of the samples a subscriber gets."""

    def __init__(self):
        self.items: list[tuple[str, str]] = []
        self._cv = threading.Condition()

    def __call__(self, sample) -> None:
        with self._cv:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes().decode("utf-8", "replace")))
            self._cv.notify_all()

    def wait_for(self, payload: str, timeout: float = WAIT_S) -> bool:
        with self._cv:
            return self._cv.wait_for(lambda: any(p == payload for _, p in self.items), timeout)

    def payloads(self) -> set[str]:
        with self._cv:
            return {p for _, p in self.items}


@pytest.fixture
def sessions():
    """Open client sessions; all closed at teardown (an open session at interpreter exit
    can hang the process)."""
    opened = []

    def open_(endpoint: str, *, user=None, password=None, tls: dict | None = None, base=None):
        conf = base if base is not None else zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if user is not None:
            conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
        for k, v in (tls or {}).items():
            conf.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
        s = zenoh.open(conf)
        opened.append(s)
        return s

    yield open_
    for s in reversed(opened):
        s.close()


# --- usrpwd identities -------------------------------------------------------------------

PASSWORDS = {i.name: f"pw-{i.name}" for i in gen_acl.identities(N_AGENTS)}
PASSWORDS["viewer"] = "pw-viewer"  # authenticated, but no role in the policy


def _usrpwd_router(tmp: Path, enabled: bool = True) -> Router:
    dictionary = tmp / "dictionary.txt"
    dictionary.write_text(gen_acl.dictionary_text(PASSWORDS))
    conf = gen_acl.router_config(N_AGENTS, RUN, dictionary_file=str(dictionary), enabled=enabled)
    return Router(conf, tmp)


@pytest.fixture(scope="module")
def acl_router(tmp_path_factory):
    r = _usrpwd_router(tmp_path_factory.mktemp("acl"))
    yield r
    r.close()


@pytest.fixture
def bus(acl_router, sessions):
    """Role sessions on the ACL router: bus('agent-0') -> session."""

    def role(name: str):
        return sessions(acl_router.endpoint, user=name, password=PASSWORDS[name])

    return role


def _settle():
    time.sleep(0.3)  # let subscriber declarations reach the router


def test_authorised_run_flows(bus):
    coord, world, a0 = bus("coordinator"), bus("worldsim"), bus("agent-0")
    at_a0, at_coord, recorded = Inbox(), Inbox(), Inbox()
    a0.declare_subscriber(f"{P}/agent/0/waypoint", at_a0)
    a0.declare_subscriber(f"{P}/world/clock", at_a0)
    coord.declare_subscriber(f"{P}/agent/*/pose", at_coord)
    world.declare_subscriber(f"{P}/**", recorded)
    _settle()
    # declared publishers: they only send once the router has told them of a subscriber
    waypoint_pub = coord.declare_publisher(f"{P}/agent/0/waypoint")
    pose_pub = a0.declare_publisher(f"{P}/agent/0/pose")
    _settle()
    waypoint_pub.put("wp-from-coordinator")
    pose_pub.put("pose-of-agent-0")
    world.put(f"{P}/world/clock", "clock-1")
    coord.put(f"{P}/coordinator/report", "report-1")
    assert at_a0.wait_for("wp-from-coordinator"), "coordinator's waypoint did not reach agent 0"
    assert at_coord.wait_for("pose-of-agent-0"), "agent 0's pose did not reach the coordinator"
    for p in ("wp-from-coordinator", "pose-of-agent-0", "clock-1", "report-1"):
        assert recorded.wait_for(p), f"the recorder (worldsim on {P}/**) missed {p}"
    time.sleep(GRACE_S)  # the clock reached the recorder; an agent has no use for it (least privilege)
    assert at_a0.payloads() == {"wp-from-coordinator"}, "agent 0 got more than its waypoint"


def test_only_the_coordinator_gets_a_waypoint_to_an_agent(bus):
    coord, a0 = bus("coordinator"), bus("agent-0")
    intruders = {name: bus(name) for name in ("agent-1", "worldsim", "viewer")}
    inbox = Inbox()
    a0.declare_subscriber(f"{P}/agent/0/waypoint", inbox)
    _settle()
    for name, s in intruders.items():
        s.put(f"{P}/agent/0/waypoint", f"forged-by-{name}")
        s.declare_publisher(f"{P}/agent/0/waypoint").put(f"forged-pub-by-{name}")
    time.sleep(0.1)
    coord.put(f"{P}/agent/0/waypoint", "genuine")
    assert inbox.wait_for("genuine")
    time.sleep(GRACE_S)
    assert inbox.payloads() == {"genuine"}


def test_an_agent_cannot_publish_another_agents_pose(bus):
    coord, a1 = bus("coordinator"), bus("agent-1")
    inbox = Inbox()
    coord.declare_subscriber(f"{P}/agent/*/pose", inbox)
    _settle()
    a1.put(f"{P}/agent/0/pose", "forged-pose")
    a1.declare_publisher(f"{P}/agent/0/pose").put("forged-pose-pub")
    time.sleep(0.1)
    a1.put(f"{P}/agent/1/pose", "own-pose")  # the same session, its own key: allowed
    assert inbox.wait_for("own-pose")
    time.sleep(GRACE_S)
    assert inbox.items == [(f"{P}/agent/1/pose", "own-pose")]


def test_an_agent_reads_only_its_own_waypoint(bus):
    coord, a0, a1 = bus("coordinator"), bus("agent-0"), bus("agent-1")
    at_a0, at_a1 = Inbox(), Inbox()
    a0.declare_subscriber(f"{P}/agent/0/waypoint", at_a0)
    a1.declare_subscriber(f"{P}/agent/0/waypoint", at_a1)  # snooping, exact key
    a1.declare_subscriber(f"{P}/agent/*/waypoint", at_a1)  # snooping, wildcard
    a1.declare_subscriber(f"{P}/agent/*/pose", at_a1)  # nor the other agents' poses
    _settle()
    coord.put(f"{P}/agent/0/waypoint", "for-agent-0")
    a0.put(f"{P}/agent/0/pose", "pose-0")
    assert at_a0.wait_for("for-agent-0")
    time.sleep(GRACE_S)
    assert at_a1.items == []


def test_only_worldsim_publishes_world_state(bus):
    world, a0, a1, coord = bus("worldsim"), bus("agent-0"), bus("agent-1"), bus("coordinator")
    watcher = bus("coordinator")  # a second session: a session's own puts reach its own
    at_coord = Inbox()  # subscribers locally, without the router
    watcher.declare_subscriber(f"{P}/world/*", at_coord)
    _settle()
    for s, who in ((a0, "agent-0"), (a1, "agent-1"), (coord, "coordinator")):
        s.put(f"{P}/world/clock", f"clock-by-{who}")
        s.put(f"{P}/world/targets", f"targets-by-{who}")
    time.sleep(0.1)
    world.put(f"{P}/world/clock", "clock-genuine")
    world.put(f"{P}/world/targets", "targets-genuine")
    assert at_coord.wait_for("clock-genuine") and at_coord.wait_for("targets-genuine")
    time.sleep(GRACE_S)
    assert at_coord.payloads() == {"clock-genuine", "targets-genuine"}


def test_liveliness_tokens_only_under_own_identity(bus):
    coord, a0, a1 = bus("coordinator"), bus("agent-0"), bus("agent-1")
    tokens = [
        a0.liveliness().declare_token(f"{P}/alive/agent/0"),
        a1.liveliness().declare_token(f"{P}/alive/agent/1"),
        a1.liveliness().declare_token(f"{P}/alive/agent/7"),  # claiming an id not its own
        a1.liveliness().declare_token(f"{P}/alive/coordinator/0"),  # posing as coordinator
    ]
    try:
        seen: set[str] = set()
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and seen != {f"{P}/alive/agent/0", f"{P}/alive/agent/1"}:
            seen = {str(r.ok.key_expr) for r in coord.liveliness().get(f"{P}/alive/**", timeout=1.0) if r.ok}
            time.sleep(0.1)
        time.sleep(GRACE_S)
        seen = {str(r.ok.key_expr) for r in a0.liveliness().get(f"{P}/alive/**", timeout=1.0) if r.ok}
        assert seen == {f"{P}/alive/agent/0", f"{P}/alive/agent/1"}
    finally:
        for t in tokens:
            t.undeclare()


def test_sessions_without_valid_credentials_are_refused(acl_router, sessions):
    with pytest.raises(zenoh.ZError):
        sessions(acl_router.endpoint)  # no credentials at all
    with pytest.raises(zenoh.ZError):
        sessions(acl_router.endpoint, user="agent-0", password="wrong")
    with pytest.raises(zenoh.ZError):
        sessions(acl_router.endpoint, user="intruder", password="pw-intruder")


def test_forged_flows_leak_without_acl(tmp_path, sessions):
    """Control: the same router with `access_control.enabled: false` delivers exactly the
    messages the tests above see dropped, so their silence is the policy's doing."""
    router = _usrpwd_router(tmp_path, enabled=False)
    try:
        role = lambda n: sessions(router.endpoint, user=n, password=PASSWORDS[n])  # noqa: E731
        coord, a0, a1 = role("coordinator"), role("agent-0"), role("agent-1")
        at_a0, at_coord = Inbox(), Inbox()
        a0.declare_subscriber(f"{P}/agent/0/waypoint", at_a0)
        coord.declare_subscriber(f"{P}/agent/*/pose", at_coord)
        _settle()
        a1.put(f"{P}/agent/0/waypoint", "forged-by-agent-1")
        a1.put(f"{P}/agent/0/pose", "forged-pose")
        assert at_a0.wait_for("forged-by-agent-1")
        assert at_coord.wait_for("forged-pose")
    finally:
        router.close()


# --- TLS ---------------------------------------------------------------------------------

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not on PATH")


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """Two independent PKIs from deploy/gen-certs.sh: ours, and another CA's."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl not on PATH (deploy/gen-certs.sh needs it)")
    dirs = {}
    for name in ("ours", "other"):
        d = tmp_path_factory.mktemp(f"pki-{name}")
        subprocess.run(
            ["bash", str(DEPLOY / "gen-certs.sh"), "-o", str(d), "-n", str(N_AGENTS)],
            check=True, capture_output=True, timeout=60,
        )
        dirs[name] = d
    return dirs


def _shipped(name: str, certs: Path, overrides: dict[str, object]):
    """Load a shipped deploy/zenoh config, pointing its certificate paths at `certs`."""
    conf = zenoh.Config.from_file(str(DEPLOY / "zenoh" / name))
    tls = json.loads(conf.get_json("transport/link/tls"))
    for k, v in tls.items():
        if isinstance(v, str) and v.startswith("deploy/certs/"):
            conf.insert_json5(f"transport/link/tls/{k}", json.dumps(str(certs / Path(v).name)))
    for k, v in overrides.items():
        conf.insert_json5(k, json.dumps(v))
    return conf


def _client_tls(certs: Path, name: str | None, ca: Path | None = None) -> dict:
    d = {"root_ca_certificate": str(ca or certs / "ca.pem")}
    if name:
        d |= {"enable_mtls": True, "connect_certificate": str(certs / f"{name}.pem"),
              "connect_private_key": str(certs / f"{name}-key.pem")}
    return d


@pytest.fixture(scope="module")
def mtls_router(pki, tmp_path_factory):
    """The shipped deploy/zenoh/router-tls.json5, certificates from gen-certs.sh."""
    tmp = tmp_path_factory.mktemp("mtls")
    text = (DEPLOY / "zenoh" / "router-tls.json5").read_text()
    assert text.count('"deploy/certs/') == 3
    r = Router(text.replace('"deploy/certs/', f'"{pki["ours"]}/'), tmp, scheme="tls")
    yield r
    r.close()


@needs_openssl
def test_mtls_admits_a_client_with_our_certificate(mtls_router, pki, sessions):
    ours = pki["ours"]
    base = lambda n: _shipped("client-tls.json5", ours, {  # noqa: E731
        "transport/link/tls/connect_certificate": str(ours / f"{n}.pem"),
        "transport/link/tls/connect_private_key": str(ours / f"{n}-key.pem"),
    })
    sub_s = sessions(mtls_router.endpoint, base=base("agent-0"))
    pub_s = sessions(mtls_router.endpoint.replace("127.0.0.1", "localhost"), base=base("coordinator"))
    inbox = Inbox()
    sub_s.declare_subscriber(f"{P}/agent/0/waypoint", inbox)
    _settle()
    pub_s.put(f"{P}/agent/0/waypoint", "over-mtls")
    assert inbox.wait_for("over-mtls")


@needs_openssl
@pytest.mark.parametrize(
    "case",
    ["no client certificate", "client certificate from another CA",
     "router not trusted (other CA as root)", "plain tcp to the tls port"],
)
def test_mtls_refuses_clients_without_the_right_certificate(case, mtls_router, pki, sessions):
    ours, other = pki["ours"], pki["other"]
    ep = mtls_router.endpoint
    with pytest.raises(zenoh.ZError):
        if case == "no client certificate":
            sessions(ep, tls=_client_tls(ours, None))
        elif case == "client certificate from another CA":
            sessions(ep, tls=_client_tls(other, "agent-0", ca=ours / "ca.pem"))
        elif case == "router not trusted (other CA as root)":
            sessions(ep, tls=_client_tls(ours, "agent-0", ca=other / "ca.pem"))
        else:
            sessions(ep.replace("tls/", "tcp/"))


@needs_openssl
def test_acl_by_certificate_common_name(pki, tmp_path, sessions):
    """gen_acl --auth cert: mutual TLS, and the certificate's CN is the role identity."""
    ours = pki["ours"]
    conf = gen_acl.router_config(N_AGENTS, RUN, auth="cert", certs=str(ours))
    router = Router(conf, tmp_path, scheme="tls")
    try:
        role = lambda n: sessions(router.endpoint, tls=_client_tls(ours, n))  # noqa: E731
        coord, a0, a1 = role("coordinator"), role("agent-0"), role("agent-1")
        at_a0, at_coord = Inbox(), Inbox()
        a0.declare_subscriber(f"{P}/agent/0/waypoint", at_a0)
        coord.declare_subscriber(f"{P}/agent/*/pose", at_coord)
        _settle()
        a1.put(f"{P}/agent/0/waypoint", "forged-waypoint")
        a1.put(f"{P}/agent/0/pose", "forged-pose")
        time.sleep(0.1)
        coord.put(f"{P}/agent/0/waypoint", "genuine-waypoint")
        a0.put(f"{P}/agent/0/pose", "genuine-pose")
        assert at_a0.wait_for("genuine-waypoint") and at_coord.wait_for("genuine-pose")
        time.sleep(GRACE_S)
        assert at_a0.payloads() == {"genuine-waypoint"}
        assert at_coord.payloads() == {"genuine-pose"}
    finally:
        router.close()


# --- the real agent process under the policy ---------------------------------------------

def _agent_config_flag() -> str:
    """The role flag that takes a zenoh config file (the contract says --config; the
    transport's flag has been --zenoh-config)."""
    agent = pytest.importorskip("swarm.agent_main", reason="swarm.agent_main is not there yet")
    if not hasattr(agent, "build_parser"):
        pytest.skip("swarm.agent_main has no build_parser()")
    flags = agent.build_parser()._option_string_actions
    for flag in ("--config", "--zenoh-config"):
        if flag in flags:
            return flag
    pytest.skip("swarm agent takes no zenoh config file")


def test_real_agent_process_under_the_policy(tmp_path, sessions):
    """`swarm agent` as a process with the client configs gen_acl writes: with agent-1's
    credentials it cannot act as agent 0 (nothing it publishes arrives, its token is not
    seen); with agent-0's, its poses and its liveliness token reach the coordinator."""
    flag = _agent_config_flag()
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    files = gen_acl.write_bundle(tmp_path / "bundle", N_AGENTS, RUN, listen=[ep], connect=ep)
    router = Router((files["router"]).read_text(), tmp_path)
    procs = []

    def agent(credentials: str, agent_id: str):
        log = open(tmp_path / f"{credentials}-as-{agent_id}.log", "w")
        p = subprocess.Popen(
            [sys.executable, "-m", "swarm.run.cli", "agent", "--id", agent_id, "--run", RUN,
             "--mode", "realtime", "--connect", router.endpoint, flag, str(files[credentials])],
            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONPATH": str(ROOT), "RUST_LOG": "error"},
        )
        procs.append(p)
        return p

    def alive_agents(s) -> set[str]:
        return {str(r.ok.key_expr) for r in s.liveliness().get(f"{P}/alive/agent/*", timeout=1.0) if r.ok}

    try:
        coord = sessions(router.endpoint, base=zenoh.Config.from_file(str(files["coordinator"])))
        poses = Inbox()
        coord.declare_subscriber(f"{P}/agent/*/pose", poses)
        impostor = agent("agent-1", "0")
        impostor_log = tmp_path / "agent-1-as-0.log"
        # it is in its loop (publishing poses at 20 Hz) once it logs that it joined (INFO)
        # or, 2 s later, that no waypoint came (WARNING, the default log level)
        running = lambda: any(m in impostor_log.read_text() for m in ("joined run", "no waypoint"))  # noqa: E731
        deadline = time.monotonic() + 20.0
        while not running() and time.monotonic() < deadline:
            assert impostor.poll() is None, impostor_log.read_text()
            time.sleep(0.05)
        assert running(), impostor_log.read_text()
        time.sleep(0.5)  # it believes it is agent 0 and publishes ... into the void
        assert impostor.poll() is None, impostor_log.read_text()
        assert poses.items == [] and alive_agents(coord) == set()
        impostor.terminate()
        assert impostor.wait(timeout=10) == 0
        genuine = agent("agent-0", "0")
        deadline = time.monotonic() + 15.0
        while not poses.items and time.monotonic() < deadline:
            time.sleep(0.05)
        assert poses.items, (tmp_path / "agent-0-as-0.log").read_text()
        assert {k for k, _ in poses.items} == {f"{P}/agent/0/pose"}
        assert alive_agents(coord) == {f"{P}/alive/agent/0"}
        genuine.terminate()
        assert genuine.wait(timeout=10) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        router.close()


# --- the estimation policy (issue #15): the coordinator never receives the truth ---------

@pytest.fixture(scope="module")
def estimation_router(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("acl-estimation")
    dictionary = tmp / "dictionary.txt"
    dictionary.write_text(gen_acl.dictionary_text(PASSWORDS))
    r = Router(gen_acl.router_config(N_AGENTS, RUN, dictionary_file=str(dictionary), estimation=True), tmp)
    yield r
    r.close()


def test_estimation_policy_denies_the_coordinator_the_truth(estimation_router, sessions):
    def role(name):
        return sessions(estimation_router.endpoint, user=name, password=PASSWORDS[name])

    coord, world, a0 = role("coordinator"), role("worldsim"), role("agent-0")
    at_coord, at_a0, recorded = Inbox(), Inbox(), Inbox()
    # what the coordinator node subscribes to in an estimation run, and two it must not get
    for key in ("agent/*/pose", "agent/*/measurement", "world/clock", "world/targets", "world/truth", "**"):
        coord.declare_subscriber(f"{P}/{key}", at_coord)
    a0.declare_subscriber(f"{P}/world/targets", at_a0)
    world.declare_subscriber(f"{P}/**", recorded)
    _settle()
    pubs = {"targets": world.declare_publisher(f"{P}/world/targets"),
            "truth": world.declare_publisher(f"{P}/world/truth"),
            "clock": world.declare_publisher(f"{P}/world/clock"),
            "measurement": a0.declare_publisher(f"{P}/agent/0/measurement"),
            "estimates": coord.declare_publisher(f"{P}/coordinator/estimates")}
    _settle()
    for name, pub in pubs.items():
        pub.put(f"{name}-1")
    a0.put(f"{P}/coordinator/estimates", "estimates-forged-by-agent-0")
    assert at_a0.wait_for("targets-1"), "agent 0's sensor did not get the truth"
    assert at_coord.wait_for("measurement-1") and at_coord.wait_for("clock-1")
    for p in ("targets-1", "truth-1", "clock-1", "measurement-1", "estimates-1"):
        assert recorded.wait_for(p), f"the recorder missed {p}"
    time.sleep(GRACE_S)
    assert "targets-1" not in at_coord.payloads() and "truth-1" not in at_coord.payloads()
    assert "estimates-forged-by-agent-0" not in recorded.payloads()


def test_estimation_policy_rules_read_no_truth_for_the_coordinator():
    block = gen_acl.acl_block(N_AGENTS, RUN, estimation=True)
    reads = {k for r in block["rules"] if r["id"] == "coordinator: receive" for k in r["key_exprs"]}
    assert reads and not any(k in (f"{P}/**", f"{P}/world/targets", f"{P}/world/truth", f"{P}/world/**")
                             for k in reads)
    # without estimation the coordinator reads the targets (the paper's setting)
    plain = gen_acl.acl_block(N_AGENTS, RUN)
    assert {k for r in plain["rules"] if r["id"] == "coordinator: receive" for k in r["key_exprs"]} == {f"{P}/**"}


def test_claim_tokens_only_under_own_identity(bus):
    """An agent's id-claim tokens (swarm.membership.claim_id: claim/agent/{id}/{stamp}) are
    accepted under its own id only: agent-1 claiming agent 0's id (the token that would make
    agent 0 withdraw), an id nobody holds, or a coordinator id is denied by the live router;
    its claim on its own id, and agent-0's, arrive. (The golden file of the example config
    was the only test of this rule before issue #18.)"""
    from swarm import protocol

    coord, a0, a1 = bus("coordinator"), bus("agent-0"), bus("agent-1")
    own0 = protocol.claim_key(RUN, "agent", 0, "1-a0")
    own1 = protocol.claim_key(RUN, "agent", 1, "2-a1")
    forged = [protocol.claim_key(RUN, "agent", 0, "0-forged"),  # an earlier stamp on agent 0's id
              protocol.claim_key(RUN, "agent", 7, "3-forged"),
              protocol.claim_key(RUN, "coordinator", 0, "4-forged")]
    tokens = [a1.liveliness().declare_token(k) for k in forged]  # the forged ones first
    tokens += [a0.liveliness().declare_token(own0), a1.liveliness().declare_token(own1)]
    try:
        want = {own0, own1}
        seen: set[str] = set()
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and not want <= seen:
            seen = {str(r.ok.key_expr) for r in coord.liveliness().get(f"{P}/claim/**", timeout=1.0) if r.ok}
            time.sleep(0.1)
        assert want <= seen  # the bus delivers claims
        time.sleep(GRACE_S)
        for viewer in (coord, a0):
            seen = {str(r.ok.key_expr) for r in viewer.liveliness().get(f"{P}/claim/**", timeout=1.0) if r.ok}
            assert seen == want, seen
    finally:
        for t in tokens:
            t.undeclare()
