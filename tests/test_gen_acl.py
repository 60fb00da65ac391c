"""The access-control policy deploy/gen_acl.py generates, evaluated rule by rule (issue #18:
behaviour, not the golden file). A small evaluator applies zenoh's semantics as
tests/test_acl.py verified them against a live router: default deny; a message is allowed
when a rule of one of the subject's policies lists its message type and flow and its key
expression includes the message's key. Every row of the table below is one thing a role may
or may not do; tests/test_acl.py checks the same rules on a real router (slower: not the
mutation run's test set).
"""

from __future__ import annotations

import pytest
from conftest import load_deploy_module

from swarm.bus import key_matches

gen_acl = load_deploy_module("gen_acl")
RUN = "r"
P = f"swarm/{RUN}"


def allowed(block: dict, user: str, message: str, flow: str, key: str) -> bool:
    field = "usernames" if any("usernames" in s for s in block["subjects"]) else "cert_common_names"
    subjects = {s["id"] for s in block["subjects"] if user in s.get(field, [])}
    rules = {r["id"]: r for r in block["rules"]}
    for policy in block["policies"]:
        if not subjects & set(policy["subjects"]):
            continue
        for rid in policy["rules"]:
            r = rules[rid]
            if (r["permission"] == "allow" and message in r["messages"] and flow in r["flows"]
                    and any(key_matches(k, key) for k in r["key_exprs"])):
                return True
    return block["default_permission"] == "allow"


