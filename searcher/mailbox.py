"""A searcher's mailbox: its neighbours' coverage, by ``(t, round, id)``, and the wait for it.

Each neighbour puts its coverage (its intent of a round, or its final position of a step)
into this searcher's mailbox key (``.../coverage/<from>/<to>``, docs/ARCHITECTURE.md, "Wire
protocol"). :class:`Mailbox` checks what comes in (the key, the sender, a move feasible from
the sender's last known position), keeps it until the decision that reads it, and waits for
the coverage of one round (:meth:`Mailbox.wait_round`, with the asks of
:mod:`common.net.recovery`). :class:`Sent` is the other side: what this searcher sent, kept to
answer the asks of the server and of its neighbours.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from common.contract.messages import Ask, Coverage, Report, check_coverage, check_key_id
from common.errors import DecodeError
from common.model.policies import SearchGeometry
from common.net.node import Endpoint, Request
from common.net.recovery import Patience, Wait

Slot = tuple[int, int, int]  # (t, round, id)


class Mailbox:
    """The coverage messages of searcher ``searcher_id``'s neighbours (``rounds``: K, the final round)."""

    def __init__(self, node: Endpoint, *, searcher_id: int, ids: list[int], rounds: int, geo: SearchGeometry,
                 start: dict, recover_s: float | None):
        self.node, self.id, self.ids, self.K, self.geo = node, searcher_id, ids, rounds, geo
        self.last_final = {j: (0, start[j]) for j in ids}  # others' last known (t, position)
        self.previous_final: dict[int, tuple[int, tuple[int, int]]] = {}  # ... and the one before it
        self.buffer: dict[Slot, tuple[int, int]] = {}  # (t, round, id) -> position
        self.need_seq = -1  # coverage messages ordered before this one are late
        # (t, id): final coverage of t that id was told to send here, but that no decision reads (id is not a peer
        # at t + 1: it moved out of reach); not late when it comes after the decision
        self.unneeded: set[tuple[int, int]] = set()
        self.gone: set[int] = set()  # peers whose token went (not waited for, unless it comes back)
        self.patience = None if recover_s is None else Patience(recover_s=recover_s)  # how long coverage takes
        self.wait: Wait | None = None  # the wait under way

    def seq(self, t: int, rnd: int) -> int:
        return t * (self.K + 1) + rnd

    def resume_at(self, t: int) -> None:
        """Resumed after step ``t``: coverage of ``t`` and before is late."""
        self.need_seq = self.seq(t, self.K) + 1

    def take(self, key: str, payload: bytes, *, recovered: bool = False) -> Coverage | None:
        """A coverage message on ``key``: checked and kept; the message if it is news for a decision to come."""
        node = self.node
        taken = node.accept(lambda: self._decode(key, payload))
        if taken is None:
            return None
        key_id, msg = taken
        unneeded = msg.round == self.K and (msg.t, msg.id) in self.unneeded
        if self.seq(msg.t, min(msg.round, self.K)) < self.need_seq and not unneeded:
            node.late()
            return None
        if not node.valid(lambda: check_coverage(msg, key_id=key_id, ids=self.ids, shape=self.geo.shape,
                                                 mobility=self.geo.searcher_mobility, rounds=self.K,
                                                 last=self.final_before(msg.id, msg.t))):
            return None
        if unneeded:  # sent here on a guess of the server's that turned out wide: its position is news, no more
            self.unneeded.discard((msg.t, msg.id))
            self.note_final(msg.id, msg.t, msg.pos)
            return None
        slot = (msg.t, msg.round, msg.id)
        if slot in self.buffer:
            node.duplicate()
            if not recovered and self.patience is not None:  # the publication, after the answer to an ask: late
                self.patience.came_late(slot)
            return None
        self.buffer[slot] = msg.pos
        if msg.round == self.K:
            self.note_final(msg.id, msg.t, msg.pos)
        if recovered:
            node.recovered()
        if self.wait is not None:
            self.wait.arrived(slot, time.monotonic(), recovered=recovered)
        return msg

    def _decode(self, key: str, payload: bytes) -> tuple[int, Coverage]:
        key_id, to_id = self.node.keys.parse_coverage(key)
        if key_id == self.id or to_id != self.id:  # the subscription is remote-only and this one's mailbox
            raise DecodeError(f"coverage on the key {key!r} is not for searcher {self.id} from another searcher")
        msg = Coverage.from_msgpack(payload)
        check_key_id(key_id, msg.id, "coverage")
        return key_id, msg

    def finals_in(self, msg: Coverage, ids) -> bool:
        """``msg`` is a final coverage, and with it the final coverage of its step of each of ``ids`` is in (or its
        sender is gone)."""
        return msg.round == self.K and all((msg.t, self.K, j) in self.buffer or j in self.gone for j in ids)

    def note_final(self, j: int, t: int, pos) -> None:
        """Searcher ``j``'s final coverage of ``t``: its last known position, if newer."""
        if t > self.last_final[j][0]:
            self.previous_final[j] = self.last_final[j]
            self.last_final[j] = (t, pos)

    def final_before(self, j: int, t: int):
        """Searcher ``j``'s last known ``(step, position)`` before step ``t`` (None if not known), which its
        coverage of ``t`` must be a feasible move from: its final of ``t`` may come before an intent of ``t``
        (another route, or an ask's answer)."""
        last = self.last_final.get(j)
        if last is None or last[0] < t:
            return last
        previous = self.previous_final.get(j)
        return previous if previous is not None and previous[0] < t else None

    def wait_round(self, t: int, rnd: int, peers: list[int], fallback: dict, deadline: float, *,
                   pump: Callable[[float | None], None], wait_for=None) -> dict:
        """The peers' coverage ``(t, rnd)``: waits until each is in (each of ``wait_for``, if given), its
        sender gone, or the deadline; a peer's ``fallback`` where its coverage is missing. With recovery, one
        that is late by the usual wait is asked for again (:mod:`common.net.recovery`)."""
        waited = peers if wait_for is None else [j for j in peers if j in wait_for]
        slots = [(t, rnd, j) for j in waited]
        if self.patience is not None:
            for _ in range(sum(s in self.buffer for s in slots)):  # in before the wait began: a wait of 0
                self.patience.sample(0.0)

        def ask(slot: Slot, copies: int) -> None:
            self.node.ask(self.node.keys.coverage(slot[2], self.id), Ask(t=slot[0], round=slot[1], copies=copies),
                          topic="coverage", channel="coverage")

        self.wait = Wait(lambda: [s for s in slots if s not in self.buffer and s[2] not in self.gone],
                         now=time.monotonic(), patience=self.patience, ask=ask, deadline_at=deadline,
                         items=[s for s in slots if s not in self.buffer])
        try:
            missing = self.wait.run(pump=pump, clock=time.monotonic, settled=self.node.settled)
        finally:
            self.wait = None
        if missing:
            self.node.log(f"step {t} round {rnd}: no coverage from {[s[2] for s in missing]} by the deadline")
        self.need_seq = self.seq(t, rnd) + 1
        return {j: self.buffer.get((t, rnd, j), fallback[j]) for j in peers}

    def forget_before(self, t: int) -> None:
        """Drop the coverage of the steps before ``t``."""
        for slot in [s for s in self.buffer if s[0] < t]:
            del self.buffer[slot]


