"""The bus every node talks to, and its in-process implementation (DESIGN §2).

A node publishes bytes on a key, subscribes to a key expression, takes the newest sample of
one key (a one-slot ring), declares liveliness tokens and watches them. Two
implementations: ``swarm.transport.ZenohBus`` (one zenoh session; ``swarm up`` and the role
processes) and ``LocalBus`` below (one process; ``swarm sim``). Both carry the same keys
(swarm.protocol) and the same encoded bytes, so a node cannot tell them apart.

LocalBus delivers in a deterministic order: a put is queued, and ``drain()`` hands the
queued messages, first in first out, to every matching subscriber in the order the
subscribers were declared. A callback may put again (its messages join the queue's end);
nothing is delivered from inside ``put``, so no callback ever runs inside another.
Liveliness changes reach their watchers at once (membership is state, not traffic).

Pure: the standard library only, no zenoh.
"""

from __future__ import annotations

import abc
import collections
import itertools
from typing import Callable, Iterable

class TransportError(RuntimeError):
    """The bus cannot be used: no router, a port in use, a bad zenoh configuration."""


class DuplicateIdError(TransportError):
    """An id another live process already holds; ``rank`` orders the losers of a tie."""

    def __init__(self, message: str, rank: int = 0) -> None:
        super().__init__(message)
        self.rank = rank


MessageCallback = Callable[[str, bytes], None]  # (key, payload)
TokenCallback = Callable[[str, bool], None]  # (token key, alive)


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh-style match of one concrete key against ``pattern`` (``*`` / ``**`` chunks)."""
    return _chunks_match(pattern.split("/"), key.split("/"))


def _chunks_match(pattern: list[str], key: list[str]) -> bool:
    if not pattern:
        return not key
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_chunks_match(rest, key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    return (head == "*" or head == key[0]) and _chunks_match(rest, key[1:])


class Handle(abc.ABC):
    """A declared subscription, token or publisher: ``close()`` undeclares it (idempotent)."""

    @abc.abstractmethod
    def close(self) -> None: ...


class Publisher(Handle):
    @abc.abstractmethod
    def put(self, data: bytes) -> None: ...


class Latest(Handle):
    """The newest sample of one key since the last ``take()`` (older ones are overwritten)."""

    @abc.abstractmethod
    def take(self) -> tuple[str, bytes] | None: ...


class Bus(abc.ABC):
    """What a node needs of the bus. Keys come from swarm.protocol."""

    @property
    @abc.abstractmethod
    def id(self) -> str:
        """This bus endpoint's unique id (a zenoh session id), for id claims."""

    @abc.abstractmethod
    def publisher(self, key: str, *, reliable: bool = False) -> Publisher:
        """A publisher on ``key``; ``reliable`` blocks rather than drops under congestion."""

    @abc.abstractmethod
    def put(self, key: str, data: bytes) -> None:
        """One message on ``key`` without declaring a publisher."""

    @abc.abstractmethod
    def subscribe(self, key_expr: str, callback: MessageCallback) -> Handle:
        """``callback(key, payload)`` for every message on a key matching ``key_expr``."""

    @abc.abstractmethod
    def latest(self, key: str) -> Latest:
        """A one-slot ring on ``key`` (realtime inputs: drained at the tick)."""

    @abc.abstractmethod
    def declare_token(self, key: str) -> Handle:
        """A liveliness token; it vanishes when closed or when this endpoint dies."""

    @abc.abstractmethod
    def watch_tokens(self, key_expr: str, callback: TokenCallback) -> Handle:
        """``callback(key, alive)`` for the tokens present now (history) and every change."""

    @abc.abstractmethod
    def query_tokens(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        """The keys of the tokens matching ``key_expr`` present now."""


# --------------------------------------------------------------------------- in process
class _Closer(Handle):
    def __init__(self, on_close: Callable[[], None]) -> None:
        self._on_close: Callable[[], None] | None = on_close

    def close(self) -> None:
        if self._on_close is not None:
            self._on_close()
            self._on_close = None


class _LocalPublisher(Publisher):
    def __init__(self, bus: LocalBus, key: str) -> None:
        self._bus, self._key = bus, key

    def put(self, data: bytes) -> None:
        self._bus.put(self._key, data)

    def close(self) -> None:
        pass


class _LocalLatest(Latest):
    def __init__(self, bus: LocalBus, key: str) -> None:
        self._sample: tuple[str, bytes] | None = None
        self._handle = bus.subscribe(key, self._keep)

    def _keep(self, key: str, data: bytes) -> None:
        self._sample = (key, data)

    def take(self) -> tuple[str, bytes] | None:
        sample, self._sample = self._sample, None
        return sample

    def close(self) -> None:
        self._handle.close()


class LocalBus(Bus):
    """The in-process bus: same keys, same bytes, deterministic delivery (see the module)."""

    def __init__(self) -> None:
        self._queue: collections.deque[tuple[str, bytes]] = collections.deque()
        self._subs: dict[int, tuple[str, MessageCallback]] = {}
        self._tokens: collections.Counter[str] = collections.Counter()
        self._watchers: dict[int, tuple[str, TokenCallback]] = {}
        self._ids = itertools.count()
        self.delivered = 0

    @property
    def id(self) -> str:
        return "local"

    def publisher(self, key: str, *, reliable: bool = False) -> Publisher:
        return _LocalPublisher(self, key)

    def put(self, key: str, data: bytes) -> None:
        self._queue.append((key, bytes(data)))

    def subscribe(self, key_expr: str, callback: MessageCallback) -> Handle:
        sub_id = next(self._ids)
        self._subs[sub_id] = (key_expr, callback)
        return _Closer(lambda: self._subs.pop(sub_id, None))

    def latest(self, key: str) -> Latest:
        return _LocalLatest(self, key)

    def pending(self) -> int:
        return len(self._queue)

    def drain(self) -> int:
        """Deliver every queued message (and those the callbacks put meanwhile); how many."""
        count = 0
        while self._queue:
            key, data = self._queue.popleft()
            for key_expr, callback in list(self._subs.values()):
                if key_matches(key_expr, key):
                    callback(key, data)
            count += 1
        self.delivered += count
        return count

    # -- liveliness --------------------------------------------------------------------
    def declare_token(self, key: str) -> Handle:
        self._tokens[key] += 1
        if self._tokens[key] == 1:
            self._notify(key, True)
        return _Closer(lambda: self._drop_token(key))

    def _drop_token(self, key: str) -> None:
        self._tokens[key] -= 1
        if self._tokens[key] == 0:
            del self._tokens[key]
            self._notify(key, False)

    def _notify(self, key: str, alive: bool) -> None:
        for key_expr, callback in list(self._watchers.values()):
            if key_matches(key_expr, key):
                callback(key, alive)

    def watch_tokens(self, key_expr: str, callback: TokenCallback) -> Handle:
        watch_id = next(self._ids)
        self._watchers[watch_id] = (key_expr, callback)
        for key in self.query_tokens(key_expr):
            callback(key, True)
        return _Closer(lambda: self._watchers.pop(watch_id, None))

    def query_tokens(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        return sorted(k for k in self._tokens if key_matches(key_expr, k))


def close_all(handles: Iterable[Handle]) -> None:
    """Close every handle (subscriptions before the state they feed goes away)."""
    for handle in handles:
        handle.close()
