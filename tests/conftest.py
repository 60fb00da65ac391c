"""Shared fixtures: a free loopback port and a real zenoh router process on 127.0.0.1.

``free_port()`` is importable (``from conftest import free_port``); ``router`` yields the
endpoint string ``tcp/127.0.0.1:PORT`` of a freshly spawned ``python -m swarm.transport``
process, which is killed at teardown. Loopback only: no other address is ever used.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Iterator

import pytest

from swarm.transport import LOOPBACK, free_port  # noqa: F401 - re-exported for the tests
from swarm.transport import wait_port as wait_for_port

REPO = Path(__file__).resolve().parents[1]


def python_env() -> dict[str, str]:
    """The environment for child processes: the repository importable, output unbuffered."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def stop_process(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """Terminate a child (then kill it) and reap it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)


def spawn_router(port: int) -> subprocess.Popen:
    """Start ``python -m swarm.transport --listen tcp/127.0.0.1:port``; wait until it listens."""
    log = tempfile.TemporaryFile()  # a file, not a pipe: a chatty child never blocks
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm.transport", "--listen", f"tcp/{LOOPBACK}:{port}"],
        cwd=REPO, env=python_env(), stdout=subprocess.DEVNULL, stderr=log)
    if not wait_for_port(port):
        stop_process(proc)
        log.seek(0)
        raise RuntimeError(f"router on port {port} did not start: {log.read()!r}")
    log.close()
    return proc


@pytest.fixture
def router() -> Iterator[str]:
    """A real router process on a free loopback port; yields ``tcp/127.0.0.1:PORT``."""
    port = free_port()
    proc = spawn_router(port)
    try:
        yield f"tcp/{LOOPBACK}:{port}"
    finally:
        proc.kill()
        proc.wait(5)


def load_deploy_module(name: str):
    """A script of deploy/ (not a package) imported as module `name`."""
    path = Path(__file__).resolve().parents[1] / "deploy" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod
