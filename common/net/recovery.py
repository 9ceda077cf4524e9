"""Recovery (docs/ARCHITECTURE.md, "Recovery"): when a role asks again for a message it waits for.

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

Pure: the caller passes the clock's ``now`` in seconds.
"""

from __future__ import annotations

import statistics
from collections import deque
from collections.abc import Hashable, Iterable

INITIAL_WAIT_S = 0.02  # the first step is slow (start-up); 10 ms asked 3 x as often at 128x128 m = 32, clean
SAMPLES = 16
MAX_ASK_GAP_S = 0.032
FAST_ASKS = 8  # asks ``recover_s`` apart before the gaps grow: at 30 % loss each way, 8 all fail 0.5 % of the time


def retry_gap_s(tries: int, *, recover_s: float) -> float:
    """The gap after the ``tries``-th ask of one message: ``recover_s`` for the first ``FAST_ASKS``, then
    doubling, at most ``MAX_ASK_GAP_S``."""
    if tries < FAST_ASKS:
        return recover_s
    return min(recover_s * 2.0 ** (tries - FAST_ASKS + 1), max(MAX_ASK_GAP_S, recover_s))


class Patience:
    """The usual wait of one kind of wait: the median of its last ``SAMPLES`` waits for a publication."""

    def __init__(self, *, recover_s: float):
        self.recover_s = recover_s
        self.waits_s: deque[float] = deque(maxlen=SAMPLES)

    def first_s(self) -> float:
        """How long a wait goes before its first ask."""
        if not self.waits_s:
            return self.recover_s + INITIAL_WAIT_S
        return self.recover_s + 2.0 * statistics.median(self.waits_s)

    def sample(self, waited_s: float) -> None:
        """One wait that ended without an ask."""
        self.waits_s.append(max(waited_s, 0.0))


class Asks:
    """The asks of one wait that began at ``now`` for ``items`` (the messages missing then)."""

    def __init__(self, patience: Patience, items: Iterable[Hashable], *, now: float):
        self.patience = patience
        self.began = now
        self.items = set(items)
        first = now + patience.first_s()
        # item -> (when to ask next, the gap after that ask)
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
        if not recovered:
            self.patience.sample(now - self.began)
        self._first_in = now if self._first_in is None else self._first_in
        self._in += 1
        if 2 * self._in >= len(self.items):
            soon = now + self.patience.recover_s + (now - self._first_in)
            for other, at in self._next.items():
                if other not in self.asked and soon < at:
                    self._next[other] = soon
