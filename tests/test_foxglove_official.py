"""The logs as the Foxglove app reads them (issue #16): the MCAP TypeScript reader (indexed and
streaming), the official JSON schemas as published (npm ``@foxglove/schemas``), ajv, and
Foxglove's JSON-schema parser rules (tests/foxglove_read.js), on logs of shipped scenarios from
``swarm sim``, ``swarm up`` lockstep and realtime, and a killed run after ``swarm log recover``;
``swarm log check`` on each too. The vendored schemas (worldsim/schemas/) must be the published
ones. Skipped cleanly where node or npm is absent or the npm registry cannot be reached.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.run.sim import run_sim
from swarm.scenario import load_scenario, shipped_scenarios
from worldsim import foxglove, logcheck, logtools

ROOT = Path(__file__).resolve().parents[1]
READER = Path(__file__).with_name("foxglove_read.js")
PACKAGES = ("@mcap/core@2", "@mcap/support@1", "@foxglove/schemas@2", "ajv@8")
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _npm_install(where: Path, packages: tuple[str, ...], timeout_s: float) -> Path:
    """``npm install packages`` into ``where``; its node_modules (skips without node or registry)."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node and npm are not installed")
    (where / "package.json").write_text('{"name": "swarmtrack-foxglove-check", "private": true}')
    try:
        done = subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--loglevel=error", "--ignore-scripts",
                               *packages], cwd=where, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.skip("npm install timed out (is the npm registry reachable?)")
    if done.returncode != 0:
        pytest.skip(f"npm install failed (registry unreachable?): {done.stderr.strip()[-300:]}")
    return where / "node_modules"


@pytest.fixture(scope="module")
def node_modules(tmp_path_factory) -> Path:
    """The npm packages Foxglove is built on, in a temp dir (skips without node or registry)."""
    return _npm_install(tmp_path_factory.mktemp("npm"), PACKAGES, 120)


def foxglove_read(node_modules: Path, *logs: Path) -> list[dict]:
    done = subprocess.run(["node", str(READER), *map(str, logs)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "NODE_PATH": str(node_modules)})
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in done.stdout.splitlines()]


def test_vendored_schemas_are_the_published_ones(node_modules):
    script = ("const s = require('@foxglove/schemas/jsonschema');"
              "console.log(JSON.stringify({SceneUpdate: s.SceneUpdate, PosesInFrame: s.PosesInFrame}))")
    done = subprocess.run(["node", "-e", script], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "NODE_PATH": str(node_modules)})
    assert done.returncode == 0, done.stderr
    published = json.loads(done.stdout)
    for name, schema in published.items():
        assert foxglove.official_schema(f"foxglove.{name}") == schema, f"{name}: update worldsim/schemas/"


