"""Leadership among a run's coordinators (issue #17): one leader plans and publishes, hot
standbys (``swarm coordinator --standby``) watch it and take over when it is lost.

The leader holds the liveliness token ``swarm/{run}/alive/coordinator/leader-{epoch}``,
won with swarm.membership.claim_id on the one election id ``leader`` whatever the epoch (the
id claim's rule: of claims made at once the earliest stamp wins, and a held token refuses
every later claim; so two coordinators that start at once, or two standbys that saw
different epochs, cannot both win, as they could when each epoch was its own id). A winner
asks again right after (membership.IdClaim.still_first): under load a token can take longer
than the settle time to arrive, and the later claimant then sees the earlier one and steps
back. The first leader of a run has epoch 1; a standby that sees no leader token left claims
the next epoch. A token
vanishes when its process dies (at once: the router sees the TCP link close) or hangs (after
the zenoh lease, 2 s by default), so that is how fast a loss is seen.

Fencing, so that two coordinators never publish waypoints for the same step:

- before each step's waypoints go out, the leader checks ``Leadership.still_leader``: it
  steps down (publishes nothing, exit status 3) if its process was frozen for STALL_S or
  longer (its heartbeat thread's gaps: past half the lease the router may have dropped its
  session and a standby taken over; a zombie, SIGSTOPped past its lease and SIGCONTed, is
  caught here before its first put), or if a later epoch's token is there (its leader watch,
  and a liveliness query through the router, ~0.1-3 ms on loopback: what a leader cut off by
  a partition sees once the link is back). A leader waiting for a step leaves as soon as its
  watch shows a later epoch. (A missing own token in the query's answer is not taken as a
  loss: zenoh 1.10.2's liveliness query now and then answers with nothing; CHECK_TRIES.)
- what a freeze between that check and the puts of the same step could still send is a
  step the new leader has planned (the same plan, in lockstep) or reported as partial: an
  agent keeps the first waypoint of a step and never takes an older step, the world-sim the
  first report of a step, and it drops reports of an older epoch than it has seen
  (``stale_epoch``). Waypoints carry no epoch (the fan-out and the agents stay as they are).
  The world-sim marks the highest epoch it has seen with a token
  (protocol.run_epoch_key), and a coordinator claims the epoch above it, so a coordinator
  restarted after its leader and standbys are all gone is not fenced out.

What the standby does with the step its leader died in (coordinator.node.CoordinatorNode):
in lockstep it has planned every step itself from the same inputs (shadow planning: the
planner keeps state between steps, so only a standby that ran every step plans as the
leader would), and publishes its own plan of the first step without a report, identical
to the leader's (waypoints an agent already has are dropped as stale, the log keeps one
copy of equal bytes), so the run still equals ``swarm sim``. In realtime it does not plan
in the shadow; it learns the leader's waypoints from its reports, and a step the leader
published only partly (waypoints seen on the agents' keys, no report) gets a report of
what went out (status ``failover:partial``); the new leader plans from the next step.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

from swarm import membership
from swarm import protocol as P
from swarm.bus import Bus, DuplicateIdError, TransportError

log = logging.getLogger(__name__)
ROLE = "coordinator"
_LEADER = "leader-"
ELECTION = "leader"  # the id every leadership claim is made on (alive/coordinator/leader)
# The claim's settle time: longer than a token takes to reach the router and come back
# (~1 ms on one host), short enough for a realtime takeover within 2 dt at dt = 0.1 s.
LEADER_SETTLE_S = 0.05
# At a run's start nothing waits on the election (the team wait follows): a longer settle
# there, so that a loaded machine's slow tokens still meet (seen with 0.05 s: two winners in
# 1 run of 4 with the two cores 2.5x oversubscribed).
START_SETTLE_S = 0.25
CHECK_TIMEOUT_S = 0.5  # the leader's check before a step's publish: the query's timeout
# zenoh 1.10.2's liveliness query, on a session that also watches the same keys, now and
# then answers with nothing at all, not even the session's own token (measured: 29 of 5,000
# back-to-back queries, up to 8 in a row; in the coordinator process 10 in a row 2 ms apart
# once in 8 runs): an empty answer is asked again, and the absence of this leader's own token
# is never taken as a loss.
CHECK_TRIES = 10
RETRY_S = 0.002
TICK_S = 0.05  # the leader's heartbeat thread
STALL_S = 1.0  # a leader frozen this long steps down (the process: min(this, lease / 2))


class NotLeader(TransportError):
    """This coordinator does not (or no longer) lead the run; exit status 3."""


def leader_member(epoch: int) -> str:
    """The member id of epoch ``epoch``'s leader token: ``leader-{epoch}``."""
    return f"{_LEADER}{int(epoch)}"


