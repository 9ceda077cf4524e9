"""The server's broadcast ``b(t)`` (protocol v2, docs/contracts.md, "Wire protocol"), and the answers to the
asks for it: each member searcher its window of the belief and its neighbours, the target what its policy reads."""

from __future__ import annotations

import numpy as np

from common.contract.messages import Ask, Belief, TargetBelief
from common.model.agents import geometry_of, target_reads
from common.model.geometry import window
from common.model.neighbours import neighbour_sets_at, radii_of
from common.net.node import Endpoint, Request


class Broadcaster:
    """Sends ``b(t)`` and keeps the last one sent to each member (None: the target) to answer the asks for it."""

    def __init__(self, node: Endpoint, config: dict):
        self.node = node
        self.config = config
        self.geo = geometry_of(config)
        self.decision_radius, self.belief_radius = radii_of(config)
        self.sent: dict[int | None, tuple[int, bytes]] = {}  # the last broadcast, by member (None: the target)

    def send(self, t: int, known: dict[int, tuple[int, tuple[int, int]]], *, prior: np.ndarray, pi) -> None:
        """``b(t)`` to the members ``known`` (id -> last known ``(t_j, q_j)``, in increasing ids) and the target.

        A searcher's window has the belief radius plus ``r_ms (t - 1 - t_j)`` (it may have moved since), its
        ``peers`` are the members within the decision radius at ``t - 1`` and its ``send_to`` those at ``t``
        (:func:`common.model.neighbours.neighbour_sets`).
        """
        node, keys, config = self.node, self.node.keys, self.config
        members = list(known)
        mobility, shape = self.geo.searcher_mobility, self.geo.shape
        now, then = neighbour_sets_at(known, horizons=(t - 1, t), radius=self.decision_radius, mobility=mobility)
        deadline_ms = config["network"]["deadline_ms"]
        self.sent = {}
        # The target's first, then the searchers' in increasing ids: a message that follows one of them
        # (a sense query, a neighbour's coverage of t from a higher id) shows that the receiver's is out too
        # (recovery asks on that evidence, :mod:`common.net.recovery`), and the target moves meanwhile.
        reads = target_reads(config)
        payload = TargetBelief(
            t=t, prior=prior if "prior" in reads else None,
            positions=tuple((j, *known[j][1]) for j in members) if "positions" in reads else (),
        ).to_msgpack()
        self.sent[None] = (t, payload)
        node.publish(keys.target_belief, payload, channel="belief")
        for j in members:
            t_j, q_j = known[j]
            rows, cols = window(q_j, self.belief_radius + mobility * max(t - 1 - t_j, 0), shape)
            payload = Belief(
                t=t, origin=(rows.start, cols.start), prior=prior[rows, cols], pi=pi,
                deadline_ms=deadline_ms, peers=tuple((k, *known[k][1]) for k in now[j]), send_to=then[j],
            ).to_msgpack()
            self.sent[j] = (t, payload)
            node.publish(keys.belief(j), payload, channel="belief")

    def target_again(self) -> bool:
        """Send the target its last broadcast again (its truth is overdue); False if there is none."""
        if None not in self.sent:
            return False
        self.node.asked_again()
        self.node.publish(self.node.keys.target_belief, self.sent[None][1], channel="belief")
        return True

    def on_ask(self, event: Request, *, ids: list[int]) -> None:
        """A member asks again for its message of ``b(t)`` (recovery): the last one sent to it, if it is of
        step ``t`` or later; no answer while there is none (the server is still collecting ``t - 1``)."""
        node = self.node
        taken = node.accept(lambda: (Ask.from_msgpack(event.payload), node.keys.parse_belief(event.key)),
                            query=event.query)
        if taken is None:
            return
        ask, who = taken
        if who is None or who in ids:  # a key it publishes on (a lease on any other would never be used)
            node.leases.grant(event.key, ask.copies)
        sent = self.sent.get(who)
        if sent is None or sent[0] < ask.t:
            node.no_reply(event.query)
            return
        node.reply(event.query, event.key, sent[1], channel="belief")
