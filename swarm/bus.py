"""The bus every node talks to, and its in-process implementation (DESIGN §2).

A node publishes bytes on a key, subscribes to a key expression, takes the newest sample of
one key (a one-slot ring), declares liveliness tokens and watches them. Two
implementations: ``swarm.transport.ZenohBus`` (one zenoh session; ``swarm up`` and the role
processes) and ``LocalBus`` below (one process; ``swarm sim``). Both carry the same keys
(swarm.protocol) and the same encoded bytes, so a node cannot tell them apart.

LocalBus delivers in a deterministic order: a put is queued, and ``drain()`` hands the
queued messages, first in first out, to every matching subscriber in the order the
subscribers were declared. Subscriptions are filed by their key expression (a concrete key,
``prefix/*``, or anything else, matched one by one) and which match a key is kept per key:
matching every message against every subscription was ~2.5 s a step at 1000 agents. A callback may put again (its messages join the queue's end);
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


def _index_of(key_expr: str) -> tuple[str, str]:
    """How LocalBus files a key expression: ("key", K) for a concrete key, ("parent", P) for
    ``P/*`` (one chunk under a concrete prefix: the run's liveliness and per-agent fan-ins),
    ("scan", "") for any other (``**``, a ``*`` inside), matched key by key."""
    head, _, last = key_expr.rpartition("/")
    if "*" not in key_expr:
        return "key", key_expr
    if last == "*" and "*" not in head:
        return "parent", head
    return "scan", ""


class _Index:
    """Key expressions by id, looked up by concrete key: the ids of those that match it, in
    declaration order (ids only grow)."""

    def __init__(self) -> None:
        self.exprs: dict[int, str] = {}
        self._by: dict[tuple[str, str], list[int]] = collections.defaultdict(list)
        self._scan: list[int] = []

    def add(self, item_id: int, key_expr: str) -> None:
        self.exprs[item_id] = key_expr
        kind, name = _index_of(key_expr)
        (self._scan if kind == "scan" else self._by[(kind, name)]).append(item_id)

    def remove(self, item_id: int) -> bool:
        key_expr = self.exprs.pop(item_id, None)
        if key_expr is None:
            return False
        kind, name = _index_of(key_expr)
        (self._scan if kind == "scan" else self._by[(kind, name)]).remove(item_id)
        return True

    def matching(self, key: str) -> list[int]:
        ids = self._by.get(("key", key), []) + self._by.get(("parent", key.rpartition("/")[0]), [])
        ids += [i for i in self._scan if key_matches(self.exprs[i], key)]
        return sorted(ids)


class LocalBus(Bus):
    """The in-process bus: same keys, same bytes, deterministic delivery (see the module)."""

    def __init__(self) -> None:
        self._queue: collections.deque[tuple[str, bytes]] = collections.deque()
        self._subs: dict[int, MessageCallback] = {}
        self._sub_index = _Index()
        self._routes: dict[str, list[int]] = {}  # key -> the subscriptions matching it (a cache)
        self._tokens: collections.Counter[str] = collections.Counter()
        self._token_parents: dict[str, set[str]] = collections.defaultdict(set)
        self._watchers: dict[int, TokenCallback] = {}
        self._watch_index = _Index()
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
        self._subs[sub_id] = callback
        self._sub_index.add(sub_id, key_expr)
        self._routes.clear()  # worked out again per key (subscriptions come before traffic)
        return _Closer(lambda: self._unsubscribe(sub_id))

    def _unsubscribe(self, sub_id: int) -> None:
        if self._sub_index.remove(sub_id):
            del self._subs[sub_id]
            self._routes.clear()

    def latest(self, key: str) -> Latest:
        return _LocalLatest(self, key)

    def pending(self) -> int:
        return len(self._queue)

    def drain(self) -> int:
        """Deliver every queued message (and those the callbacks put meanwhile); how many."""
        count = 0
        while self._queue:
            key, data = self._queue.popleft()
            route = self._routes.get(key)
            if route is None:
                route = self._routes[key] = self._sub_index.matching(key)
            # the subscribers as they are now: one declared by a callback below gets the next
            # message, one closed by a callback still gets this one
            for callback in [self._subs[i] for i in route]:
                callback(key, data)
            count += 1
        self.delivered += count
        return count

    # -- liveliness --------------------------------------------------------------------
    def declare_token(self, key: str) -> Handle:
        self._tokens[key] += 1
        if self._tokens[key] == 1:
            self._token_parents[key.rpartition("/")[0]].add(key)
            self._notify(key, True)
        return _Closer(lambda: self._drop_token(key))

    def _drop_token(self, key: str) -> None:
        self._tokens[key] -= 1
        if self._tokens[key] == 0:
            del self._tokens[key]
            self._token_parents[key.rpartition("/")[0]].discard(key)
            self._notify(key, False)

    def _notify(self, key: str, alive: bool) -> None:
        for callback in [self._watchers[i] for i in self._watch_index.matching(key)]:
            callback(key, alive)

    def watch_tokens(self, key_expr: str, callback: TokenCallback) -> Handle:
        watch_id = next(self._ids)
        self._watchers[watch_id] = callback
        self._watch_index.add(watch_id, key_expr)
        for key in self.query_tokens(key_expr):
            callback(key, True)
        return _Closer(lambda: self._unwatch(watch_id))

    def _unwatch(self, watch_id: int) -> None:
        if self._watch_index.remove(watch_id):
            del self._watchers[watch_id]

    def query_tokens(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        kind, name = _index_of(key_expr)
        if kind == "key":
            return [name] if name in self._tokens else []
        if kind == "parent":
            return sorted(self._token_parents.get(name, ()))
        return sorted(k for k in self._tokens if key_matches(key_expr, k))


def close_all(handles: Iterable[Handle]) -> None:
    """Close every handle (subscriptions before the state they feed goes away)."""
    for handle in handles:
        handle.close()
