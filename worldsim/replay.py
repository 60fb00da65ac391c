"""Replay a swarmtrack MCAP log onto the bus, as ``ros2 bag play`` does for a rosbag.

``replay`` re-publishes every raw bus channel (the bus messages' twins: their ``wire`` bytes,
worldsim.twins; the viewer channels ``/scene``, ``/report``, ``/agents`` and ``/targets`` are not
bus traffic and are skipped) with the exact recorded bytes, on the recorded key, in recorded order, at the recorded log times scaled
by ``1 / rate``. It takes any ``publish(key, data)`` callable, so tests drive it without
zenoh; ``main`` (the process entry point) is ``swarm replay LOG`` and publishes on the
zenoh bus (swarm.transport.open_bus).

Options (rosbag2's names): ``--rate R`` (2 = twice as fast), ``--loop`` (repeat until
stopped), ``--topics KEY ...`` (exact keys or zenoh patterns with ``*`` = one chunk and
``**`` = any number of chunks), ``--start-offset S`` (skip the first S seconds of the log),
``--start-paused`` (wait before the first message: press Enter when stdin is a terminal,
otherwise send the process SIGUSR1; the pid is logged). ``--foxglove [HOST:]PORT`` also serves
every channel of the log, as recorded and with the same pacing, to Foxglove over its WebSocket
protocol (worldsim.live).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

from swarm.bus import Bus, key_matches  # noqa: F401 - key_matches: replay's API too
from worldsim import logtools
from worldsim.logtools import LogError
from worldsim.recorder import RAW_ENCODING

log = logging.getLogger(__name__)

_MAX_NAP_S = 0.1  # longest single sleep, so a stop request is seen promptly


@dataclass(frozen=True)
class ReplayResult:
    """Messages published, passes over the log, wall time taken (s)."""

    messages: int
    passes: int
    elapsed_s: float


def topic_filter(topics: Iterable[str] | None) -> Callable[[str], bool]:
    """A predicate over keys: everything when ``topics`` is None, else any pattern."""
    if topics is None:
        return lambda key: True
    patterns = [str(t) for t in topics]
    if not patterns:
        raise ValueError("topics: expected at least one key or pattern, got none")
    return lambda key: any(key_matches(p, key) for p in patterns)


def wait_for_start(stop: threading.Event | None = None) -> None:
    """Block until the user says go: Enter on a terminal, else SIGUSR1 (main thread)."""
    if sys.stdin is not None and sys.stdin.isatty():
        log.warning("paused: press Enter to start")
        sys.stdin.readline()
        return
    resume = threading.Event()
    previous = signal.signal(signal.SIGUSR1, lambda *_: resume.set())
    log.warning("paused: send SIGUSR1 to pid %d to start (kill -USR1 %d)",
                os.getpid(), os.getpid())
    try:
        while not resume.wait(_MAX_NAP_S):
            if stop is not None and stop.is_set():
                return
    finally:
        signal.signal(signal.SIGUSR1, previous)


def _check_args(rate: float, start_offset_s: float) -> None:
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate: expected a finite number > 0, got {rate!r}")
    if not (isinstance(start_offset_s, (int, float)) and math.isfinite(start_offset_s)
            and start_offset_s >= 0):
        raise ValueError(f"start_offset_s: expected a number >= 0, got {start_offset_s!r}")


def replay(session_publish: Callable[[str, bytes], None], path: str | os.PathLike,
           rate: float = 1.0, loop: bool = False, topics: Iterable[str] | None = None,
           start_offset_s: float = 0.0, start_paused: bool = False,
           clock: Callable[[], float] = time.monotonic,
           sleep: Callable[[float], None] = time.sleep, *,
           stop: threading.Event | None = None,
           wait: Callable[[], None] | None = None, live: Any = None) -> ReplayResult:
    """Publish the log's bus messages with their recorded timing scaled by ``1 / rate``.

    ``clock`` (s) and ``sleep`` are injectable for tests; ``stop`` ends the replay between
    messages (a loop runs until it is set); ``wait`` replaces ``wait_for_start`` when
    ``start_paused``. ``live`` (a worldsim.live.LiveView): every channel of the log (the bus
    messages' twins, /scene, /report, ...) also goes to it, as recorded, with the same pacing.
    Raises LogError for a missing, truncated or corrupt log.
    """
    _check_args(rate, start_offset_s)
    wanted = topic_filter(topics)
    logtools.require_complete(path)
    if start_paused:
        (wait or (lambda: wait_for_start(stop)))()
    if live is not None:
        _advertise(live, path)
    began, sent, passes = clock(), 0, 0
    while not _stopped(stop):
        sent += _one_pass(session_publish, path, rate, wanted, int(start_offset_s * 1e9),
                          clock, sleep, stop, live)
        passes += 1
        if not loop:
            break
        if sent == 0:
            log.warning("%s: nothing to replay on the chosen topics; not looping", path)
            break
    return ReplayResult(messages=sent, passes=passes, elapsed_s=clock() - began)


def _stopped(stop: threading.Event | None) -> bool:
    return stop is not None and stop.is_set()


def _one_pass(publish: Callable[[str, bytes], None], path: str | os.PathLike, rate: float,
              wanted: Callable[[str], bool], offset_ns: int, clock: Callable[[], float],
              sleep: Callable[[float], None], stop: threading.Event | None,
              live: Any = None) -> int:
    """One pass over the log; the log's first message time plus the offset is time zero."""
    origin: int | None = None
    wall0 = clock()
    sent = 0
    for message in logtools.iter_messages(path, as_stored=live is not None):
        if origin is None:
            origin = message.log_time + offset_ns
        bus = message.wire is not None and wanted(message.topic)
        if message.log_time < origin or not (bus or live is not None):
            continue
        _wait_until(wall0 + (message.log_time - origin) / 1e9 / rate, clock, sleep, stop)
        if _stopped(stop):
            break
        if live is not None:
            _to_live(live, message)
        if bus:
            publish(message.topic, message.wire)
            sent += 1
    return sent


def _advertise(live: Any, path: str | os.PathLike) -> None:
    """Every channel of the log on the live view before the first message (from the summary),
    so a viewer sees them all at once and never subscribes to one still being set up."""
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    if summary is None:
        return
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if channel.message_encoding != RAW_ENCODING:  # format 1's bare msgpack: not decodable
            live.channel(channel.topic, channel.message_encoding, schema.name if schema else "",
                         schema.encoding if schema else "", schema.data if schema else b"",
                         dict(channel.metadata))


def _to_live(live: Any, message: logtools.LogMessage) -> None:
    """A recorded message on the live view, on its channel as recorded (advertised once)."""
    channel, schema = message.channel, message.schema
    if channel is None or channel.message_encoding == RAW_ENCODING:  # format 1: not decodable
        return
    live.channel(message.topic, message.message_encoding, schema.name if schema else "",
                 schema.encoding if schema else "", schema.data if schema else b"",
                 dict(channel.metadata))
    live.message(message.topic, message.log_time, message.data)


def _wait_until(target_s: float, clock: Callable[[], float], sleep: Callable[[float], None],
                stop: threading.Event | None) -> None:
    while not _stopped(stop):
        remaining = target_s - clock()
        if remaining <= 0:
            return
        sleep(min(remaining, _MAX_NAP_S))


# --------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    from swarm import transport

    parser = argparse.ArgumentParser(prog="swarm replay",
                                     description="Re-publish a recorded run on the bus.")
    parser.add_argument("log", metavar="LOG", help="MCAP file written by the recorder")
    parser.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    parser.add_argument("--loop", action="store_true", help="repeat until interrupted")
    parser.add_argument("--topics", nargs="+", metavar="KEY",
                        help="only these keys (zenoh patterns with * and ** allowed)")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="skip the first S seconds of the log")
    parser.add_argument("--start-paused", action="store_true",
                        help="wait for Enter (terminal) or SIGUSR1 before publishing")
    parser.add_argument("--foxglove", metavar="[HOST:]PORT",
                        help="also serve every channel of the log to Foxglove over its WebSocket "
                             "protocol on 127.0.0.1:PORT (HOST:PORT binds elsewhere)")
    transport.add_transport_arguments(parser)
    return parser


