"""Recovery (docs/recovery.md, "Recovery"): when a role asks again for a message it waits for.

A role waiting for a message of step ``t`` (the server a report, a searcher its belief
or a neighbour's coverage, the target its belief) asks the sender for it again with an
:class:`common.contract.messages.Ask` query on the key the message was put on, and the
sender answers with that message from its cache. It asks once it has waited twice as
long as this kind of wait usually takes, plus ``recover_s`` (``network.recover_ms``)::

    first_s = recover_s + 2 * median(the last SAMPLES waits)

The waits are sampled from the messages that came as their publication, asked for or
not; one that came as the answer to an ask says how long the ask took, not how long
the sender does, and is left out (Karn's rule for TCP's retransmission timer). Unlike
TCP, the receiver knows which copy came, so a wait whose ask was premature (the
sender was slow, not lost) still teaches it the longer wait. The median, unlike TCP's
smoothed mean and deviation (RFC 6298), is not dragged up by the waits that a loss
upstream made long: under loss, long waits would otherwise make the next recoveries
slower, and those the next waits longer. Until the
first sample it is ``recover_s + INITIAL_WAIT_S``. An ask or its answer may be lost
too, or the message may not be made yet (the sender waits for something lost
upstream): the same message is asked for again every ``recover_s`` (an ask's round
trip is short, whatever the wait) for ``FAST_ASKS`` asks, then twice as far apart each
time, at most ``MAX_ASK_GAP_S`` (:func:`retry_gap_s`). A backoff from the first ask,
as TCP's, cost most of the time under loss: an ask made while the sender still waited
upstream pushed the next one past the moment the message was made (E1, 150 steps, 30 %
loss on every channel: 52 ms a step with it, 14 without and ``recover_ms`` 1, against 4.0
clean).

Evidence that a message is only now about to be made starts the wait again
(:meth:`Asks.restart`): a searcher's wait for ``b(t + 1)`` counts from the last of its
neighbours' final coverage of ``t`` (sent right after each one's report), so that a
neighbour's slow step does not make the usual wait look longer.

Evidence that a message exists asks at once (:meth:`Asks.hurry`): a neighbour's
coverage of ``t``, or the server asking for the report of ``t``, means ``b(t)`` is out,
and a searcher's sense query of ``t`` tells the target so. So do the other messages of
a wait: once half of them are in, the missing ones are late when they are later than
the spread of those (:meth:`Asks.arrived`).

Asking again costs a round trip and more; on a channel that loses many messages the
sender also sends each one more than once: with 30 % of the messages lost, two copies
are both lost 9 % of the time, three 2.7 %. The receiver alone knows which messages
never came (:class:`LossMeter`), so it says how many copies it wants with each ask,
and the sender sends that many of its next messages on that key (:class:`Leases`).
A clean channel costs no copy, and one whose loss ends goes back to one copy.

Pure: the caller passes the clock's ``now`` in seconds.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Hashable, Iterable

from common.contract.messages import MAX_COPIES

INITIAL_WAIT_S = 0.02  # the first step is slow (start-up); 10 ms asked 3 x as often at 128x128 m = 32, clean
SAMPLES = 16
MAX_ASK_GAP_S = 0.032
FAST_ASKS = 8  # asks ``recover_s`` apart before the gaps grow: at 30 % loss each way, 8 all fail 0.5 % of the time


def retry_gap_s(tries: int, *, recover_s: float) -> float:
    """The gap after the ``tries``-th ask of one message: ``recover_s`` for the first ``FAST_ASKS``, then
    doubling, at most ``MAX_ASK_GAP_S``."""
    if tries < FAST_ASKS:
        return recover_s
    # the exponent capped: after about 1000 asks of one message (half a minute at the largest gap) 2.0 ** tries
    # overflowed, and the asking role died of it (an OverflowError in a searcher of a recorded 128x128 run)
    return min(recover_s * 2.0 ** min(tries - FAST_ASKS + 1, 64), max(MAX_ASK_GAP_S, recover_s))


class Patience:
    """The usual wait of one kind of wait: the median of its last ``SAMPLES`` waits for a publication."""

    def __init__(self, *, recover_s: float):
        self.recover_s = recover_s
        self.waits_s: deque[float] = deque(maxlen=SAMPLES)
        self.meter = LossMeter()
        self._answered: deque[Hashable] = deque(maxlen=LOSS_SAMPLES)  # items noted lost: their publication is due

    def first_s(self) -> float:
        """How long a wait goes before its first ask."""
        if not self.waits_s:
            return self.recover_s + INITIAL_WAIT_S
        return self.recover_s + 2.0 * statistics.median(self.waits_s)

    def sample(self, waited_s: float) -> None:
        """One wait that ended with the publication (asked for or not): not lost."""
        self.waits_s.append(max(waited_s, 0.0))
        self.meter.note(lost=False)

    def lost(self, item: Hashable) -> None:
        """One wait, for ``item``, that ended with the answer to an ask: the publication had not come."""
        self.meter.note(lost=True)
        self._answered.append(item)

    def came_late(self, item: Hashable) -> None:
        """A publication came: if ``item`` was noted lost, it was late, not lost (each item once)."""
        if item in self._answered:
            self._answered.remove(item)
            self.meter.came_late()


class Asks:
    """The asks of one wait that began at ``now`` for ``items`` (the messages missing then)."""

    def __init__(self, patience: Patience, items: Iterable[Hashable], *, now: float):
        self.patience = patience
        self.began = now
        self.items = set(items)
        first = now + patience.first_s()
        self._next: dict[Hashable, float] = {item: first for item in self.items}  # item -> when to ask next
        self.asked: set[Hashable] = set()
        self._first_in: float | None = None  # when the first item came in
        self._in = 0
        self._tries: dict[Hashable, int] = {}

    def due(self, missing: Iterable[Hashable], now: float) -> list[Hashable]:
        """The ``missing`` items to ask for now; each one's next ask is then :func:`retry_gap_s` off."""
        out = []
        for item in missing:
            at = self._next.get(item)
            if at is not None and now >= at:
                out.append(item)
                self.asked.add(item)
                self._tries[item] = tries = self._tries.get(item, 0) + 1
                self._next[item] = now + retry_gap_s(tries, recover_s=self.patience.recover_s)
        return out

    def wake_s(self, missing: Iterable[Hashable], now: float) -> float | None:
        """Seconds until the next ask among ``missing`` (None: nothing of them to ask for)."""
        times = [self._next[item] for item in missing if item in self._next]
        return None if not times else max(0.0, min(times) - now)

    def restart(self, now: float) -> None:
        """The wait counts from ``now``: only now did the senders get what they need to send (its items not
        asked for yet are due a whole first wait from now, and their samples are measured from now)."""
        self.began = now
        first = now + self.patience.first_s()
        for item in self._next:
            if item not in self.asked:
                self._next[item] = first

    def hurry(self, item: Hashable, now: float) -> None:
        """Evidence that ``item`` exists: ask for it at once (if it was not asked for yet)."""
        if item in self._next and item not in self.asked:
            self._next[item] = now

    def arrived(self, item: Hashable, now: float, *, recovered: bool = False) -> None:
        """``item`` came in: as its publication, a sample of this kind of wait; ``recovered`` (as the answer to an
        ask), not one. Once at least half of
        the wait's items are in, the ones still missing are late as soon as they are later than the spread of
        those (the senders do the same work): each is asked for ``recover_s`` after ``now`` plus that spread,
        if that comes before its ask was due."""
        if item not in self._next:
            return
        del self._next[item]
        if recovered:
            self.patience.lost(item)
        else:
            self.patience.sample(now - self.began)
        self._first_in = now if self._first_in is None else self._first_in
        self._in += 1
        if 2 * self._in >= len(self.items):
            soon = now + self.patience.recover_s + (now - self._first_in)
            for other, at in self._next.items():
                if other not in self.asked and soon < at:
                    self._next[other] = soon


