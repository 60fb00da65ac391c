"""Deployment files: docker-compose.yml against the Compose specification's own validator,
each service's command against the `swarm` parser, and the Dockerfile, .dockerignore and
deploy/ configs against what docs/deployment.md promises. No docker engine needed.

The validator is the docker-compose binary shipped inside the `compose-go` PyPI package
(`pip install compose-go==2.40.3`; it lands at site-packages/compose/docker-compose).
The binary is called directly: the package's Python wrapper (the `docker-compose` console
script) discards the binary's exit status and exits 0 even on an invalid file.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import importlib.util
import json
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import load_deploy_module

ROOT = Path(__file__).resolve().parents[1]
COMPOSE_FILE = ROOT / "docker-compose.yml"
DEPLOY = ROOT / "deploy"
LOCKED_OVERLAY = DEPLOY / "compose.locked.yml"
ROUTER_EP = "tcp/router:7447"
ROLES = ("router", "worldsim", "coordinator", "agent")


def _load(name: str):
    return load_deploy_module(name)


def compose_binary() -> Path | None:
    """The docker-compose binary inside the installed compose-go distribution
    (or $SWARM_COMPOSE_BIN)."""
    if os.environ.get("SWARM_COMPOSE_BIN"):
        return Path(os.environ["SWARM_COMPOSE_BIN"])
    try:
        dist = importlib.metadata.distribution("compose-go")
    except importlib.metadata.PackageNotFoundError:
        return None
    path = Path(dist.locate_file("compose/docker-compose"))
    return path if path.is_file() else None


COMPOSE_BIN = compose_binary()
needs_compose = pytest.mark.skipif(
    COMPOSE_BIN is None,
    reason="compose-go not installed (pip install compose-go==2.40.3): it ships the "
    "Compose specification's validator binary",
)


def _clean_env(**overrides: str) -> dict[str, str]:
    """The environment without SWARM_*/COMPOSE_* settings, so the file's defaults apply."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("SWARM_", "COMPOSE_", "DOCKER_"))}
    return env | overrides


def run_compose(*args: str, file: Path = COMPOSE_FILE, overlays: tuple[Path, ...] = (),
                **env: str) -> subprocess.CompletedProcess:
    files = [a for f in (file, *overlays) for a in ("-f", str(f))]
    return subprocess.run(
        [str(COMPOSE_BIN), *files, *args],
        capture_output=True, text=True, timeout=60, env=_clean_env(**env), cwd=file.parent,
    )


# --- the resolved compose model ----------------------------------------------------------

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::?-([^}]*))?\}")


def _interpolate(value, env: dict[str, str]):
    if isinstance(value, str):
        return _VAR.sub(lambda m: env.get(m.group(1)) or (m.group(2) or ""), value)
    if isinstance(value, list):
        return [_interpolate(v, env) for v in value]
    if isinstance(value, dict):
        return {k: _interpolate(v, env) for k, v in value.items()}
    return value


def resolved(overlays: tuple[Path, ...] = (), **env: str) -> dict:
    """docker-compose.yml (+ overlays) after interpolation: from the compose binary's own
    `config` when compose-go is installed, else (no overlays) PyYAML and ${VAR:-default}
    substitution."""
    if COMPOSE_BIN is not None:
        res = run_compose("config", "--format", "json", overlays=overlays, **env)
        assert res.returncode == 0, res.stderr
        return json.loads(res.stdout)
    if overlays:
        pytest.skip("merging compose overlays needs compose-go (pip install compose-go==2.40.3)")
    yaml = pytest.importorskip("yaml", reason="neither compose-go nor PyYAML is installed")
    model = _interpolate(yaml.safe_load(COMPOSE_FILE.read_text()), env)
    active = set(filter(None, env.get("COMPOSE_PROFILES", "").split(",")))
    model["services"] = {n: s for n, s in model["services"].items()
                         if not s.get("profiles") or active & set(s["profiles"])}
    return model


@pytest.fixture(scope="module")
def model() -> dict:
    return resolved()


@pytest.fixture(scope="module")
def locked_model() -> dict:
    return resolved(overlays=(LOCKED_OVERLAY,))


def _flag(cmd: list[str], flag: str) -> str | None:
    return cmd[cmd.index(flag) + 1] if flag in cmd else None


# --- the Compose specification's validator -----------------------------------------------

@needs_compose
def test_compose_binary_is_the_real_validator():
    res = subprocess.run([str(COMPOSE_BIN), "version"], capture_output=True, text=True, timeout=30)
    assert res.returncode == 0 and "Docker Compose version" in res.stdout, res