# (user, message, flow, key, allowed without estimation, allowed with estimation)
TABLE = [
    # agent 1: its own pose in, its own waypoint out, tokens under its own id only
    ("agent-1", "put", "ingress", f"{P}/agent/1/pose", True, True),
    ("agent-1", "put", "ingress", f"{P}/agent/0/pose", False, False),
    ("agent-1", "put", "ingress", f"{P}/agent/1/waypoint", False, False),
    ("agent-1", "put", "ingress", f"{P}/agent/1/measurement", False, True),
    ("agent-1", "put", "ingress", f"{P}/agent/0/measurement", False, False),
    ("agent-1", "put", "ingress", f"{P}/world/clock", False, False),
    ("agent-1", "put", "ingress", f"{P}/coordinator/report", False, False),
    ("agent-1", "put", "ingress", "swarm/other/agent/1/pose", False, False),
    ("agent-1", "declare_subscriber", "ingress", f"{P}/agent/1/waypoint", True, True),
    ("agent-1", "declare_subscriber", "ingress", f"{P}/agent/0/waypoint", False, False),
    ("agent-1", "declare_subscriber", "ingress", f"{P}/world/clock", False, False),
    ("agent-1", "declare_subscriber", "ingress", f"{P}/world/targets", False, True),
    ("agent-1", "declare_subscriber", "ingress", f"{P}/world/truth", False, False),
    ("agent-1", "put", "egress", f"{P}/agent/1/waypoint", True, True),
    ("agent-1", "put", "egress", f"{P}/agent/0/waypoint", False, False),
    ("agent-1", "put", "egress", f"{P}/agent/0/pose", False, False),
    ("agent-1", "put", "egress", f"{P}/world/targets", False, True),
    ("agent-1", "liveliness_token", "ingress", f"{P}/alive/agent/1", True, True),
    ("agent-1", "liveliness_token", "ingress", f"{P}/alive/agent/0", False, False),
    ("agent-1", "liveliness_token", "ingress", f"{P}/alive/coordinator/0", False, False),
    ("agent-1", "liveliness_token", "ingress", f"{P}/claim/agent/1/5-zid", True, True),
    ("agent-1", "liveliness_token", "ingress", f"{P}/claim/agent/0/5-zid", False, False),
    ("agent-1", "liveliness_token", "ingress", f"{P}/claim/agent/1/5/zid", False, False),
    ("agent-1", "liveliness_token", "ingress", f"{P}/claim/coordinator/0/5-zid", False, False),
    ("agent-1", "liveliness_token", "egress", f"{P}/alive/agent/0", True, True),
    ("agent-1", "liveliness_token", "egress", f"{P}/claim/agent/0/1-zid", True, True),
    ("agent-1", "liveliness_token", "egress", f"{P}/agent/0/pose", False, False),
    ("agent-1", "declare_liveliness_subscriber", "ingress", f"{P}/alive/coordinator/0", True, True),
    ("agent-1", "liveliness_query", "ingress", f"{P}/claim/agent/0/x", True, True),
    ("agent-1", "liveliness_query", "ingress", f"{P}/agent/0/pose", False, False),
    ("agent-1", "liveliness_query", "egress", f"{P}/alive/agent/0", False, False),
    ("agent-1", "declare_subscriber", "egress", f"{P}/agent/0/pose", True, True),
    ("agent-1", "declare_subscriber", "egress", "swarm/other/x", False, False),
    ("agent-1", "query", "ingress", f"{P}/agent/1/pose", False, False),
    ("agent-1", "delete", "ingress", f"{P}/agent/1/pose", False, False),
    ("agent-1", "declare_queryable", "ingress", f"{P}/agent/1/pose", False, False),
    # the coordinator: waypoints and the report out, everything in (estimation: not the truth)
    ("coordinator", "put", "ingress", f"{P}/agent/0/waypoint", True, True),
    ("coordinator", "put", "ingress", f"{P}/agent/2/waypoint", True, True),
    ("coordinator", "put", "ingress", f"{P}/coordinator/report", True, True),
    ("coordinator", "put", "ingress", f"{P}/coordinator/estimates", False, True),
    ("coordinator", "put", "ingress", f"{P}/agent/0/pose", False, False),
    ("coordinator", "put", "ingress", f"{P}/world/clock", False, False),
    ("coordinator", "put", "ingress", f"{P}/world/targets", False, False),
    ("coordinator", "declare_subscriber", "ingress", f"{P}/agent/3/pose", True, True),
    ("coordinator", "declare_subscriber", "ingress", f"{P}/agent/3/measurement", True, True),
    ("coordinator", "declare_subscriber", "ingress", f"{P}/world/clock", True, True),
    ("coordinator", "declare_subscriber", "ingress", f"{P}/world/targets", True, False),
    ("coordinator", "declare_subscriber", "ingress", f"{P}/world/truth", True, False),
    ("coordinator", "declare_subscriber", "ingress", f"{P}/coordinator/report", True, True),
    ("coordinator", "put", "egress", f"{P}/agent/1/pose", True, True),
    ("coordinator", "put", "egress", f"{P}/world/targets", True, False),
    ("coordinator", "put", "egress", f"{P}/world/truth", True, False),
    ("coordinator", "put", "egress", "swarm/other/agent/1/pose", False, False),
    ("coordinator", "liveliness_token", "ingress", f"{P}/alive/coordinator/0", True, True),
    ("coordinator", "liveliness_token", "ingress", f"{P}/claim/coordinator/0/1-z", True, True),
    ("coordinator", "liveliness_token", "ingress", f"{P}/alive/agent/0", False, False),
    ("coordinator", "liveliness_token", "ingress", f"{P}/claim/worldsim/0/1-z", False, False),
    # the world-sim: the world state out, everything in (it records the run)
    ("worldsim", "put", "ingress", f"{P}/world/targets", True, True),
    ("worldsim", "put", "ingress", f"{P}/world/clock", True, True),
    ("worldsim", "put", "ingress", f"{P}/world/truth", False, True),
    ("worldsim", "put", "ingress", f"{P}/agent/0/pose", False, False),
    ("worldsim", "put", "ingress", f"{P}/agent/0/waypoint", False, False),
    ("worldsim", "put", "ingress", f"{P}/coordinator/report", False, False),
    ("worldsim", "declare_subscriber", "ingress", f"{P}/agent/0/waypoint", True, True),
    ("worldsim", "put", "egress", f"{P}/coordinator/estimates", True, True),
    ("worldsim", "liveliness_token", "ingress", f"{P}/alive/worldsim/0", True, True),
    ("worldsim", "liveliness_token", "ingress", f"{P}/claim/worldsim/0/1-z", True, True),
    ("worldsim", "liveliness_token", "ingress", f"{P}/alive/coordinator/0", False, False),
    # no identity: nothing
    ("viewer", "put", "ingress", f"{P}/agent/0/pose", False, False),
    ("viewer", "declare_subscriber", "egress", f"{P}/agent/0/pose", False, False),
    ("agent-9", "put", "ingress", f"{P}/agent/9/pose", False, False),  # more agents than the run has
]


