"""A coordinator process stops at once on SIGTERM / SIGINT, also while it waits for its team
or for the world's first step (issue #17: `docker compose down` waited out the 30 s team wait
and ended the coordinator with exit 137)."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import pytest

from conftest import python_env


READY = " waits up to "  # the coordinator's log line as it enters the team wait


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_coordinator_stops_within_a_second_while_waiting_for_its_team(router, signum):
    proc = subprocess.Popen([sys.executable, "-m", "swarm.run.cli", "-v", "coordinator", "fig3", "--run", "sig",
                             "--connect", router, "--team-timeout", "30"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=python_env())
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        for line in proc.stderr:
            lines.append(line)
            if READY in line:
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        # imports, the session, the election, then the team wait (no agent will come)
        assert ready.wait(60), "".join(lines)[-2000:]
        time.sleep(0.3)  # well inside the wait
        assert proc.poll() is None, "".join(lines)[-2000:]
        sent = time.monotonic()
        proc.send_signal(signum)
        proc.wait(20)
        took = time.monotonic() - sent
        reader.join(5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    err = "".join(lines)
    assert took < 1.0, (took, err[-1000:])
    assert proc.returncode in (0, 128 + signum, -signum), (proc.returncode, err[-1000:])
    assert "Traceback" not in err
    assert "agents alive after" not in err, err[-1000:]  # stopped, not timed out: no such warning
    assert "coordinator finished 0/" in err, err[-1000:]
