"""The only shared zenoh code: configuration from flags, sessions, the router, liveliness.

Topology (DESIGN §2): one router and every other process a client with explicit
``tcp/HOST:PORT`` endpoints; multicast and gossip scouting off. Membership is by liveliness
tokens ``swarm/{run}/alive/{role}/{id}``: a SIGKILLed process's token vanishes as soon as the
router sees its TCP link close, a hung one's after the lease (``lease_ms``, default 2 s).

No session is opened at import time. ``python -m swarm.transport --listen tcp/HOST:PORT``
runs an embedded router (zenoh's router mode from the Python package; no zenohd needed).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import re
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterator, Sequence

import zenoh

from swarm import protocol

log = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MODES = ("client", "peer", "router")
_ENDPOINT = re.compile(r"[a-z0-9-]+/\S+")


class TransportError(RuntimeError):
    """The bus cannot be used: no router, a port in use, a bad zenoh configuration."""


class DuplicateIdError(TransportError):
    """An id another live process already holds; ``rank`` orders the losers of a tie."""

    def __init__(self, message: str, rank: int = 0) -> None:
        super().__init__(message)
        self.rank = rank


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
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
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
    group.add_argument("--zenoh-mode", dest="zenoh_mode", choices=MODES,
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


def make_config(opts: TransportOptions) -> zenoh.Config:
    """A zenoh.Config: explicit endpoints, scouting off, the lease from the options."""
    settings: dict[str, Any] = {
        "mode": opts.mode,
        "scouting/multicast/enabled": opts.multicast_scouting,
        "scouting/gossip/enabled": False,
        "transport/link/tx/lease": opts.lease_ms,
        "transport/link/tx/keep_alive": 4,  # keep-alives per lease (zenoh's default)
    }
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


# --------------------------------------------------------------------------- router
@contextlib.contextmanager
def router_session(listen: Sequence[str] = (DEFAULT_ENDPOINT,), *, lease_ms: int = 2000,
                   config_file: str | None = None) -> Iterator[zenoh.Session]:
    """An embedded zenoh router listening on ``listen``, closed on exit."""
    opts = TransportOptions(connect=(), listen=tuple(listen) or (DEFAULT_ENDPOINT,),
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
               config_file: str | None = None, stop: threading.Event | None = None) -> None:
    """Run a router until ``stop`` is set (or SIGINT/SIGTERM when run from ``main``)."""
    stop = stop or threading.Event()
    with router_session(listen, lease_ms=lease_ms, config_file=config_file) as session:
        log.info("router %s listening on %s", session.zid(), ", ".join(listen))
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
    parser.add_argument("--lease-ms", type=int, default=2000)
    parser.add_argument("--zenoh-config", metavar="FILE")
    ns = parser.parse_args(argv)
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    stop = threading.Event()
    install_stop_signals(stop)
    try:
        run_router(_endpoint_list(ns.listen) or (DEFAULT_ENDPOINT,), lease_ms=ns.lease_ms,
                   config_file=ns.zenoh_config, stop=stop)
    except (TransportError, ValueError) as exc:
        log.error("%s", exc)
        return 1
    return 0


# --------------------------------------------------------------------------- liveliness
def _member_of(key: str) -> int | str:
    last = key.rsplit("/", 1)[-1]
    return int(last) if last.isascii() and last.isdigit() else last


def declare_alive(session: zenoh.Session, run: str, role: str,
                  member_id: int | str) -> zenoh.LivelinessToken:
    """Declare ``swarm/{run}/alive/{role}/{id}``; undeclare (or close the session) to leave."""
    return session.liveliness().declare_token(protocol.alive_key(run, role, member_id))


def _query_keys(session: zenoh.Session, key_expr: str, timeout_s: float) -> list[str]:
    replies = session.liveliness().get(key_expr, timeout=timeout_s)
    return [str(r.ok.key_expr) for r in replies if r.ok is not None]


def alive_members(session: zenoh.Session, run: str, role: str,
                  timeout_s: float = 1.0) -> set[int | str]:
    """The ids of ``role`` whose liveliness token is present now (a liveliness query)."""
    return {_member_of(k) for k in _query_keys(session, protocol.alive_prefix(run, role),
                                                timeout_s)}


class AliveWatcher:
    """Tracks which ids of ``role`` are alive (liveliness subscriber with history).

    ``on_alive(id)`` / ``on_gone(id)`` run on a zenoh thread; keep them short.
    """

    def __init__(self, session: zenoh.Session, run: str, role: str,
                 on_alive: Callable[[int | str], None] | None = None,
                 on_gone: Callable[[int | str], None] | None = None) -> None:
        self._cond = threading.Condition()
        self._alive: set[int | str] = set()
        self._on_alive, self._on_gone = on_alive, on_gone
        self._sub = session.liveliness().declare_subscriber(
            protocol.alive_prefix(run, role), self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        member = _member_of(str(sample.key_expr))
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._cond:
            changed = (member in self._alive) != alive
            (self._alive.add if alive else self._alive.discard)(member)
            self._cond.notify_all()
        callback = self._on_alive if alive else self._on_gone
        if changed and callback is not None:
            try:
                callback(member)
            except Exception:  # noqa: BLE001 - never let a callback kill zenoh's thread
                log.exception("liveliness callback for %r failed", member)

    def alive(self) -> frozenset[int | str]:
        with self._cond:
            return frozenset(self._alive)

    def wait_for(self, predicate: Callable[[frozenset], bool], timeout_s: float) -> bool:
        """Block until ``predicate(alive set)`` holds; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(frozenset(self._alive)), timeout_s)

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._sub.undeclare()

    def __enter__(self) -> AliveWatcher:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- id claims