@pytest.mark.parametrize("auth", gen_acl.AUTH_MODES)
@pytest.mark.parametrize("estimation", [False, True])
def test_every_rule_of_the_policy(auth, estimation):
    block = gen_acl.acl_block(3, RUN, auth=auth, estimation=estimation)
    wrong = [(u, m, f, k, want[estimation]) for u, m, f, k, *want in TABLE
             if allowed(block, u, m, f, k) != want[estimation]]
    assert not wrong


def test_policy_structure():
    block = gen_acl.acl_block(2, RUN)
    assert block["enabled"] is True and block["default_permission"] == "deny"
    assert gen_acl.acl_block(2, RUN, enabled=False)["enabled"] is False
    names = ["coordinator", "worldsim", "agent-0", "agent-1"]
    assert [s["id"] for s in block["subjects"]] == names
    assert all(s == {"id": n, "usernames": [n]} for s, n in zip(block["subjects"], names))
    cert = gen_acl.acl_block(2, RUN, auth="cert")
    assert all(s == {"id": n, "cert_common_names": [n]} for s, n in zip(cert["subjects"], names))
    ids = [r["id"] for r in block["rules"]]
    assert len(ids) == len(set(ids))  # one id per rule
    for policy, name in zip(block["policies"], names):
        assert policy["subjects"] == [name] and policy["id"] == f"policy {name}"
        assert set(policy["rules"]) <= set(ids)
    for r in block["rules"]:
        assert r["permission"] == "allow" and len(r["flows"]) == 1
        assert r["flows"][0] in ("ingress", "egress") and r["messages"] and r["key_exprs"]
        assert all(k.startswith(f"{P}/") for k in r["key_exprs"])
    # every identity's policy holds the shared rules and its own, not another identity's
    shared = {r["id"] for r in block["rules"] if r["id"].startswith("all: ")}
    assert len(shared) == 3
    for policy, name in zip(block["policies"], names):
        own = {rid for rid in policy["rules"] if not rid.startswith("all: ")}
        assert shared <= set(policy["rules"]) and own and all(rid.startswith(f"{name}: ") for rid in own)


def test_identities_and_counts():
    assert [i.name for i in gen_acl.identities(0)] == ["coordinator", "worldsim"]
    ids = gen_acl.identities(3)
    assert [(i.name, i.role, i.agent_id) for i in ids] == [
        ("coordinator", "coordinator", None), ("worldsim", "worldsim", None),
        ("agent-0", "agent", 0), ("agent-1", "agent", 1), ("agent-2", "agent", 2)]
    with pytest.raises(ValueError, match="n_agents"):
        gen_acl.identities(-1)
    assert len(gen_acl.acl_block(0, RUN)["policies"]) == 2
    assert len(gen_acl.acl_block(5, RUN)["policies"]) == 7


@pytest.mark.parametrize("run", ["", "a/b", "a*", "a$b", "a?", "a#", " a", "a ", "**"])
def test_run_names_that_are_not_one_chunk_are_refused(run):
    with pytest.raises(ValueError, match="^run: expected one key-expression chunk"):
        gen_acl.acl_block(1, run)


@pytest.mark.parametrize("run", ["ok", "run-1_b.c", "A"])
def test_run_names_of_one_chunk_are_accepted(run):
    block = gen_acl.acl_block(1, run)
    assert allowed(block, "agent-0", "put", "ingress", f"swarm/{run}/agent/0/pose")


def test_unknown_auth_is_refused():
    with pytest.raises(ValueError, match="^auth: expected one of"):
        gen_acl.acl_block(1, RUN, auth="kerberos")


def test_defaults_and_keyword_arguments():
    """The plain run's policy is the default (not the estimation one); the options are keywords."""
    assert gen_acl.acl_block(3, RUN) == gen_acl.acl_block(3, RUN, auth="usrpwd", enabled=True, estimation=False)
    assert gen_acl.acl_block(n_agents=3, run=RUN) == gen_acl.acl_block(3, RUN)
    assert not allowed(gen_acl.acl_block(3, RUN), "agent-1", "put", "ingress", f"{P}/agent/1/measurement")
    with pytest.raises(TypeError):
        gen_acl.acl_block(3, RUN, "cert")  # keyword-only
