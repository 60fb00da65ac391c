"""The shared zenoh code: configuration from flags, sessions, the router, and ZenohBus, the
zenoh implementation of swarm.bus.Bus (membership by liveliness tokens: swarm.membership).
Besides swarm.membership, only the process entry points (their ``main``) reach zenoh, and
only through this module (``open_bus``).

Topology (DESIGN §2): one router and every other process a client with explicit
``tcp/HOST:PORT`` endpoints; multicast and gossip scouting off. A SIGKILLed process's
liveliness token vanishes as soon as the router sees its TCP link close, a hung one's after
the lease (``lease_ms``, default 2 s). Across hosts (issue #17, docs/deployment.md §2b): a
router per host, each listing the others (``--connect``: MESH_ROUTER, ROUTER_RUNTIME), and
every client its own host's router first and the others after it (zenoh opens one session,
to the first that answers, and the next one when that router is lost).

No session is opened at import time. ``python -m swarm.transport --listen tcp/HOST:PORT``
runs an embedded router (zenoh's router mode from the Python package; no zenohd needed).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
from typing import Any, Iterator, Sequence

import zenoh

from swarm.bus import (  # noqa: F401 - the errors are part of this module's API
    Bus, DuplicateIdError, Handle, Latest, MessageCallback, Publisher, TokenCallback,
    TransportError,
)

log = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
ZENOH_MODES = ("client", "peer", "router")
LOOPBACK = "127.0.0.1"
_ENDPOINT = re.compile(r"[a-z0-9-]+/\S+")


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port on ``host`` (loopback by default) that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def wait_port(port: int, timeout_s: float = 10.0, host: str = LOOPBACK) -> bool:
    """True once something accepts TCP connections on host:port (False after the timeout)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.settimeout(0.2)
            if sock.connect_ex((host, port)) == 0:
                return True
        time.sleep(0.05)
    return False


@dataclasses.dataclass(frozen=True)
class TransportOptions:
    """How a process joins the bus. Times in seconds unless named ``_ms``."""

    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    mode: str = "client"
    lease_ms: int = 2000
    config_file: str | None = None  # a zenoh json5 file, the base the options override
    multicast_scouting: bool = False
    open_timeout_s: float = 30.0  # give up reaching the router after this long
    retry_initial_s: float = 0.25  # first back-off; doubles up to retry_max_s
    retry_max_s: float = 4.0

    def __post_init__(self) -> None:
        for name in ("connect", "listen"):
            endpoints = tuple(getattr(self, name))
            object.__setattr__(self, name, endpoints)
            for ep in endpoints:
                if not isinstance(ep, str) or not _ENDPOINT.fullmatch(ep):
                    raise ValueError(f"{name}: expected endpoints like tcp/HOST:PORT, got {ep!r}")
        if self.mode not in ZENOH_MODES:
            raise ValueError(f"mode: expected one of {ZENOH_MODES}, got {self.mode!r}")
        if isinstance(self.lease_ms, bool) or not isinstance(self.lease_ms, int) \
                or self.lease_ms <= 0:
            raise ValueError(f"lease_ms: expected an int > 0, got {self.lease_ms!r}")
        for name in ("open_timeout_s", "retry_initial_s", "retry_max_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected a number >= 0, got {getattr(self, name)!r}")


def _endpoint_list(values: Sequence[str] | None) -> tuple[str, ...]:
    return tuple(ep.strip() for v in values or () for ep in v.split(",") if ep.strip())


def add_transport_arguments(parser: argparse.ArgumentParser) -> None:
    """The transport flags every role shares."""
    group = parser.add_argument_group("transport")
    group.add_argument("--connect", action="append", metavar="ENDPOINT",
                       help=f"router endpoint(s) to connect to (default {DEFAULT_ENDPOINT})")
    group.add_argument("--listen", action="append", metavar="ENDPOINT",
                       help="endpoint(s) to listen on (router/peer modes)")
    group.add_argument("--zenoh-mode", dest="zenoh_mode", choices=ZENOH_MODES,
                       default="client", help="zenoh mode of this process (default client)")
    group.add_argument("--lease-ms", type=int, default=2000,
                       help="link lease: a hung process is seen gone after this (default 2000)")
    group.add_argument("--zenoh-config", metavar="FILE", help="zenoh json5 config as the base")
    group.add_argument("--multicast-scouting", action="store_true",
                       help="enable multicast scouting (off by default)")
    group.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                       help="give up reaching the router after S seconds (default 30)")


def options_from_args(ns: argparse.Namespace) -> TransportOptions:
    """TransportOptions from flags parsed with add_transport_arguments (ValueError if bad)."""
    return TransportOptions(
        connect=_endpoint_list(ns.connect) or (DEFAULT_ENDPOINT,),
        listen=_endpoint_list(ns.listen), mode=ns.zenoh_mode, lease_ms=ns.lease_ms,
        config_file=ns.zenoh_config, multicast_scouting=ns.multicast_scouting,
        open_timeout_s=ns.connect_timeout)