class Sent:
    """What a searcher sent in its last ``keep`` steps: its reports, its coverage and whom it sent it to."""

    def __init__(self, *, keep: int):
        self.keep = keep
        self.reports: dict[int, Report] = {}  # by step
        self.coverage: dict[tuple[int, int], bytes] = {}  # (t, round) -> the coverage it put
        self.send_to: dict[int, tuple[int, ...]] = {}  # whom it sent its coverage of a step to, by step

    def report(self, report: Report) -> None:
        self.reports[report.t] = report
        self.reports.pop(report.t - self.keep, None)

    def coverage_of(self, coverage: Coverage) -> bytes:
        payload = self.coverage[(coverage.t, coverage.round)] = coverage.to_msgpack()
        return payload

    def step_done(self, t: int, send_to: tuple[int, ...]) -> None:
        """Step ``t`` is out, its final coverage to go to ``send_to``: forget what is older than ``keep``."""
        self.send_to[t] = send_to
        self.send_to.pop(t - self.keep, None)

    def on_ask_coverage(self, node: Endpoint, event: Request, *, searcher_id: int) -> None:
        """A neighbour asks again for the coverage ``(t, round)`` it waits for (recovery): the one sent, if any."""
        taken = node.accept(lambda: (Ask.from_msgpack(event.payload), node.keys.parse_coverage(event.key)),
                            query=event.query)
        if taken is None:
            return
        ask, (from_id, to_id) = taken
        if from_id != searcher_id or to_id == searcher_id:  # not a mailbox it puts its coverage into
            node.no_reply(event.query)
            return
        node.leases.grant(event.key, ask.copies)
        payload = self.coverage.get((ask.t, ask.round))
        if payload is None:
            node.no_reply(event.query)
        else:
            node.reply(event.query, event.key, payload, channel="coverage")

    def forget_coverage(self, t: int) -> None:
        for sent in [s for s in self.coverage if s[0] <= t - self.keep]:
            del self.coverage[sent]
