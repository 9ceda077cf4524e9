"""A searcher's sense query: the target's presence answer for its coverage square, asked again until it comes."""

from __future__ import annotations

import time
from collections.abc import Callable

from common.contract.messages import SenseQuery, SenseReply, check_sense_reply
from common.net.node import Endpoint
from common.net.recovery import LossMeter, retry_gap_s

SENSE_RETRY_S = 0.02  # without network.recover: no answer to the sense query (lost, or no target): ask again after this
# One attempt of a sense query waits at most this long: a query that the target took with it when it was
# killed times out and is asked again (a restarted target answers it from its checkpointed truth), instead
# of waiting out the whole step's deadline and losing the report.
SENSE_ATTEMPT_S = 0.5


class Presence:
    """The sense queries of searcher ``searcher_id`` (``recover_s``: the recovery asks' gap; None: no recovery)."""

    def __init__(self, node: Endpoint, *, searcher_id: int, recover_s: float | None):
        self.node, self.id, self.recover_s = node, searcher_id, recover_s
        self.meter = LossMeter()  # the sense answers it had to ask for again

    def ask(self, t: int, position, cells, deadline: float, *, pump: Callable[[float], None]) -> list[int] | None:
        """The target's presence answer for ``cells`` at ``t`` (None if it never comes by the deadline).

        No reply at all means no target answers now (a restarted one is on its way), and a timeout of one
        attempt (``SENSE_ATTEMPT_S``) that the query was lost with a killed target: either way the query is
        asked again (after ``SENSE_RETRY_S``, handling events meanwhile by ``pump``) until the deadline. An
        invalid answer or a refusal ends it."""
        node = self.node
        query = SenseQuery(t=t, id=self.id, pos=position, cells=tuple(cells),
                           copies=self.meter.copies if self.recover_s is not None else 1)
        errors: list[str] = []
        tries = 0
        while (remaining := deadline - time.monotonic()) > 0:
            if tries:
                node.asked_again()  # a sense query asked again is a recovery ask
            oks, errors = node.query(node.keys.sense(self.id), query, timeout_s=min(remaining, SENSE_ATTEMPT_S))
            for payload in oks:
                reply = node.accept(lambda payload=payload: self._reply(payload, t=t, n_cells=len(cells)))
                if reply is None:
                    continue
                if tries:
                    node.recovered()
                self.meter.note(lost=tries > 0)
                return list(reply.presence)
            if oks or any(e != "Timeout" for e in errors):  # an invalid answer or a refusal: asking again won't help
                break
            tries += 1  # with recovery: as an ask's
            retry_s = SENSE_RETRY_S if self.recover_s is None else retry_gap_s(tries, recover_s=self.recover_s)
            pump(min(retry_s, max(deadline - time.monotonic(), 0.0)))
        node.log(f"step {t}: no presence answer from the target ({errors[0][:80] if errors else 'no reply'})")
        return None

    def _reply(self, payload: bytes, *, t: int, n_cells: int) -> SenseReply:
        reply = SenseReply.from_msgpack(payload)
        check_sense_reply(reply, t=t, searcher_id=self.id, n_cells=n_cells)
        return reply
