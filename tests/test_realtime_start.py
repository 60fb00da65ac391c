"""A realtime run starts when its team is there (issue #17): the world-sim's clock waits for
the coordinator's first plan (its team assembled, or its join timeout) and that plan waits
briefly for a pose of every agent alive, so a realtime run opens as a lockstep one does: with
the whole team planned for and every target covered (it opened with 5 to 12 steps without
coverage: the targets moved off while the agents joined)."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import python_env


def test_realtime_fig3_opens_with_the_whole_team_and_coverage():
    done = subprocess.run([sys.executable, "-m", "swarm.run.cli", "up", "fig3", "--mode", "realtime",
                           "--steps", "10", "--json"],
                          capture_output=True, text=True, timeout=300, env=python_env())
    assert done.returncode == 0, done.stderr[-2000:]
    hist = json.loads(done.stdout)["history"]
    assert hist[0]["agents"] == list(range(8)), hist[0]["agents"]
    opening = [h["guarantees"]["coverage"] for h in hist[:5]]
    assert all(opening), opening
