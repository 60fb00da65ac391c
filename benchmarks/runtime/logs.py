"""The notable lines of a run's process logs (`swarm up --process-logs DIR`): errors and
tracebacks of any role, agents holding position or dropping messages, agents the coordinator
lost, and the bursts in which it lost most of the team at once (its own link, not the agents)."""

from __future__ import annotations

import time
from pathlib import Path

COUNTS = ("agent_holding", "agent_dropped", "coordinator_lost", "coordinator_warnings",
          "mass_loss_events", "team_timeout", "errors", "tracebacks")


def log_time(line: str) -> float | None:
    """Wall-clock seconds of a role's log line ("2026-01-01 12:00:00,123 ...", local time)."""
    try:
        return time.mktime(time.strptime(line[:19], "%Y-%m-%d %H:%M:%S")) + int(line[20:23]) / 1000
    except (ValueError, IndexError):
        return None


def loss_bursts(lost_lines: list[str], n_agents: int) -> int:
    """How often the coordinator lost at least half the team (and 2) within two seconds."""
    per_second: dict[str, int] = {}
    for ln in lost_lines:  # "2026-01-01 12:00:00,123 ..." -> seconds
        per_second[ln[:19]] = per_second.get(ln[:19], 0) + 1
    secs = sorted(per_second)
    bursts, i = 0, 0
    while i < len(secs):
        total = sum(per_second[s] for s in secs[i:i + 2])
        if total >= max(2, n_agents // 2):
            bursts += 1
            i += 2
        else:
            i += 1
    return bursts


def scan_logs(logs: Path, n_agents: int, window: tuple[float, float] | None) -> dict[str, int]:
    """Counts of notable lines in the process logs, those with a time stamp counted only inside
    ``window`` (first to last tick, wall-clock s): what happens before the first step (agents
    waiting) or after the last (agents leaving) is not counted."""
    lo, hi = window or (float("-inf"), float("inf"))

    def inside(line: str) -> bool:
        t = log_time(line)
        return t is None or lo <= t < hi
    counts = dict.fromkeys(COUNTS, 0)
    if not logs.is_dir():
        return counts
    for f in logs.glob("*.log"):
        text = f.read_text(errors="replace")
        counts["errors"] += text.count(" ERROR ")
        counts["tracebacks"] += text.count("Traceback")
        if f.name.startswith("agent-"):
            counts["agent_holding"] += sum(1 for ln in text.splitlines() if "holding position" in ln and inside(ln))
            counts["agent_dropped"] += text.count("dropped a message")
        elif f.name == "coordinator.log":
            lost_lines = [ln for ln in text.splitlines() if ln.endswith(" lost") and inside(ln)]
            counts["coordinator_lost"] += len(lost_lines)
            counts["coordinator_warnings"] += text.count("WARNING")
            counts["mass_loss_events"] = loss_bursts(lost_lines, n_agents)
            counts["team_timeout"] = text.count("agents alive after")
    return counts