# What a router needs for a large fleet (issue #17), on top of zenoh's defaults:
FLEET_ROUTER = {
    # Shared memory off: with it on, eclipse-zenoh 1.10.2 refuses same-host clients past ~350
    # ("No available SHM counters"), and nothing here needs it (a pose or a waypoint is ~100
    # bytes, under zenoh's 3 KB threshold for using it anyway).
    "transport/shared_memory/enabled": False,
    # Hundreds of agents start at once; the default 100 handshakes in flight refuses the rest
    # of the burst (they retry, and the team assembles seconds later).
    "transport/unicast/accept_pending": 1024,
    # Sessions a router keeps: the default 1000 is below a 1000-agent team plus its roles.
    "transport/unicast/max_sessions": 4096,
}

# What a router of a mesh (``swarm router --connect OTHER ...``, one router per host) sets on
# top: how it dials the other routers (issue #17). zenoh's default retry starts at 1 s and
# backs off to 4 s, so a router whose link came back could wait 4 s for its mesh: the mesh
# re-forms within 0.5 s of a link's return instead (a failed dial is one TCP SYN).
MESH_ROUTER = {
    "connect/retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2},
}

# A router's zenoh runtime: 4 rx and 2 tx worker threads (zenoh's default: 2 and 1). When a
# partitioned router's lease expires, zenoh closes that link with SO_LINGER 10 s, and closing a
# TCP socket with unsent data blocks the worker that does it until the data is delivered (the
# link is back) or 10 s pass (eclipse-zenoh/zenoh#1101). With the default workers that stalled
# other links' traffic through the router: the coordinator's waypoints and reports reached no
# one from the lease's end until the link came back (tests/test_hosts.py, measured 1.3-6.5 s);
# with these, 0.06 s at most. The variable is zenoh's own (ZENOH_RUNTIME, RON syntax); one set
# in the environment wins.
ROUTER_RUNTIME = "(rx: (worker_threads: 4), tx: (worker_threads: 2))"


def make_config(opts: TransportOptions) -> zenoh.Config:
    """A zenoh.Config: explicit endpoints, scouting off, the lease from the options (the link's
    lease is also how soon a hung or partitioned process is seen gone); a router also gets
    FLEET_ROUTER. Shared memory is off for every session (see FLEET_ROUTER)."""
    settings: dict[str, Any] = {
        "mode": opts.mode,
        "scouting/multicast/enabled": opts.multicast_scouting,
        "scouting/gossip/enabled": False,
        "transport/link/tx/lease": opts.lease_ms,
        "transport/link/tx/keep_alive": 4,  # keep-alives per lease (zenoh's default)
        "transport/shared_memory/enabled": False,
    }
    if opts.mode == "router":
        settings.update(FLEET_ROUTER)
        settings.update(MESH_ROUTER)
    if opts.connect or opts.config_file is None:
        settings["connect/endpoints"] = list(opts.connect)
    if opts.listen or opts.config_file is None:
        settings["listen/endpoints"] = list(opts.listen)
    try:
        conf = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
        for key, value in settings.items():
            conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise TransportError(f"bad zenoh configuration: {_short(exc)}") from None
    return conf


def _short(exc: BaseException) -> str:
    """zenoh's error text without its source-location suffixes."""
    return re.sub(r"\s+at /\S+\.rs:\d+\.?", "", str(exc)).strip()


def connect(opts: TransportOptions, stop: threading.Event | None = None) -> zenoh.Session:
    """Open a session, retrying with back-off while the router cannot be reached.

    Logs ``cannot reach router at ...: retrying in Xs`` before each retry and raises
    TransportError after ``opts.open_timeout_s`` (or at once if ``stop`` gets set).
    """
    where = ", ".join(opts.connect) or "(no endpoint)"
    deadline = time.monotonic() + opts.open_timeout_s
    delay = opts.retry_initial_s
    while True:
        try:
            return zenoh.open(make_config(opts))
        except zenoh.ZError as exc:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TransportError(f"cannot reach router at {where}: gave up after "
                                     f"{opts.open_timeout_s:g}s ({_short(exc)})") from None
            wait = min(delay, remaining)
            log.warning("cannot reach router at %s: retrying in %.2gs", where, wait)
            if stop is not None and stop.wait(wait):
                raise TransportError(f"stopped while reaching router at {where}") from None
            if stop is None:
                time.sleep(wait)
            delay = min(max(delay * 2, 0.05), opts.retry_max_s)


@contextlib.contextmanager
def open_session(opts: TransportOptions,
                 stop: threading.Event | None = None) -> Iterator[zenoh.Session]:
    """``with open_session(opts) as session:`` — connect (with retries), close on exit."""
    session = connect(opts, stop)
    try:
        yield session
    finally:
        _close(session)


def _close(session: zenoh.Session) -> None:
    try:
        session.close()
    except zenoh.ZError as exc:
        log.warning("closing the zenoh session failed: %s", _short(exc))


# --------------------------------------------------------------------------- the bus
class _ZenohHandle(Handle):
    """A declared zenoh entity (subscriber, token); close() undeclares it once."""

    def __init__(self, entity: Any) -> None:
        self._entity = entity

    def close(self) -> None:
        entity, self._entity = self._entity, None
        if entity is not None:
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()