def epoch_of(member: int | str) -> int | None:
    """The epoch of a leader token's member id, None for any other coordinator token."""
    if not isinstance(member, str) or not member.startswith(_LEADER):
        return None
    digits = member[len(_LEADER):]
    return int(digits) if digits.isascii() and digits.isdigit() else None


class LeaderWatch:
    """The run's leader tokens, watched with history: the epochs alive now, the highest
    epoch seen, and when the last leader token vanished; ``on_change()`` after every change
    (on the bus's thread)."""

    def __init__(self, bus: Bus, run: str, on_change: Callable[[], None] | None = None) -> None:
        self._lock = threading.Lock()
        self._on_change = on_change
        self._alive: set[int] = set()
        self.max_epoch = 0
        self.lost_at: float | None = None  # time.monotonic() when no leader token was left
        self._watcher = membership.AliveWatcher(bus, run, ROLE, on_alive=self._on_alive,
                                                on_gone=self._on_gone)

    def _on_alive(self, member: int | str) -> None:
        epoch = epoch_of(member)
        if epoch is None:
            return
        with self._lock:
            self._alive.add(epoch)
            self.max_epoch = max(self.max_epoch, epoch)
            self.lost_at = None
        self._changed()

    def _on_gone(self, member: int | str) -> None:
        epoch = epoch_of(member)
        if epoch is None:
            return
        with self._lock:
            self._alive.discard(epoch)
            if not self._alive:
                self.lost_at = time.monotonic()
                log.warning("the leader (epoch %d) is gone", epoch)
        self._changed()

    def _changed(self) -> None:
        if self._on_change is not None:
            self._on_change()

    def saw_epoch(self, epoch: int) -> None:
        """An epoch seen elsewhere (a report): the next claim goes above it."""
        with self._lock:
            self.max_epoch = max(self.max_epoch, epoch)

    def leader_alive(self) -> bool:
        with self._lock:
            return bool(self._alive)

    def close(self) -> None:
        self._watcher.close()


class Leadership:
    """The leader token of one epoch, held by this coordinator until closed, and what tells
    the leader it may have lost it (``still_leader``)."""

    def __init__(self, bus: Bus, run: str, epoch: int, claim: membership.IdClaim,
                 watch: LeaderWatch | None = None, stall_s: float = STALL_S) -> None:
        self.bus, self.run, self.epoch, self.claim, self.watch = bus, run, epoch, claim, watch
        self._token = membership.declare_alive(bus, run, ROLE, leader_member(epoch))
        self.stall_s = stall_s  # frozen this long: step down (about half the zenoh lease)
        self.stalled_s = 0.0  # the longest the process was seen frozen (heartbeat gaps)
        self._last_tick = time.monotonic()
        self._closed = threading.Event()
        self._ticker = threading.Thread(target=self._tick, name="leader-heartbeat", daemon=True)
        self._ticker.start()

    def _tick(self) -> None:
        """Every TICK_S: a gap much longer than that is a frozen process (SIGSTOP, a VM
        pause), seen by its own threads only once it runs again."""
        while not self._closed.wait(TICK_S):
            now = time.monotonic()
            self.stalled_s = max(self.stalled_s, now - self._last_tick - TICK_S)
            self._last_tick = now

    def frozen_s(self) -> float:
        """How long this process was frozen at most while leading (including a freeze that
        the heartbeat thread has not woken from yet)."""
        return max(self.stalled_s, time.monotonic() - self._last_tick - TICK_S)

    def still_leader(self, timeout_s: float = CHECK_TIMEOUT_S) -> bool:
        """Is this still the run's leader? No if the process was frozen for STALL_S or more
        (past most of the zenoh lease, 2 s: the router may have dropped its session and a
        standby taken over; a frozen process cannot know, so it steps down), or if a later
        epoch's token is there (the leader watch, or a liveliness query through the router,
        ~0.1-3 ms on loopback, which also answers after a partition healed)."""
        frozen = self.frozen_s()
        if frozen >= self.stall_s:
            log.warning("leader of epoch %d: this process was frozen for %.1f s (lease: a standby may "
                        "have taken over)", self.epoch, frozen)
            return False
        if self.watch is not None and self.watch.max_epoch > self.epoch:
            return False
        later = [e for e in leader_epochs(self.bus, self.run, timeout_s) if e > self.epoch]
        if later:
            log.warning("leader check of epoch %d: epoch %d leads the run", self.epoch, max(later))
        return not later

    def close(self) -> None:
        self._closed.set()
        self._token.close()
        self.claim.close()


