"""A small progress line on stderr when it is a terminal (no dependency, no noise in pipes).

A step that runs long (a dense crowd of thousands of agents with collision rows: a minute or
more a step) does not freeze the line: while no step has ended for LONG_STEP_S, a ticker thread
redraws it every TICK_S with how long the step in progress has run so far.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Callable

# A step that has run this long (s) is shown as running, with its time so far.
LONG_STEP_S = 2.0
# How often the ticker redraws the line while a step runs long (s).
TICK_S = 1.0


class Progress:
    def __init__(self, total: int, label: str, enabled: bool | None = None, *,
                 clock: Callable[[], float] = time.monotonic, ticker: bool = True) -> None:
        self.total, self.label = total, label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._clock = clock
        self.start = clock()
        self._last = 0.0
        self._done, self._since, self._note = 0, self.start, ""  # the steps ended, when the last one did
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._ticker = None
        if self.enabled and ticker:
            self._ticker = threading.Thread(target=self._tick_loop, name="progress", daemon=True)
            self._ticker.start()

    def update(self, done: int, note: str = "") -> None:
        now = self._clock()
        with self._lock:
            if done != self._done:
                self._done, self._since = done, now
            self._note = note
            if not self.enabled or (now - self._last < 0.1 and done < self.total):
                return
            self._last = now
            self._draw(now)

    def tick(self) -> None:
        """Redraw the line with the time the step in progress has run, once it has run
        LONG_STEP_S (the ticker thread calls this every TICK_S)."""
        now = self._clock()
        with self._lock:
            if self.enabled and not self._closed.is_set() and self._running(now) is not None:
                self._draw(now)

    def _running(self, now: float) -> float | None:
        """How long the step in progress has run, where that is LONG_STEP_S or more (else None)."""
        running = now - self._since
        return running if running >= LONG_STEP_S and self._done < self.total else None

    def _draw(self, now: float) -> None:
        running = self._running(now)
        note = self._note if running is None else f"step {self._done + 1}: {running:.0f} s so far"
        width = 30
        filled = int(width * self._done / max(self.total, 1))
        rate = self._done / max(now - self.start, 1e-9)
        sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {self._done}/{self.total} "
                         f"{rate:5.1f} steps/s {note:<40.40}")
        sys.stderr.flush()

    def _tick_loop(self) -> None:
        while not self._closed.wait(TICK_S):
            self.tick()

    def note(self, text: str) -> None:
        """A line of its own on stderr (a terminal or not), below the bar."""
        with self._lock:
            sys.stderr.write(("\r\033[K" if self.enabled else "") + text + "\n")
            sys.stderr.flush()
            self._last = 0.0

    def close(self) -> None:
        self._closed.set()
        if self._ticker is not None:
            self._ticker.join(timeout=2 * TICK_S)
        if self.enabled:
            with self._lock:
                sys.stderr.write("\n")
                sys.stderr.flush()