class _ZenohPublisher(_ZenohHandle, Publisher):
    def __init__(self, publisher: zenoh.Publisher) -> None:
        super().__init__(publisher)
        self._put = publisher.put

    def put(self, data: bytes) -> None:
        self._put(data)


class _ZenohLatest(_ZenohHandle, Latest):
    def take(self) -> tuple[str, bytes] | None:
        sample = self._entity.try_recv() if self._entity is not None else None
        return None if sample is None else (str(sample.key_expr), sample.payload.to_bytes())


class ZenohBus(Bus):
    """swarm.bus.Bus over one zenoh session. Callbacks run on zenoh's threads."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session

    @property
    def id(self) -> str:
        return str(self.session.zid())

    def publisher(self, key: str, *, reliable: bool = False) -> Publisher:
        extra = {"congestion_control": zenoh.CongestionControl.BLOCK} if reliable else {}
        return _ZenohPublisher(self.session.declare_publisher(key, **extra))

    def put(self, key: str, data: bytes) -> None:
        self.session.put(key, data)

    def subscribe(self, key_expr: str, callback: MessageCallback) -> Handle:
        return _ZenohHandle(self.session.declare_subscriber(
            key_expr, lambda s: callback(str(s.key_expr), s.payload.to_bytes())))

    def latest(self, key: str) -> Latest:
        return _ZenohLatest(self.session.declare_subscriber(key, zenoh.handlers.RingChannel(1)))

    def declare_token(self, key: str) -> Handle:
        return _ZenohHandle(self.session.liveliness().declare_token(key))

    def watch_tokens(self, key_expr: str, callback: TokenCallback) -> Handle:
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
        return _ZenohHandle(self.session.liveliness().declare_subscriber(
            key_expr, on_sample, history=True))

    def query_tokens(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        replies = self.session.liveliness().get(key_expr, timeout=timeout_s)
        return [str(r.ok.key_expr) for r in replies if r.ok is not None]


@contextlib.contextmanager
def open_bus(opts: TransportOptions, stop: threading.Event | None = None) -> Iterator[ZenohBus]:
    """``with open_bus(opts) as bus:`` — a session (with retries) as a Bus, closed on exit."""
    with open_session(opts, stop) as session:
        yield ZenohBus(session)


# --------------------------------------------------------------------------- router
@contextlib.contextmanager
def router_session(listen: Sequence[str] = (DEFAULT_ENDPOINT,), *, lease_ms: int = 2000,
                   config_file: str | None = None,
                   connect: Sequence[str] = ()) -> Iterator[zenoh.Session]:
    """An embedded zenoh router listening on ``listen``, closed on exit. ``connect``: the
    other routers of a mesh (router_config: dialled until they answer, again after a loss)."""
    opts = TransportOptions(connect=tuple(connect), listen=tuple(listen) or (DEFAULT_ENDPOINT,),
                            mode="router", lease_ms=lease_ms, config_file=config_file)
    try:
        session = zenoh.open(make_config(opts))
    except zenoh.ZError as exc:
        text = _short(exc)
        if "Address already in use" in text:
            text = "address already in use (is another router running there?)"
        raise TransportError(f"cannot start router on {', '.join(opts.listen)}: {text}") \
            from None
    try:
        yield session
    finally:
        _close(session)


def run_router(listen: Sequence[str] = (DEFAULT_ENDPOINT,), *, lease_ms: int = 2000,
               config_file: str | None = None, stop: threading.Event | None = None,
               connect: Sequence[str] = ()) -> None:
    """Run a router until ``stop`` is set (or SIGINT/SIGTERM when run from ``main``);
    ``connect``: the other routers of a mesh."""
    stop = stop or threading.Event()
    with router_session(listen, lease_ms=lease_ms, config_file=config_file,
                        connect=connect) as session:
        log.info("router %s listening on %s%s", session.zid(), ", ".join(listen),
                 f", meshed with {', '.join(connect)}" if connect else "")
        while not stop.wait(0.2):
            pass
    log.info("router stopped")


def install_stop_signals(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (call from the main thread)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m swarm.transport [--listen EP ...]``: run an embedded router."""
    parser = argparse.ArgumentParser(prog="swarm router", description="Run a zenoh router.")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help=f"endpoint(s) to listen on (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="the other routers of a mesh (repeat, or comma-separate): each is "
                             "dialled until it answers and again after it is lost")
    parser.add_argument("--lease-ms", type=int, default=2000)
    parser.add_argument("--zenoh-config", metavar="FILE")
    ns = parser.parse_args(argv)
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    stop = threading.Event()
    install_stop_signals(stop)
    os.environ.setdefault("ZENOH_RUNTIME", ROUTER_RUNTIME)  # before zenoh builds its runtime
    try:
        run_router(_endpoint_list(ns.listen) or (DEFAULT_ENDPOINT,), lease_ms=ns.lease_ms,
                   config_file=ns.zenoh_config, stop=stop, connect=_endpoint_list(ns.connect))
    except (TransportError, ValueError) as exc:
        log.error("%s", exc)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
