"""Decode-or-drop for every process that listens on the bus: a bad message is counted by
reason and dropped, never raised into zenoh's callback thread. Pure (no zenoh import)."""

from __future__ import annotations

import logging
import threading
from collections import Counter

from swarm.protocol import ProtocolError, decode

log = logging.getLogger(__name__)


class DropCounter:
    """Counts of dropped messages by reason (thread-safe); logs the first of each reason."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()

    def drop(self, reason: str, detail: str = "") -> None:
        with self._lock:
            self._counts[reason] += 1
            first = self._counts[reason] == 1
        if first:
            log.warning("dropped a message (%s): %s", reason, detail)

    def decode(self, data: bytes, expected: type):
        """The message, or None (counted as 'bad_<type>') if the bytes are not one."""
        try:
            return decode(data, expected)
        except ProtocolError as exc:
            self.drop(f"bad_{expected.__name__}", str(exc))
            return None

    def snapshot(self) -> tuple[tuple[str, int], ...]:
        with self._lock:
            return tuple(sorted(self._counts.items()))
