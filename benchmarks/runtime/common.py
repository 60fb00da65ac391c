"""What the runtime benchmark's modules share: the step length, the roles, progress lines on
stderr, percentiles and a free loopback port."""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterable

ROOT = Path(__file__).resolve().parents[2]
DT = 0.1  # s, the scenario's step
ROLES = ("router", "worldsim", "coordinator", "agent")


def say(msg: str) -> None:
    print(f"[bench_runtime {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def pct(values: Iterable[float | None], q: float) -> float | None:
    """The q-th percentile (0..100, linear interpolation), None for no data."""
    xs = sorted(v for v in values if v is not None)
    if not xs:
        return None
    pos = (len(xs) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (the router's)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def swarm_command() -> list[str]:
    """The `swarm` entry point: the installed script, else this interpreter's module."""
    exe = shutil.which("swarm")
    return [exe] if exe else [sys.executable, "-m", "swarm.run.cli"]


def end_launcher(proc: subprocess.Popen, waits: tuple[float, float, float] = (20.0, 5.0, 5.0),
                 log: Callable[[str], None] = say) -> None:
    """SIGINT the launcher (its clean stop), then SIGTERM, then SIGKILL, each after the one
    before had ``waits`` seconds; by its PID only."""
    for sig, wait in zip((signal.SIGINT, signal.SIGTERM, signal.SIGKILL), waits):
        if proc.poll() is not None:
            break
        log(f"sending {sig.name} to the launcher (pid {proc.pid})")
        proc.send_signal(sig)
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            pass
