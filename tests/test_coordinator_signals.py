"""A coordinator process stops at once on SIGTERM / SIGINT, also while it waits for its team
or for the world's first step (issue #17: `docker compose down` waited out the 30 s team wait
and ended the coordinator with exit 137)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from conftest import python_env


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_coordinator_stops_within_a_second_while_waiting_for_its_team(router, signum):
    proc = subprocess.Popen([sys.executable, "-m", "swarm.run.cli", "coordinator", "fig3", "--run", "sig",
                             "--connect", router, "--team-timeout", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=python_env())
    try:
        time.sleep(4.0)  # imports, the session, then inside the team wait (no agent will come)
        assert proc.poll() is None, proc.communicate()
        sent = time.monotonic()
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=20)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert took < 1.0, (took, err[-1000:])
    assert proc.returncode in (0, 128 + signum, -signum), (proc.returncode, err[-1000:])
    assert "Traceback" not in err