def _publisher(bus: Bus) -> Callable[[str, bytes], None]:
    """publish(key, data) on the bus: one reliable (blocking-congestion) publisher per key,
    so a fast replay is never silently dropped."""
    publishers: dict[str, Any] = {}

    def publish(key: str, data: bytes) -> None:
        if key not in publishers:
            publishers[key] = bus.publisher(key, reliable=True)
        publishers[key].put(data)

    return publish


def main(argv: Sequence[str] | None = None) -> int:
    """``swarm replay LOG [...]``: exit 0 when done, 2 for a bad log or flag, 1 if the bus
    cannot be reached."""
    from swarm import transport

    parser = build_parser()
    ns = parser.parse_args(argv)
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    try:
        _check_args(ns.rate, ns.start_offset)
        opts = transport.options_from_args(ns)
        logtools.require_complete(ns.log)
    except (LogError, ValueError) as exc:
        print(f"swarm replay: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    transport.install_stop_signals(stop)
    live = None
    try:
        if ns.foxglove is not None:
            from worldsim.live import LiveView, parse_address

            try:
                live = LiveView(*parse_address(ns.foxglove))
            except (ValueError, RuntimeError, OSError) as exc:
                print(f"swarm replay: {exc}", file=sys.stderr)
                return 2
            print(f"Foxglove live view: {live.address}", flush=True)
        with transport.open_bus(opts, stop) as bus:
            result = replay(_publisher(bus), ns.log, rate=ns.rate, loop=ns.loop,
                            topics=ns.topics, start_offset_s=ns.start_offset,
                            start_paused=ns.start_paused, stop=stop, live=live)
    except LogError as exc:
        print(f"swarm replay: {exc}", file=sys.stderr)
        return 2
    except transport.TransportError as exc:
        print(f"swarm replay: {exc}", file=sys.stderr)
        return 1
    finally:
        if live is not None:
            live.close()
    print(f"replayed {result.messages} messages in {result.passes} pass(es), "
          f"{result.elapsed_s:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