LOSS_SAMPLES = 32  # the last messages of a kind of wait that its loss is estimated from
MIN_LOSS_SAMPLES = 8  # fewer than that: no loss (one early answer that overtook its publication is no loss rate)
LOSS_AT_ONE = 0.2  # below this loss, one copy
RESIDUAL = 0.1  # enough copies that all of them are lost at most this often ...
LEASE = 64  # a sender sends the copies it was asked for with its next LEASE messages on the key


def copies_for(loss: float) -> int:
    """Copies of each message on a channel that loses ``loss`` of them: 1 below ``LOSS_AT_ONE``, else the
    fewest ``k`` with ``loss ** k <= RESIDUAL``, at most ``MAX_COPIES`` (30 %: 2; 50 %: 3)."""
    if loss < LOSS_AT_ONE:
        return 1
    if loss >= 1.0:
        return MAX_COPIES
    return min(MAX_COPIES, math.ceil(math.log(RESIDUAL) / math.log(loss) - 1e-9))


class LossMeter:
    """What a receiver sees of one kind of message: which of the last ``LOSS_SAMPLES`` never came but as
    the answer to an ask (lost, unless its publication comes later: :meth:`came_late`), each with the copies
    it had asked its senders for then; and the copies to ask for now (``copies``, sent with every ask:
    :class:`Leases`).

    The loss ``p`` is the one that explains the losses seen: ``sum_i p ** k_i`` = the number lost, ``k_i``
    the copies in force for message ``i`` (all ``k_i`` of its copies lost). An ask that came early (the
    message was on its way) is answered after the message came, so it is no loss: unlike the share of
    messages asked for, this does not grow with a receiver's haste, or with a team's size."""

    def __init__(self) -> None:
        self._seen: deque[tuple[bool, int]] = deque(maxlen=LOSS_SAMPLES)
        self._lost = 0
        self.copies = 1

    def note(self, *, lost: bool) -> None:
        if len(self._seen) == LOSS_SAMPLES:
            self._lost -= self._seen[0][0]
        self._seen.append((lost, self.copies))
        self._lost += lost
        self.copies = copies_for(self.loss())

    def came_late(self) -> None:
        """A message noted lost came after all (its publication after the answer to its ask): late, not lost."""
        for i in range(len(self._seen) - 1, -1, -1):
            if self._seen[i][0]:
                self._seen[i] = (False, self._seen[i][1])
                self._lost -= 1
                self.copies = copies_for(self.loss())
                return

    def loss(self) -> float:
        """The loss per copy (0 before ``MIN_LOSS_SAMPLES`` messages)."""
        if len(self._seen) < MIN_LOSS_SAMPLES or not self._lost:
            return 0.0
        if self._lost == len(self._seen):
            return 1.0
        by_copies = [0] * (MAX_COPIES + 1)
        for _, k in self._seen:
            by_copies[k] += 1
        lo, hi = 0.0, 1.0  # sum n_k p^k rises with p: bisect for the number lost
        for _ in range(24):
            p = (lo + hi) / 2
            if sum(n * p ** k for k, n in enumerate(by_copies) if n) < self._lost:
                lo = p
            else:
                hi = p
        return (lo + hi) / 2


class Leases:
    """A sender's copies per key: an ask for a message on ``key`` says how many copies its receiver wants
    (``Ask.copies``); the sender sends that many of each of its next ``LEASE`` messages on the key, then one
    again unless an ask renews it (a receiver whose loss ended asks no more)."""

    def __init__(self) -> None:
        self._leases: dict[str, list[int]] = {}  # key -> [copies, messages left]

    def grant(self, key: str, copies: int) -> None:
        if copies > 1:
            self._leases[key] = [copies, LEASE]
        else:
            self._leases.pop(key, None)

    def take(self, key: str) -> int:
        """Copies of the next message on ``key``."""
        lease = self._leases.get(key)
        if lease is None:
            return 1
        lease[1] -= 1
        if lease[1] <= 0:
            del self._leases[key]
        return lease[0]