def claim_leadership(bus: Bus, run: str, epoch: int, watch: LeaderWatch | None = None,
                     stall_s: float = STALL_S, settle_s: float = LEADER_SETTLE_S) -> Leadership | None:
    """Win the election id and hold epoch ``epoch``'s leader token; None if another
    coordinator holds the lead or wins the claim."""
    try:
        claim = membership.claim_id(bus, run, ROLE, ELECTION, settle_s=settle_s)
    except DuplicateIdError:
        return None
    return Leadership(bus, run, epoch, claim, watch, stall_s)


def _tokens(bus: Bus, key_expr: str, timeout_s: float) -> list[str]:
    """The tokens matching ``key_expr`` of a role that always holds one (``alive/{role}/0``),
    so an empty answer is the query's glitch (see CHECK_TRIES) and is asked again."""
    keys: list[str] = []
    for attempt in range(CHECK_TRIES):
        if attempt:
            time.sleep(RETRY_S)
        keys = bus.query_tokens(key_expr, timeout_s)
        if keys:
            break
    return keys


def leader_epochs(bus: Bus, run: str, timeout_s: float = CHECK_TIMEOUT_S) -> list[int]:
    """The epochs of the leader tokens present now (a liveliness query through the router)."""
    keys = _tokens(bus, P.alive_prefix(run, ROLE), timeout_s)
    return sorted(e for e in (epoch_of(membership.member_of(k)) for k in keys) if e is not None)


def world_epoch(bus: Bus, run: str, timeout_s: float = CHECK_TIMEOUT_S) -> int:
    """The world-sim's epoch mark (protocol.run_epoch_key): the highest epoch it has taken
    reports from, 0 before any report (or without a world-sim)."""
    marks = [P.parse_run_epoch(k) for k in _tokens(bus, P.alive_prefix(run, "worldsim"), timeout_s)]
    return max((e for e in marks if e is not None), default=0)


def try_lead(bus: Bus, run: str, watch: LeaderWatch, stall_s: float = STALL_S,
             settle_s: float = LEADER_SETTLE_S) -> Leadership | None:
    """Lead the run if no leader token is there now: claim the epoch above any seen (1 for a
    new run); None if a leader is alive or another coordinator wins the claim. Two
    coordinators started at once: one wins."""
    alive = leader_epochs(bus, run)
    if alive:
        watch.saw_epoch(alive[-1])
        return None
    if watch.leader_alive():  # the watch saw one the query did not answer with
        return None
    watch.saw_epoch(world_epoch(bus, run))  # above the world-sim's fence (a restart)
    won = claim_leadership(bus, run, watch.max_epoch + 1, watch, stall_s, settle_s)
    # an earlier claim that reached this one only now, or a later epoch that leads (a leader
    # elected meanwhile): step back. (Not still_leader(): the token just declared may not
    # answer a query yet.)
    if won is not None and (not won.claim.still_first(bus)
                            or max(leader_epochs(bus, run), default=0) > won.epoch):
        won.close()
        return None
    return won
