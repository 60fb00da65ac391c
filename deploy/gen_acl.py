#!/usr/bin/env python3
"""Write zenoh configs for a locked-down swarmtrack bus: a router with access control and
one client config per role identity.

    python deploy/gen_acl.py N RUN [-o DIR] [--auth usrpwd|cert] [--tls] [--estimation]
                             [--listen EP]... [--connect EP] [--certs DIR]

Under the policy (zenoh 1.x ``access_control``, ``default_permission: deny``), with P the
run prefix ``swarm/RUN``:

- agent ``i`` (username ``agent-i``, or TLS certificate CN ``agent-i``) may put only on
  ``P/agent/i/pose`` and may subscribe only to ``P/agent/i/waypoint``; the router forwards
  it nothing else (not even the world clock: an agent follows its waypoints and ends on
  the run-ended liveliness token, so it has no use for it);
- only ``coordinator`` may put ``P/agent/*/waypoint`` (and ``P/coordinator/report``);
- only ``worldsim`` may put ``P/world/targets`` and ``P/world/clock``; it (the recorder)
  and the coordinator may subscribe to everything under ``P``;
- ``--estimation`` (a scenario with a [measurement] table, issue #15): agent ``i`` also puts
  ``P/agent/i/measurement`` and receives ``P/world/targets`` (its sensor's stand-in for a
  sensor driver); the coordinator puts ``P/coordinator/estimates`` and may subscribe only
  to the poses, the measurements, the world clock and its own keys: never the targets'
  true states (``P/world/targets``) nor the world-sim's ``P/world/truth``, which only the
  world-sim puts;
- each role may declare liveliness tokens only under its own identity,
  ``P/alive/{role}/{id}`` and the id-claim tokens ``P/claim/{role}/{id}/*`` that
  swarm.transport declares before taking an id; all of them may watch and query
  ``P/alive/**`` and ``P/claim/**`` (membership, not control);
- anything else -- other runs, queries, queryables, deletes, the admin space, sessions
  that match no identity -- is denied.

How zenoh applies it (verified by tests/test_acl.py against eclipse-zenoh 1.10.2): the
router checks each message twice, ``ingress`` as it arrives from a client and ``egress``
as it leaves towards one, against the rules of the subject that client authenticated as.
So an agent's forged put is dropped on ingress and a waypoint for agent 0 never leaves
towards agent 1. A rule matches a message only when the rule's key expression *includes*
the message's (a rule on ``P/agent/0/pose`` does not match a subscription to
``P/agent/*/pose``). Publishers learn about subscribers from ``declare_subscriber``
messages the router sends them (egress); if those are denied a declared publisher sees no
match and sends nothing, hence every role is allowed egress ``declare_subscriber`` on
``P/**`` (metadata only: data still needs a ``put`` allow on both sides).

Identity: ``--auth usrpwd`` (default) matches zenoh ``usrpwd`` usernames, so the router
gets a dictionary file and each client config a user/password (random, generated here);
sessions without valid credentials are refused at open. ``--tls`` additionally runs it
over server-authenticated TLS (certificates from deploy/gen-certs.sh). ``--auth cert``
uses mutual TLS and matches certificate common names (``cert_common_names``); no
passwords. Importable: ``acl_block``, ``router_config``, ``client_config``, ``write_bundle``.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

AUTH_MODES = ("usrpwd", "cert")
DEFAULT_LISTEN = "tcp/0.0.0.0:7447"
DEFAULT_CONNECT = "tcp/router:7447"
DEFAULT_CERTS = "deploy/certs"


@dataclass(frozen=True)
class Identity:
    """One role instance on the bus: its name (username or certificate CN) and the
    liveliness key segment it may hold a token under."""

    name: str
    role: str  # "agent" | "coordinator" | "worldsim"
    agent_id: int | None = None


def identities(n_agents: int) -> list[Identity]:
    if n_agents < 0:
        raise ValueError(f"n_agents: expected a count >= 0, got {n_agents}")
    ids = [Identity("coordinator", "coordinator"), Identity("worldsim", "worldsim")]
    ids += [Identity(f"agent-{i}", "agent", i) for i in range(n_agents)]
    return ids


def _check_run(run: str) -> None:
    if not run or any(c in run for c in "/*$?#") or run.strip() != run:
        raise ValueError(f"run: expected one key-expression chunk (no '/', '*', '$'), got {run!r}")


def _rule(rule_id: str, messages: Sequence[str], flow: str, keys: Sequence[str]) -> dict:
    return {
        "id": rule_id,
        "messages": list(messages),
        "flows": [flow],
        "permission": "allow",
        "key_exprs": list(keys),
    }


def _role_rules(ident: Identity, prefix: str, estimation: bool = False) -> list[dict]:
    """The allow rules of one identity (ids are unique per identity)."""
    n = ident.name
    if ident.role == "agent":
        i = ident.agent_id
        puts_in = [f"{prefix}/agent/{i}/pose"]
        reads = [f"{prefix}/agent/{i}/waypoint"]
        if estimation:
            puts_in.append(f"{prefix}/agent/{i}/measurement")
            reads.append(f"{prefix}/world/targets")
        tokens = [f"{prefix}/alive/agent/{i}", f"{prefix}/claim/agent/{i}/*"]
    elif ident.role == "coordinator":
        puts_in = [f"{prefix}/agent/*/waypoint", f"{prefix}/coordinator/report"]
        reads = [f"{prefix}/**"]
        if estimation:  # estimates only: the truth is never forwarded to it
            puts_in.append(f"{prefix}/coordinator/estimates")
            reads = [f"{prefix}/agent/*/pose", f"{prefix}/agent/*/measurement", f"{prefix}/world/clock",
                     f"{prefix}/coordinator/**"]
        tokens = [f"{prefix}/alive/coordinator/*", f"{prefix}/claim/coordinator/*/*"]
    elif ident.role == "worldsim":
        puts_in = [f"{prefix}/world/targets", f"{prefix}/world/clock"] + (
            [f"{prefix}/world/truth"] if estimation else [])
        reads = [f"{prefix}/**"]  # the recorder records every message of the run
        tokens = [f"{prefix}/alive/worldsim/*", f"{prefix}/claim/worldsim/*/*"]
    else:  # pragma: no cover - Identity is built by identities()
        raise ValueError(f"role: expected agent, coordinator or worldsim, got {ident.role!r}")
    return [
        # what it may publish (checked as the put arrives at the router)
        _rule(f"{n}: put", ["put"], "ingress", puts_in),
        # what it may subscribe to, and what the router may forward to it
        _rule(f"{n}: subscribe", ["declare_subscriber"], "ingress", reads),
        _rule(f"{n}: receive", ["put"], "egress", reads),
        # liveliness tokens under its own identity only: alive/{role}/{id} and the
        # id-claim tokens swarm.membership.claim_id declares first
        _rule(f"{n}: token", ["liveliness_token"], "ingress", tokens),
    ]


def _shared_rules(prefix: str) -> list[dict]:
    return [
        # subscriber declarations sent to a client: lets its declared publishers see a
        # match (without it they send nothing). Metadata only.
        _rule("all: learn subscribers", ["declare_subscriber"], "egress", [f"{prefix}/**"]),
        # membership: watch and query the run's liveliness and id-claim tokens (the
        # replies to a liveliness query are liveliness_token messages, egress)
        _rule(
            "all: watch membership",
            ["declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            [f"{prefix}/alive/**", f"{prefix}/claim/**"],
        ),
        _rule(
            "all: see membership",
            ["liveliness_token"],
            "egress",
            [f"{prefix}/alive/**", f"{prefix}/claim/**"],
        ),
    ]


def acl_block(n_agents: int, run: str, *, auth: str = "usrpwd", enabled: bool = True,
              estimation: bool = False) -> dict:
    """The router's ``access_control`` section for ``n_agents`` agents in run ``run``
    (``estimation``: the policy of an estimation run, module doc)."""
    _check_run(run)
    if auth not in AUTH_MODES:
        raise ValueError(f"auth: expected one of {AUTH_MODES}, got {auth!r}")
    prefix = f"swarm/{run}"
    shared = _shared_rules(prefix)
    rules = list(shared)
    subjects, policies = [], []
    match_field = "usernames" if auth == "usrpwd" else "cert_common_names"
    for ident in identities(n_agents):
        own = _role_rules(ident, prefix, estimation)
        rules += own
        subjects.append({"id": ident.name, match_field: [ident.name]})
        policies.append(
            {
                "id": f"policy {ident.name}",
                "rules": [r["id"] for r in shared + own],
                "subjects": [ident.name],
            }
        )
    return {
        "enabled": enabled,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _tls_paths(certs: str, name: str) -> tuple[str, str]:
    return f"{certs}/{name}.pem", f"{certs}/{name}-key.pem"


def router_config(
    n_agents: int,
    run: str,
    *,
    auth: str = "usrpwd",
    tls: bool = False,
    listen: Iterable[str] = (DEFAULT_LISTEN,),
    dictionary_file: str | None = None,
    certs: str = DEFAULT_CERTS,
    enabled: bool = True,
    estimation: bool = False,
) -> dict:
    """A complete zenoh router config (a dict to dump as JSON/JSON5).

    ``auth="usrpwd"`` needs ``dictionary_file`` (lines ``user:password``);
    ``auth="cert"`` implies mutual TLS. ``tls`` turns server-side TLS on for usrpwd.
    """
    use_tls = tls or auth == "cert"
    endpoints = list(listen)
    if use_tls:
        endpoints = [("tls/" + e.split("/", 1)[1]) if e.startswith("tcp/") else e for e in endpoints]
    conf: dict = {
        "mode": "router",
        "listen": {"endpoints": endpoints},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {},
        "access_control": acl_block(n_agents, run, auth=auth, enabled=enabled, estimation=estimation),
    }
    if auth == "usrpwd":
        if not dictionary_file:
            raise ValueError("dictionary_file: usrpwd auth needs the path of a user:password file")
        conf["transport"]["auth"] = {"usrpwd": {"dictionary_file": dictionary_file}}
    if use_tls:
        cert, key = _tls_paths(certs, "router")
        tls_conf = {"listen_certificate": cert, "listen_private_key": key}
        if auth == "cert":
            tls_conf |= {"root_ca_certificate": f"{certs}/ca.pem", "enable_mtls": True}
        conf["transport"]["link"] = {"protocols": ["tls"], "tls": tls_conf}
    return conf


def client_config(
    name: str,
    *,
    auth: str = "usrpwd",
    tls: bool = False,
    connect: str = DEFAULT_CONNECT,
    password: str | None = None,
    certs: str = DEFAULT_CERTS,
) -> dict:
    """The zenoh client config of one identity (role flags such as --connect override
    the endpoint)."""
    use_tls = tls or auth == "cert"
    if use_tls and connect.startswith("tcp/"):
        connect = "tls/" + connect.split("/", 1)[1]
    conf: dict = {
        "mode": "client",
        "connect": {"endpoints": [connect]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {},
    }
    if auth == "usrpwd":
        if password is None:
            raise ValueError(f"password: usrpwd auth needs a password for {name!r}")
        conf["transport"]["auth"] = {"usrpwd": {"user": name, "password": password}}
    if use_tls:
        tls_conf: dict = {"root_ca_certificate": f"{certs}/ca.pem"}
        if auth == "cert":
            cert, key = _tls_paths(certs, name)
            tls_conf |= {"enable_mtls": True, "connect_certificate": cert, "connect_private_key": key}
        conf["transport"]["link"] = {"protocols": ["tls"], "tls": tls_conf}
    return conf


def new_passwords(names: Iterable[str]) -> dict[str, str]:
    return {n: secrets.token_urlsafe(18) for n in names}


def dictionary_text(passwords: dict[str, str]) -> str:
    for user, pw in passwords.items():
        if ":" in user or ":" in pw or "\n" in user + pw:
            raise ValueError(f"passwords: ':' and newlines are not allowed ({user!r})")
    return "".join(f"{u}:{p}\n" for u, p in passwords.items())


def _write(path: Path, header: str, data: dict | str, secret: bool) -> None:
    text = data if isinstance(data, str) else f"// {header}\n" + json.dumps(data, indent=2) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if secret else 0o644)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600 if secret else 0o644)


def write_bundle(
    out_dir: str | os.PathLike,
    n_agents: int,
    run: str,
    *,
    auth: str = "usrpwd",
    tls: bool = False,
    listen: Sequence[str] = (DEFAULT_LISTEN,),
    connect: str = DEFAULT_CONNECT,
    certs: str = DEFAULT_CERTS,
    passwords: dict[str, str] | None = None,
    estimation: bool = False,
) -> dict[str, Path]:
    """Write router.json5 (+ dictionary.txt for usrpwd) and one NAME.json5 client config
    per identity into ``out_dir``. Returns {name: path} with "router" and, for usrpwd,
    "dictionary". Files holding passwords are mode 0600."""
    out = Path(out_dir)
    names = [i.name for i in identities(n_agents)]
    header = (f"generated by deploy/gen_acl.py {n_agents} {run} --auth {auth}" + (" --tls" if tls else "")
              + (" --estimation" if estimation else ""))
    written: dict[str, Path] = {}
    dict_path = None
    if auth == "usrpwd":
        passwords = passwords or new_passwords(names)
        missing = [n for n in names if n not in passwords]
        if missing:
            raise ValueError(f"passwords: missing entries for {missing}")
        dict_path = out / "dictionary.txt"
        _write(dict_path, header, dictionary_text({n: passwords[n] for n in names}), secret=True)
        written["dictionary"] = dict_path
    router = router_config(
        n_agents,
        run,
        auth=auth,
        tls=tls,
        listen=listen,
        dictionary_file=str(dict_path) if dict_path else None,
        certs=certs,
        estimation=estimation,
    )
    written["router"] = out / "router.json5"
    _write(written["router"], header, router, secret=False)
    for n in names:
        conf = client_config(
            n,
            auth=auth,
            tls=tls,
            connect=connect,
            password=passwords[n] if auth == "usrpwd" else None,
            certs=certs,
        )
        written[n] = out / f"{n}.json5"
        _write(written[n], header, conf, secret=auth == "usrpwd")
    return written


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="gen_acl.py",
        description="Write a zenoh router config with swarmtrack's access-control policy, "
        "plus one client config per role identity.",
    )
    p.add_argument("n_agents", type=int, help="number of agents (identities agent-0 .. agent-N-1)")
    p.add_argument("run", help="run name: the policy covers keys under swarm/RUN/")
    p.add_argument("-o", "--out-dir", default="deploy/acl", help="output folder (default: %(default)s)")
    p.add_argument("--auth", choices=AUTH_MODES, default="usrpwd",
                   help="identify sessions by usrpwd username or by TLS certificate CN (mTLS)")
    p.add_argument("--tls", action="store_true", help="usrpwd over server-authenticated TLS")
    p.add_argument("--listen", action="append", help=f"router endpoint (default: {DEFAULT_LISTEN})")
    p.add_argument("--connect", default=DEFAULT_CONNECT, help="endpoint in the client configs (default: %(default)s)")
    p.add_argument("--certs", default=DEFAULT_CERTS,
                   help="folder of deploy/gen-certs.sh output, as the processes will see it (default: %(default)s)")
    p.add_argument("--estimation", action="store_true",
                   help="the policy of an estimation run: agents measure the targets, the coordinator never "
                        "receives their true states")
    p.add_argument("--print-acl", action="store_true", help="only print the access_control block as JSON")
    a = p.parse_args(argv)
    try:
        if a.print_acl:
            json.dump(acl_block(a.n_agents, a.run, auth=a.auth, estimation=a.estimation), sys.stdout, indent=2)
            print()
            return 0
        written = write_bundle(
            a.out_dir, a.n_agents, a.run, auth=a.auth, tls=a.tls,
            listen=a.listen or [DEFAULT_LISTEN], connect=a.connect, certs=a.certs, estimation=a.estimation,
        )
    except ValueError as e:
        print(f"gen_acl.py: {e}", file=sys.stderr)
        return 2
    for name, path in written.items():
        print(f"{name}\t{path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
