"""Membership over liveliness tokens ``swarm/{run}/alive/{role}/{id}``: declaring one,
listing and watching who is alive, and claiming an id (``--id N`` or ``--id auto``) without
two processes taking the same one. Works on any swarm.bus.Bus (zenoh's liveliness through
swarm.transport.ZenohBus, or the in-process bus); a bare zenoh session is wrapped.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import Any, Callable

from swarm import protocol
from swarm.bus import Bus, DuplicateIdError, Handle, TransportError

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- liveliness
def as_bus(bus_or_session: Any) -> Bus:
    """A Bus as it is; a bare zenoh session (older callers) wrapped in a ZenohBus."""
    if isinstance(bus_or_session, Bus):
        return bus_or_session
    from swarm.transport import ZenohBus  # only then: membership itself needs no zenoh

    return ZenohBus(bus_or_session)


def member_of(key: str) -> int | str:
    """The member id a liveliness key ends in: an int for digits, else the name."""
    last = key.rsplit("/", 1)[-1]
    return int(last) if last.isascii() and last.isdigit() else last


_member_of = member_of


def declare_alive(bus: Any, run: str, role: str, member_id: int | str) -> Handle:
    """Declare ``swarm/{run}/alive/{role}/{id}``; close it (or end the session) to leave."""
    return as_bus(bus).declare_token(protocol.alive_key(run, role, member_id))


def _query_keys(bus: Any, key_expr: str, timeout_s: float) -> list[str]:
    return as_bus(bus).query_tokens(key_expr, timeout_s)


def alive_members(session: Any, run: str, role: str,
                  timeout_s: float = 1.0) -> set[int | str]:
    """The ids of ``role`` whose liveliness token is present now (a liveliness query)."""
    return {_member_of(k) for k in _query_keys(session, protocol.alive_prefix(run, role),
                                                timeout_s)}


class AliveWatcher:
    """Tracks which ids of ``role`` are alive (liveliness subscriber with history).

    ``on_alive(id)`` / ``on_gone(id)`` run on the bus's thread; keep them short.
    """

    def __init__(self, bus: Any, run: str, role: str,
                 on_alive: Callable[[int | str], None] | None = None,
                 on_gone: Callable[[int | str], None] | None = None) -> None:
        self._cond = threading.Condition()
        self._alive: set[int | str] = set()
        self._on_alive, self._on_gone = on_alive, on_gone
        self._sub = as_bus(bus).watch_tokens(protocol.alive_prefix(run, role), self._on_token)

    def _on_token(self, key: str, alive: bool) -> None:
        member = _member_of(key)
        with self._cond:
            changed = (member in self._alive) != alive
            (self._alive.add if alive else self._alive.discard)(member)
            self._cond.notify_all()
        callback = self._on_alive if alive else self._on_gone
        if changed and callback is not None:
            try:
                callback(member)
            except Exception:  # noqa: BLE001 - never let a callback kill the bus thread
                log.exception("liveliness callback for %r failed", member)

    def alive(self) -> frozenset[int | str]:
        with self._cond:
            return frozenset(self._alive)

    def wait_for(self, predicate: Callable[[frozenset], bool], timeout_s: float) -> bool:
        """Block until ``predicate(alive set)`` holds; False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(frozenset(self._alive)), timeout_s)

    def close(self) -> None:
        self._sub.close()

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
    tokens: tuple[Handle, ...]
    claim: str = ""  # this claim's token key (its stamp orders it among the id's claims)

    def still_first(self, session: Any, timeout_s: float = 1.0) -> bool:
        """Is this claim still the earliest of the id's claims alive now? A claimant whose
        settle was shorter than a token's way to it (a loaded machine) can win beside an
        earlier one; asked again a moment later, the later of the two sees the earlier."""
        if not self.claim:
            return True
        session = as_bus(session)
        claims = sorted(_query_with(session, self.claim.rsplit("/", 1)[0] + "/*", self.claim, timeout_s),
                        key=_stamp_order)
        return not claims or claims[0] == self.claim or self.claim not in claims

    def close(self) -> None:
        for token in self.tokens:
            token.close()

    def __enter__(self) -> IdClaim:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _stamp_order(key: str) -> tuple[int, str]:
    t_ns, _, zid = key.rsplit("/", 1)[-1].partition("-")
    return (int(t_ns) if t_ns.isdigit() else 0, zid)


def claim_id(session: Any, run: str, role: str, member_id: int | str,
             *, settle_s: float = 0.25, timeout_s: float = 1.0) -> IdClaim:
    """Take ``member_id`` for ``role`` or raise DuplicateIdError if another process holds it."""
    session = as_bus(session)
    stamp = f"{time.time_ns()}-{session.id}"
    mine = protocol.claim_key(run, role, member_id, stamp)
    token = session.declare_token(mine)
    time.sleep(settle_s)
    claims = sorted(_query_with(session, mine.rsplit("/", 1)[0] + "/*", mine, timeout_s),
                    key=_stamp_order)
    holders = alive_members_of(session, run, role, member_id, timeout_s)
    if holders or (claims and claims[0] != mine):
        token.close()
        rank = claims.index(mine) if mine in claims else len(claims)
        raise DuplicateIdError(f"{role} id {member_id} is already taken in run {run!r} "
                               "(another live process holds it)", rank=rank)
    return IdClaim(member_id, (token, declare_alive(session, run, role, member_id)), mine)


QUERY_TRIES, QUERY_RETRY_S = 10, 0.002


def _query_with(session: Bus, key_expr: str, must: str, timeout_s: float) -> list[str]:
    """The tokens matching ``key_expr``, asked again (up to QUERY_TRIES times, 2 ms apart)
    while the answer lacks ``must``, a token this session holds: zenoh 1.10.2's liveliness
    query now and then answers with nothing at all (coordinator.leader, CHECK_TRIES)."""
    keys: list[str] = []
    for attempt in range(QUERY_TRIES):
        if attempt:
            time.sleep(QUERY_RETRY_S)
        keys = _query_keys(session, key_expr, timeout_s)
        if must in keys:
            break
    return keys


def alive_members_of(session: Any, run: str, role: str, member_id: int | str,
                     timeout_s: float = 1.0) -> list[str]:
    """The alive tokens present for exactly this id (empty if it is free)."""
    return _query_keys(session, protocol.alive_key(run, role, member_id), timeout_s)


def _held_agent_ids(session: Any, run: str) -> set[int | str]:
    """Agent ids alive now or being claimed now."""
    held = alive_members(session, run, "agent")
    held |= {_member_of(k.rsplit("/", 1)[0])
             for k in _query_keys(session, protocol.claim_prefix(run, "agent"), 1.0)}
    return held


def claim_agent_id(session: Any, run: str, *, settle_s: float = 0.25,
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
