"""The live view: a run's log channels served over the Foxglove WebSocket protocol (issue #16).

``LiveView`` starts foxglove-sdk's WebSocket server on HOST:PORT (127.0.0.1 by default) and
serves whatever a ``worldsim.recorder.Recorder`` records, channel for channel: the same topics,
encodings, schemas and bytes as the log (the bus messages' JSON twins, /scene, /report, /agents,
/targets). ``swarm up SCENARIO --foxglove PORT`` (the world-sim's recorder) and ``swarm replay
LOG --foxglove PORT`` (the log's records, paced) use it; open ``ws://HOST:PORT`` in Foxglove.

A slow or vanished viewer never slows the run: ``message`` only appends to a bounded queue
(``backlog`` messages; when it is full the message is dropped and counted in ``dropped``) that
a sender thread hands to the SDK, whose server keeps its own bounded backlog per client
(``message_backlog_size``) and drops for a client that does not keep up.

foxglove-sdk is imported only here, when a live view is asked for.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import Any

log = logging.getLogger(__name__)
BACKLOG = 4096  # messages queued for the server before new ones are dropped (~20 steps of 100 agents)
DEFAULT_HOST = "127.0.0.1"


def parse_address(spec: str) -> tuple[str, int]:
    """``PORT`` (on 127.0.0.1) or ``HOST:PORT`` -> (host, port); ValueError otherwise."""
    host, _, port = str(spec).rpartition(":")
    host = host.strip("[]") or DEFAULT_HOST
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"--foxglove {spec}: expected PORT or HOST:PORT with a port in 0..65535")
    return host, int(port)


class LiveView:
    """A Foxglove WebSocket server fed without ever blocking the caller (module doc)."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = 8765, backlog: int = BACKLOG,
                 name: str = "swarmtrack") -> None:
        import foxglove

        self._fox = foxglove
        self._context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host=host, port=port,
                                            context=self._context,
                                            message_backlog_size=backlog)
        self.host = host
        self.port = self.server.port
        self.backlog = int(backlog)
        self.dropped = 0
        self.sent = 0
        self._channels: dict[str, Any] = {}
        self._queue: deque[tuple[str, int, bytes]] = deque()
        self._cond = threading.Condition()
        self._closing = False
        self.paused = threading.Event()  # tests: hold the sender (a stalled server)
        self._thread = threading.Thread(target=self._send, name="foxglove-live", daemon=True)
        self._thread.start()
        log.info("Foxglove live view on %s", self.address)

    @property
    def address(self) -> str:
        """What to open in Foxglove (Open connection -> Foxglove WebSocket)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def channel(self, topic: str, message_encoding: str, schema_name: str,
                schema_encoding: str, schema_data: bytes,
                metadata: dict[str, str] | None = None) -> None:
        """Advertise a channel (once per topic; again is a no-op)."""
        with self._cond:
            if topic in self._channels:
                return
            schema = (self._fox.Schema(name=schema_name, encoding=schema_encoding,
                                       data=bytes(schema_data)) if schema_name else None)
            self._channels[topic] = self._fox.Channel(
                topic, message_encoding=message_encoding, schema=schema,
                context=self._context, metadata=dict(metadata or {}))

    def message(self, topic: str, log_time_ns: int, data: bytes) -> bool:
        """Queue one message of an advertised channel; False (counted) if the queue is full."""
        with self._cond:
            if len(self._queue) >= self.backlog or self._closing:
                self.dropped += 1
                return False
            self._queue.append((topic, int(log_time_ns), bytes(data)))
            self._cond.notify()
        return True

    def _send(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: (self._queue and not self.paused.is_set())
                                    or self._closing, timeout=0.1)
                if self._closing and not self._queue:
                    return
                if self.paused.is_set() or not self._queue:
                    continue
                batch = list(self._queue)
                self._queue.clear()
                channels = self._channels
            for topic, t, data in batch:
                channel = channels.get(topic)
                if channel is not None:
                    try:
                        channel.log(data, log_time=t)
                        self.sent += 1
                    except Exception as exc:  # noqa: BLE001 - a viewer's trouble never ends a run
                        log.warning("live view: %s: %s", topic, exc)

    def close(self) -> None:
        """Send what is queued, stop the server. Idempotent."""
        with self._cond:
            if self._closing:
                return
            self._closing = True
            self.paused.clear()
            self._cond.notify_all()
        self._thread.join(timeout=5.0)
        self.server.stop()
        if self.dropped:
            log.warning("live view: %d messages dropped (the viewer did not keep up)", self.dropped)