def _swarm(*args: str, timeout: float = 120) -> None:
    done = subprocess.run([sys.executable, "-m", "swarm.run.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=ENV, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]


def _killed_and_recovered(tmp: Path) -> Path:
    """A ``swarm sim`` SIGKILLed mid-run, then ``swarm log recover``."""
    cut, fixed = tmp / "killed.mcap", tmp / "recovered.mcap"
    child = subprocess.Popen([sys.executable, "-m", "swarm.run.cli", "sim", "fig8-ring",
                              "--steps", "400", "--log", str(cut)], env=ENV, cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not cut.exists() or cut.stat().st_size < 200_000):
            time.sleep(0.05)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    assert not logtools.log_info(cut)["complete"]
    assert logtools.recover(cut, fixed).messages > 0
    return fixed


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """Logs of shipped scenarios, in every way a run is recorded (a few steps each)."""
    tmp = tmp_path_factory.mktemp("logs")
    out: dict[str, Path] = {}
    for name in ("fig3", "track-3d", "track-bearing"):  # swarm sim is run_sim in-process
        out[f"sim {name}"] = tmp / f"sim-{name}.mcap"
        run_sim(load_scenario(name).with_overrides(steps=4), log=out[f"sim {name}"], progress=False)
    out["up lockstep fig8-ring"] = tmp / "up-lockstep.mcap"
    _swarm("up", "fig8-ring", "--steps", "4", "--log", str(out["up lockstep fig8-ring"]))
    out["up realtime track-ring"] = tmp / "up-realtime.mcap"
    _swarm("up", "track-ring", "--mode", "realtime", "--steps", "4", "--log",
           str(out["up realtime track-ring"]))
    out["killed and recovered"] = _killed_and_recovered(tmp)
    return out


def _check_read(found: dict, path: Path) -> None:
    info = logtools.log_info(path)
    assert found["problems"] == [], (path.name, found["problemCount"], found["problems"])
    assert found["indexed"] == found["streamed"] == info["messages"] > 0
    assert found["channels"] == len(info["channels"])


def test_every_log_reads_in_foxglove_without_a_problem(node_modules, logs):
    results = foxglove_read(node_modules, *logs.values())
    assert len(results) == len(logs)
    for (what, path), found in zip(logs.items(), results):
        _check_read(found, path)
        assert logcheck.problems(path) == [], what
        topics = set(found["counts"])
        assert {"/scene", "/report", "/agents", "/targets"} <= topics, what
        if "track" in what:
            assert any(t.endswith("/coordinator/estimates") for t in topics), what


@pytest.mark.slow
@pytest.mark.parametrize("name", shipped_scenarios())
def test_every_shipped_scenario_reads_in_foxglove(node_modules, tmp_path, name):
    path = tmp_path / f"{name}.mcap"
    _swarm("sim", name, "--steps", "2", "--log", str(path), timeout=300)
    [found] = foxglove_read(node_modules, path)
    _check_read(found, path)
    assert logcheck.problems(path) == []


@pytest.fixture(scope="module")
def foxglove_app(tmp_path_factory) -> Path:
    """The Foxglove app's core package (its JSON-schema parser is inside) and what it needs."""
    return _npm_install(tmp_path_factory.mktemp("npm-app"),
                        ("@foxglove/studio-base@1", "@protobufjs/base64@1", "@mcap/core@2", "@mcap/support@1"), 300)


def test_foxglove_apps_own_parser_takes_every_json_channel(foxglove_app, logs):
    """The issue's reader: Foxglove's parseJsonSchema (out of the app's published bundle) parses
    every JSON channel's schema and post-processes every message, on every log."""
    done = subprocess.run(["node", str(Path(__file__).with_name("foxglove_parse.js")), *map(str, logs.values())],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "NODE_PATH": str(foxglove_app)})
    assert done.returncode == 0, done.stderr[-2000:]
    results = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(results) == len(logs)
    for what, found in zip(logs, results):
        assert found["problems"] == [], (what, found["problems"][:5])
        info = logtools.log_info(logs[what])
        assert found["channels"] == len(info["channels"]) and found["messages"] == info["messages"], (what, found)


UP = [(n, mode) for n in shipped_scenarios() if load_scenario(n).n_agents <= 150 for mode in ("lockstep", "realtime")]


@pytest.mark.slow
@pytest.mark.parametrize("name, mode", UP, ids=[f"{n}-{m}" for n, m in UP])
def test_every_shipped_scenario_from_swarm_up_reads_in_foxglove(node_modules, foxglove_app, tmp_path, name, mode):
    """The issue's "done when" for the distributed runs: `swarm up` of every shipped scenario that
    fits this machine as processes (huge-full's 1000 agents do not), lockstep and realtime."""
    path = tmp_path / f"{name}-{mode}.mcap"
    _swarm("up", name, "--mode", mode, "--steps", "3", "--log", str(path), timeout=600)
    [found] = foxglove_read(node_modules, path)
    _check_read(found, path)
    assert logcheck.problems(path) == []
    done = subprocess.run(["node", str(Path(__file__).with_name("foxglove_parse.js")), str(path)],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "NODE_PATH": str(foxglove_app)})
    assert done.returncode == 0 and json.loads(done.stdout)["problems"] == [], done.stdout + done.stderr[-1000:]