# Race: two processes asking for the same id at once both see it free. Each therefore
# declares a claim token swarm/{run}/claim/{role}/{id}/{t_ns}-{zid}, waits ``settle_s``
# (longer than a token takes to reach the router and back), and lists the claims on that
# id: the earliest (t_ns, zid) wins, everyone else withdraws. A claimant that declared after
# the winner's check finds the winner's earlier claim, so two winners need clock skew larger
# than settle_s. The winner keeps its claim and declares alive/{role}/{id}.


@dataclasses.dataclass
class IdClaim:
    """A won id; holds the claim and alive tokens until closed (or the session ends)."""

    member_id: int | str
    tokens: tuple[zenoh.LivelinessToken, ...]

    def close(self) -> None:
        for token in self.tokens:
            with contextlib.suppress(zenoh.ZError):
                token.undeclare()

    def __enter__(self) -> IdClaim:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _stamp_order(key: str) -> tuple[int, str]:
    t_ns, _, zid = key.rsplit("/", 1)[-1].partition("-")
    return (int(t_ns) if t_ns.isdigit() else 0, zid)


def claim_id(session: zenoh.Session, run: str, role: str, member_id: int | str,
             *, settle_s: float = 0.25, timeout_s: float = 1.0) -> IdClaim:
    """Take ``member_id`` for ``role`` or raise DuplicateIdError if another process holds it."""
    stamp = f"{time.time_ns()}-{session.zid()}"
    mine = protocol.claim_key(run, role, member_id, stamp)
    token = session.liveliness().declare_token(mine)
    time.sleep(settle_s)
    claims = sorted(_query_keys(session, mine.rsplit("/", 1)[0] + "/*", timeout_s),
                    key=_stamp_order)
    holders = alive_members_of(session, run, role, member_id, timeout_s)
    if holders or (claims and claims[0] != mine):
        token.undeclare()
        rank = claims.index(mine) if mine in claims else len(claims)
        raise DuplicateIdError(f"{role} id {member_id} is already taken in run {run!r} "
                               "(another live process holds it)", rank=rank)
    return IdClaim(member_id, (token, declare_alive(session, run, role, member_id)))


def alive_members_of(session: zenoh.Session, run: str, role: str, member_id: int | str,
                     timeout_s: float = 1.0) -> list[str]:
    """The alive tokens present for exactly this id (empty if it is free)."""
    return _query_keys(session, protocol.alive_key(run, role, member_id), timeout_s)


def _held_agent_ids(session: zenoh.Session, run: str) -> set[int | str]:
    """Agent ids alive now or being claimed now."""
    held = alive_members(session, run, "agent")
    held |= {_member_of(k.rsplit("/", 1)[0])
             for k in _query_keys(session, protocol.claim_prefix(run, "agent"), 1.0)}
    return held


def claim_agent_id(session: zenoh.Session, run: str, *, settle_s: float = 0.25,
                   attempts: int = 50) -> IdClaim:
    """``--id auto``: take the lowest agent id that no live process holds or claims."""
    rank = 0
    for _ in range(attempts):
        taken = _held_agent_ids(session, run)
        free = (i for i in range(1 << 31) if i not in taken)
        candidate = next(i for n, i in enumerate(free) if n >= max(rank - 1, 0))
        try:
            won = claim_id(session, run, "agent", candidate, settle_s=settle_s)
        except DuplicateIdError as exc:
            rank = exc.rank  # losers of one tie spread over the next free ids
            continue
        # Spreading over the next ids can overshoot when views differ (two losers skip
        # past the same free id); a winner that sees a lower id still free gives its id
        # back and tries again, so --id auto fills 0..n-1 without gaps.
        held = _held_agent_ids(session, run)
        if all(i in held for i in range(candidate)):
            return won
        won.close()
        rank = 0
    raise TransportError(f"could not claim an agent id in run {run!r} after {attempts} tries")


if __name__ == "__main__":
    sys.exit(main())