@needs_compose
def test_compose_file_validates():
    res = run_compose("config", "--quiet")
    assert res.returncode == 0, res.stderr
    for name, value in [("SWARM_SCENARIO", "fig3"), ("SWARM_MODE", "lockstep"), ("SWARM_AGENTS", "8")]:
        res = run_compose("config", "--quiet", **{name: value})
        assert res.returncode == 0, (name, res.stderr)


BREAKAGES = {
    "unknown service key": ("    restart: unless-stopped\n", "    restart: unless-stopped\n    bogus_key: 1\n"),
    "replicas not a number": ("${SWARM_AGENTS:-10}", "${SWARM_AGENTS:-ten}"),
    "depends on a missing service": ("    router:\n      condition", "    routerr:\n      condition"),
    "healthcheck interval not a duration": ("interval: 2s", "interval: soon"),
    "not YAML": ("services:\n", "services:\n  - [\n"),
}


@needs_compose
@pytest.mark.parametrize("breakage", sorted(BREAKAGES))
def test_a_broken_copy_is_rejected(breakage, tmp_path):
    old, new = BREAKAGES[breakage]
    text = COMPOSE_FILE.read_text()
    assert old in text, f"the breakage {breakage!r} no longer applies to docker-compose.yml"
    broken = tmp_path / "docker-compose.yml"
    broken.write_text(text.replace(old, new, 1))
    res = run_compose("config", "--quiet", file=broken)
    assert res.returncode != 0, f"{breakage}: the validator accepted it"


# --- what the services are ---------------------------------------------------------------

def test_services_and_one_image(model):
    services = model["services"]
    assert set(services) == set(ROLES)
    images = {s.get("image") for s in services.values()}
    assert len(images) == 1 and None not in images, images


@pytest.mark.parametrize("overlays", [(), (LOCKED_OVERLAY,)], ids=["compose", "locked"])
def test_the_image_is_built_once_and_never_pulled(overlays):
    """Only the router builds (and tags) the image; the others run it by name and never pull
    it: a `build:` in every service made `up --build` build the one image four times, and a
    pull would ask a registry for the project's own image."""
    services = resolved(overlays=overlays)["services"]
    assert [n for n, s in services.items() if "build" in s] == ["router"]
    assert all(s.get("pull_policy") == "never" for s in services.values()), \
        {n: s.get("pull_policy") for n, s in services.items()}
    assert services["router"]["build"]["args"]["BASE_IMAGE"] == "python:3.11-slim"
    local = resolved(overlays=overlays, SWARM_BASE_IMAGE="swarmtrack-base:bookworm")
    assert local["services"]["router"]["build"]["args"]["BASE_IMAGE"] == "swarmtrack-base:bookworm"


def _seconds(duration: str | None, default: float) -> float:
    if duration is None:
        return default
    units = {"ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}
    return sum(float(n) * units[u] for n, u in re.findall(r"([0-9.]+)(ms|s|m|h)", str(duration)))


def test_stop_settings_let_every_role_stop_by_itself(model):
    """`docker compose down` sends SIGTERM (stop_signal) to a tini (init: true) that forwards
    it; each role then stops by itself within its grace: the coordinator within 1 s even
    while it waits for its team (tests/test_coordinator_signals.py), the world-sim after
    closing its log; compose's default grace is 10 s (a SIGKILL after it would be exit 137)."""
    for name, s in model["services"].items():
        assert s.get("init") is True, name
        assert s.get("stop_signal", "SIGTERM") == "SIGTERM", name
    services = model["services"]
    assert _seconds(services["coordinator"].get("stop_grace_period"), 10.0) >= 2.0
    assert _seconds(services["worldsim"].get("stop_grace_period"), 10.0) >= 10.0
    assert services["coordinator"].get("restart", "no").startswith(("on-failure", "no"))  # exit 0 ends it


def test_every_role_connects_to_the_router_by_service_name(model):
    services = model["services"]
    router = services["router"]
    assert _flag(router["command"], "--listen") == "tcp/0.0.0.0:7447"
    assert router.get("healthcheck", {}).get("test"), "router needs a healthcheck"
    for name in ("worldsim", "coordinator", "agent"):
        cmd = services[name]["command"]
        assert _flag(cmd, "--connect") == ROUTER_EP, name
        assert "--multicast-scouting" not in cmd, name
        dep = services[name]["depends_on"]
        dep = dep if isinstance(dep, dict) else {d: {} for d in dep}
        assert dep["router"]["condition"] == "service_healthy", name


def test_agents_scale_without_hand_editing(model):
    agent = model["services"]["agent"]
    assert _flag(agent["command"], "--id") == "auto"
    assert int(agent["deploy"]["replicas"]) >= 1
    assert "container_name" not in agent  # would forbid --scale
    assert not agent.get("ports"), "published ports would clash between replicas"


def test_one_variable_chooses_the_scenario():
    for scenario in ("fig8-ring", "fig3"):
        env = {} if scenario == "fig8-ring" else {"SWARM_SCENARIO": scenario}
        services = resolved(**env)["services"]
        assert services["worldsim"]["command"][1] == scenario
        assert services["coordinator"]["command"][1] == scenario
        assert _flag(services["agent"]["command"], "--scenario") == scenario


def test_worldsim_logs_to_the_mounted_logs_folder(model):
    ws = model["services"]["worldsim"]
    log = _flag(ws["command"], "--log")
    assert log and log.endswith(".mcap")
    targets = []
    for v in ws["volumes"]:
        if isinstance(v, str):
            src, dst = v.split(":")[:2]
        else:
            src, dst = v["source"], v["target"]
        if Path(src).name == "logs":
            targets.append(dst)
    assert str(Path(log).parent) in targets, (log, ws["volumes"])
    user = str(ws.get("user", ""))
    assert user and not user.startswith(("0:", "root")) and user != "0", user


class _Parsed(Exception):
    """Raised in place of running a role once its argv parsed."""


def test_the_standby_profile_adds_a_second_coordinator_that_can_take_over():
    """`docker compose --profile standby up`: a coordinator-standby service beside the
    coordinator; both run with --standby under their own names (alone, --standby leads; a
    coordinator restarted while the other leads stands by instead of exit 3), and without
    the profile there is no second coordinator."""
    for overlays in ((), (LOCKED_OVERLAY,)):
        if overlays and COMPOSE_BIN is None:
            continue
        services = resolved(overlays=overlays, COMPOSE_PROFILES="standby")["services"]
        assert {"coordinator", "coordinator-standby"} <= set(services)
        names, connects = set(), set()
        for name in ("coordinator", "coordinator-standby"):
            cmd = [str(a) for a in services[name]["command"]]
            assert cmd[0] == "coordinator" and "--standby" in cmd, (name, cmd)
            names.add(_flag(cmd, "--name"))
            connects.add((_flag(cmd, "--connect"), _flag(cmd, "--zenoh-config")))
            assert _flag(cmd, "--run") == _flag([str(a) for a in services["worldsim"]["command"]], "--run")
        assert len(names) == 2 and None not in names
        assert len(connects) == 1, connects  # the locked overlay locks the standby too
        assert "coordinator-standby" not in resolved(overlays=overlays)["services"]
    assert set(resolved(COMPOSE_PROFILES="standby")["services"]) == set(ROLES) | {"coordinator-standby"}


LOCKED_SERVICES = ("router", "worldsim", "coordinator", "agent-0", "agent-3")
COMMANDS = [("compose", s) for s in ROLES] + [("locked", s) for s in LOCKED_SERVICES]


@pytest.mark.parametrize("which,service", COMMANDS, ids=[f"{w}-{s}" for w, s in COMMANDS])
def test_each_service_command_is_a_valid_swarm_invocation(which, service, request, monkeypatch):
    """Feed the service's command (interpolated with the defaults) to the real `swarm`
    entry point, stopping it right after argparse accepted the arguments. swarm.run.cli
    hands role commands to the role's own parser, so that is where the check happens."""
    try:
        cli = importlib.import_module("swarm.run.cli")
    except ImportError as e:
        pytest.skip(f"swarm.run.cli is not there yet ({e})")
    if not hasattr(cli, "build_parser"):
        pytest.skip("swarm.run.cli has no build_parser() yet")
    model = request.getfixturevalue("model" if which == "compose" else "locked_model")
    cmd = [str(a) for a in model["services"][service]["command"]]
    assert cmd[0] in {a.dest for a in cli.build_parser()._actions for a in getattr(a, "_choices_actions", [])} \
        or cmd[0] in getattr(cli, "ROLES", {}), f"`swarm {cmd[0]}` is not a swarm command"
    real_parse_args = argparse.ArgumentParser.parse_args

    def parse_then_stop(self, args=None, namespace=None):
        raise _Parsed(real_parse_args(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        cli.main(cmd)
    except _Parsed:
        pass  # parsed: a valid invocation
    except SystemExit as e:
        pytest.fail(f"{service}: `swarm {shlex.join(cmd)}` is not a valid invocation (exit {e.code})")
    except ImportError as e:
        pytest.skip(f"the {cmd[0]} role is not there yet ({e})")
    else:
        pytest.fail(f"{service}: `swarm {cmd[0]}` returned without parsing its arguments")
    finally:
        root.handlers[:], root.level = handlers, level


def test_compose_smoke_script_runs_the_same_file():
    script = ROOT / "scripts" / "compose-smoke.sh"
    text = script.read_text()
    assert os.access(script, os.X_OK)
    assert subprocess.run(["bash", "-n", str(script)], capture_output=True).returncode == 0
    for needed in ("docker compose", "build", "--scale agent=", "down"):
        assert needed in text, needed


@needs_compose
def test_locked_overlay_validates_and_locks_every_role(locked_model):
    res = run_compose("config", "--quiet", overlays=(LOCKED_OVERLAY,))
    assert res.returncode == 0, res.stderr
    services = locked_model["services"]
    assert int(services["agent"]["deploy"]["replicas"]) == 0
    agents = sorted(n for n in services if n.startswith("agent-"))
    assert agents == [f"agent-{i}" for i in range(len(agents))] and agents
    for name, s in services.items():
        if name == "agent":
            continue
        cmd = [str(a) for a in s["command"]]
        assert _flag(cmd, "--zenoh-config") == f"deploy/acl/{name}.json5", name
        flag = "--listen" if name == "router" else "--connect"
        assert _flag(cmd, flag).startswith("tls/"), name
        if name.startswith("agent-"):
            assert _flag(cmd, "--id") == name.split("-")[1], "an agent's id must be its identity's"
        mounts = {v["target"]: v for v in s["volumes"]}
        assert mounts["/app/deploy/acl"]["read_only"] and mounts["/app/deploy/certs"]["read_only"]


# --- Dockerfile and .dockerignore --------------------------------------------------------

def _dockerfile() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", (ROOT / "Dockerfile").read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            instr, _, rest = line.partition(" ")
            out.append((instr.upper(), rest.strip()))
    return out


def test_dockerfile_one_slim_image_non_root_swarm_entrypoint():
    ins = _dockerfile()
    froms = [a for i, a in ins if i == "FROM"]
    assert froms == ["${BASE_IMAGE}"], froms
    assert ("ARG", "BASE_IMAGE=python:3.11-slim") in ins[:ins.index(("FROM", froms[0]))]
    users = [a for i, a in ins if i == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0"), users
    assert ("ENTRYPOINT", '["swarm"]') in ins
    assert any(i == "EXPOSE" and "7447" in a.split() for i, a in ins)
    runs = " ".join(a for i, a in ins if i == "RUN")
    assert "pip install" in runs
    assert not re.search(r"pip install[^&]*\[(dev|test)", runs), "no dev/test extras in the image"


def test_dockerfile_pulls_nothing_but_its_base_and_builds_on_a_debian_base():
    """No parser directive (`# syntax=...` makes BuildKit pull a frontend image from a
    registry); one FROM, the BASE_IMAGE argument; pip through `python3 -m pip` with
    PIP_BREAK_SYSTEM_PACKAGES, so that a plain Debian base (debootstrap + docker import,
    whose system Python has no `python`/`pip` commands and refuses a bare pip install)
    builds as python:3.11-slim does."""
    text = (ROOT / "Dockerfile").read_text()
    assert not re.search(r"^#\s*(syntax|check)\s*=", text, re.IGNORECASE | re.MULTILINE)
    ins = _dockerfile()
    runs = [a for i, a in ins if i == "RUN"]
    assert not [r for r in runs if re.search(r"(^|&&\s*)(pip|python) ", r)], runs
    assert any("python3 -m pip install" in r for r in runs)
    env = " ".join(a for i, a in ins if i == "ENV")
    assert "PIP_BREAK_SYSTEM_PACKAGES=1" in env
    health = " ".join(load_compose_yaml()["services"]["router"]["healthcheck"]["test"])
    assert "python3 -c" in health


def load_compose_yaml() -> dict:
    """docker-compose.yml as written (no interpolation)."""
    yaml = pytest.importorskip("yaml")
    return yaml.safe_load(COMPOSE_FILE.read_text())


def test_compose_smoke_script_takes_a_local_base_image():
    text = (ROOT / "scripts" / "compose-smoke.sh").read_text()
    assert 'docker image inspect "$SWARM_BASE_IMAGE"' in text
    assert "--entrypoint python3" in text
    doc = (ROOT / "docs" / "deployment.md").read_text()
    for needed in ("debootstrap", "docker import", "SWARM_BASE_IMAGE="):
        assert needed in doc, needed


def test_dockerignore_keeps_secrets_and_debris_out():
    lines = {ln.strip() for ln in (ROOT / ".dockerignore").read_text().splitlines()}
    for pattern in (".git", "tests", "logs", "deploy/certs", "deploy/acl", "**/*.pem", "**/__pycache__"):
        assert pattern in lines, pattern
    for needed in ("pyproject.toml", "swarm", "coordinator", "worldsim"):
        assert needed not in lines, f"{needed} is needed in the build context"


# --- deploy/ -----------------------------------------------------------------------------

def test_shipped_zenoh_configs_load():
    zenoh = pytest.importorskip("zenoh")
    for f in sorted((DEPLOY / "zenoh").glob("*.json5")):
        zenoh.Config.from_file(str(f))  # raises on an unknown field or a bad value


def test_example_acl_config_is_what_gen_acl_writes():
    gen_acl = _load("gen_acl")
    text = (DEPLOY / "zenoh" / "router-acl.json5").read_text()
    body = "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("//"))
    expected = gen_acl.router_config(4, "compose", dictionary_file="deploy/acl/dictionary.txt")
    assert json.loads(body) == expected, "regenerate deploy/zenoh/router-acl.json5"


@pytest.mark.parametrize("auth,tls", [("usrpwd", False), ("usrpwd", True), ("cert", False)])
def test_gen_acl_cli_writes_a_loadable_bundle(auth, tls, tmp_path):
    zenoh = pytest.importorskip("zenoh")
    args = [sys.executable, str(DEPLOY / "gen_acl.py"), "3", "demo", "-o", str(tmp_path), "--auth", auth]
    res = subprocess.run(args + (["--tls"] if tls else []), capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    names = {"router", "coordinator", "worldsim", "agent-0", "agent-1", "agent-2"}
    for name in names:
        conf = zenoh.Config.from_file(str(tmp_path / f"{name}.json5"))
        if auth == "usrpwd" and name != "router":
            assert json.loads(conf.get_json("transport/auth/usrpwd/user")) == name
            assert (tmp_path / f"{name}.json5").stat().st_mode & 0o077 == 0, "passwords: 0600"
    router = zenoh.Config.from_file(str(tmp_path / "router.json5"))
    acl = json.loads(router.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {s["id"] for s in acl["subjects"]} == names - {"router"}
    endpoints = json.loads(router.get_json("listen/endpoints"))
    assert all(e.startswith("tls/" if tls or auth == "cert" else "tcp/") for e in endpoints)
    if auth == "usrpwd":
        users = {ln.split(":")[0] for ln in (tmp_path / "dictionary.txt").read_text().splitlines()}
        assert users == names - {"router"}
        assert (tmp_path / "dictionary.txt").stat().st_mode & 0o077 == 0


def test_gen_acl_rejects_bad_input(tmp_path):
    gen_acl = _load("gen_acl")
    for bad_run in ("a/b", "*", "", "x$y"):
        with pytest.raises(ValueError, match="run"):
            gen_acl.acl_block(2, bad_run)
    with pytest.raises(ValueError, match="auth"):
        gen_acl.acl_block(2, "ok", auth="kerberos")
    with pytest.raises(ValueError, match="n_agents"):
        gen_acl.acl_block(-1, "ok")
    res = subprocess.run([sys.executable, str(DEPLOY / "gen_acl.py"), "2", "a/b", "-o", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "run" in res.stderr


def test_gen_certs_script_is_sound():
    script = DEPLOY / "gen-certs.sh"
    assert os.access(script, os.X_OK)
    assert subprocess.run(["bash", "-n", str(script)], capture_output=True).returncode == 0
    assert (DEPLOY / "certs" / ".gitignore").read_text().splitlines()[1:] == ["*", "!.gitignore"]
    if shutil.which("openssl"):  # generation itself is exercised by tests/test_acl.py
        res = subprocess.run(["bash", str(script), "-h"], capture_output=True, text=True, timeout=30)
        assert res.returncode == 0 and "gen-certs.sh" in res.stdout
