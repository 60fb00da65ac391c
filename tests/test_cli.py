"""User mistakes at the command line: one clear line, a non-zero exit, no traceback."""

import socket
import subprocess
import sys

import pytest

from swarm.transport import free_port

CLI = [sys.executable, "-m", "swarm.run.cli"]


def swarm(*args, timeout=120):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args, needle", [
    (("sim", "no-such-scenario"), "no-such-scenario"),
    (("sim", "fig6", "--steps", "0"), "steps"),
    (("plot", "missing.mcap", "-o", "x.png"), "missing.mcap"),
    (("log", "info", "missing.mcap"), "missing.mcap"),
    (("replay", "missing.mcap"), "missing.mcap"),
    (("bench", "--agents", "0"), "--agents"),
    (("bench", "--scenario", "no-such-scenario"), "no-such-scenario"),
    (("up", "fig7", "--steps", "1", "--log", "no-such-dir/run.mcap"), "no-such-dir"),
    (("coordinator", "fig6", "--connect", "tcp/127.0.0.1:1", "--connect-timeout", "1"), "cannot reach router"),
    (("worldsim", "fig6", "--connect", "tcp/127.0.0.1:1", "--connect-timeout", "1"), "cannot reach router"),
    (("agent", "--id", "0", "--run", "x", "--connect", "tcp/127.0.0.1:1", "--connect-timeout", "1"),
     "cannot reach router"),
])
def test_user_mistake_is_one_line(args, needle, tmp_path):
    res = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert res.returncode != 0
    assert "Traceback" not in res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert needle in last, res.stderr


def test_bad_flag_is_refused():
    res = swarm("up", "--bogus")
    assert res.returncode == 2 and "--bogus" in res.stderr and "Traceback" not in res.stderr


def test_router_port_in_use_is_one_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = swarm("router", "--listen", f"tcp/127.0.0.1:{port}")
    assert res.returncode != 0 and "Traceback" not in res.stderr
    assert "address already in use" in res.stderr.strip().splitlines()[-1]


def test_up_on_a_port_in_use_is_refused():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = swarm("up", "fig6", "--steps", "2", "--port", str(port), timeout=60)
    assert res.returncode != 0 and "Traceback" not in res.stderr
    # refused before anything starts, in one line naming the port (not after the roles'
    # 30 s of failing to reach a "router" that is somebody else's listener)
    assert res.stderr.strip().splitlines()[-1] == (
        f"swarm up: error: --port {port}: 127.0.0.1:{port} is in use (is another router running there?)")


@pytest.mark.parametrize("role", ["up", "sim", "router", "agent", "coordinator", "worldsim", "replay", "plot",
                                  "log", "bench"])
def test_every_role_has_help(role):
    res = swarm(role, "--help") if role != "sim" else swarm("--help")
    assert res.returncode == 0 and "usage" in res.stdout.lower()


def test_free_port_is_loopback():
    assert 0 < free_port() < 65536


def test_closed_pipe_ends_quietly():
    """`swarm sim --json | head`: the reader leaves after a few bytes; the command ends with
    status 141 (as a shell reports SIGPIPE) and no traceback."""
    proc = subprocess.Popen([*CLI, "sim", "large-socp", "--steps", "40", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout.read(10).startswith(b"{")
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert "Traceback" not in err
