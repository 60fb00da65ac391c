"""A small progress line on stderr when it is a terminal (no dependency, no noise in pipes)."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, label: str, enabled: bool | None = None) -> None:
        self.total, self.label = total, label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.start = time.monotonic()
        self._last = 0.0

    def update(self, done: int, note: str = "") -> None:
        now = time.monotonic()
        if not self.enabled or (now - self._last < 0.1 and done < self.total):
            return
        self._last = now
        width = 30
        filled = int(width * done / max(self.total, 1))
        rate = done / max(now - self.start, 1e-9)
        sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} "
                         f"{rate:5.1f} steps/s {note:<40.40}")
        sys.stderr.flush()

    def note(self, text: str) -> None:
        """A line of its own on stderr (a terminal or not), below the bar."""
        sys.stderr.write(("\r\033[K" if self.enabled else "") + text + "\n")
        sys.stderr.flush()
        self._last = 0.0

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()
