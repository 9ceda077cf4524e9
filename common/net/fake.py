"""An in-process :class:`~common.net.node.Endpoint`: a role's protocol logic with no zenoh session.

A unit test builds a role's logic (``server.main.Server``, ``searcher.main.Searcher``,
``target.main.Target``) on a :class:`FakeNode`, feeds it events, and reads what it
sent::

    node = FakeNode(Keys("t"), name="target")
    node.deliver_sample("belief", node.keys.belief(0), Belief(...))
    target.handle(node.next_event(0))
    [truth] = node.sent_messages(node.keys.truth, Truth)

Everything but the transport is the real :class:`Endpoint`: the counters, the
rejections, the fault layer, the join protocol. Queries the role asks are
answered by ``answer(key, message) -> (ok payloads, error texts)`` (no answer by
default); its replies to the requests it was handed are kept in :attr:`replies`.
``on_send(key, payload)``, if given, sees every publication as it goes out, so a
test can play the role's peers (enqueue their answers) in the same thread.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

from common.contract.keys import Keys
from common.contract.messages import Ask, Message
from common.errors import RunError
from common.net.faults import MessageFaults
from common.net.node import Endpoint, Liveliness, Request, Sample

M = TypeVar("M", bound=Message)


@dataclass
class FakeQuery:
    """The handle of one delivered request: what the role answered, and whether it finalized it."""

    number: int
    oks: list[tuple[str, bytes]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    finalized: bool = False


class FakeNode(Endpoint):
    """An endpoint whose transport is a list of what was sent and an inbox the test fills."""

    def __init__(self, keys: Keys, *, name: str, faults: MessageFaults | None = None, logger=None,
                 answer: Callable[[str, Message], tuple[list[bytes], list[str]]] | None = None,
                 on_send: Callable[[str, bytes], None] | None = None):
        super().__init__(keys, name=name, faults=faults, logger=logger)
        self.sent: list[tuple[str, bytes]] = []  # (key, payload) of every publication, in order
        self.asked: list[tuple[str, Message]] = []  # (key, message) of every query
        self.recovery_asks: list[tuple[str, Ask]] = []  # (key, message) of every recovery ask
        self.subscriptions: dict[str, str] = {}  # key -> topic
        self.queryables: dict[str, str] = {}
        self.tokens: list[str] = []
        self.watching = False
        self.answer = answer
        self.on_send = on_send
        self._numbers = itertools.count()

    # -------------------------------------------------------------- the test's side
    def deliver_sample(self, topic: str, key: str, message: Message | bytes) -> None:
        payload = message if isinstance(message, bytes) else message.to_msgpack()
        self.inbox.put(Sample(topic, key, payload))

    def deliver_request(self, topic: str, message: Message | bytes, *, key: str = "") -> FakeQuery:
        payload = message if isinstance(message, bytes) else message.to_msgpack()
        query = FakeQuery(next(self._numbers))
        self.inbox.put(Request(topic, payload, query, key))
        return query

    def deliver_alive(self, role: str, node_id: int = 0, *, alive: bool = True) -> None:
        self.inbox.put(Liveliness(self.keys.alive(role, node_id), alive))

    def sent_messages(self, key: str, kind: type[M]) -> list[M]:
        """The messages published on ``key``, decoded as ``kind``."""
        return [kind.from_msgpack(payload) for k, payload in self.sent if k == key]

    # -------------------------------------------------------------- the transport
    def subscribe(self, key: str, topic: str, *, remote_only: bool = False) -> None:
        self.subscriptions[key] = topic

    def queryable(self, key: str, topic: str) -> None:
        self.queryables[key] = topic

    def watch_alive(self) -> None:
        self.watching = True

    def declare_alive(self, role: str, node_id: int = 0) -> None:
        self.tokens.append(self.keys.alive(role, node_id))

    def wait_queryable(self, key: str, *, timeout_s: float) -> bool:
        return True

    def query(self, key: str, message: Message, *, timeout_s: float) -> tuple[list[bytes], list[str]]:
        self.counts["sent"] += 1
        self.asked.append((key, message))
        if self.answer is None:
            return [], []
        return self.answer(key, message)

    def _take(self, timeout_s: float | None) -> Any:
        """The next event, or None: an empty inbox waits ``timeout_s`` at most 1 ms at a time (a test's
        deadlines are short), and forever is refused (nothing else would ever fill it)."""
        if not self.inbox.empty():
            return self.inbox.get_nowait()
        if timeout_s is None:
            raise RunError(f"{self.name} waits forever on an empty inbox")
        time.sleep(min(max(timeout_s, 0.0), 0.001))
        return None if self.inbox.empty() else self.inbox.get_nowait()

    def _get(self, key: str, payload: bytes, topic: str, *, timeout_s: float) -> None:
        """A recovery ask: kept in :attr:`recovery_asks`; ``answer(key, message)``'s ok payloads, if given,
        come back on the inbox as recovered samples of ``topic``."""
        message = Ask.from_msgpack(payload)
        self.recovery_asks.append((key, message))
        if self.answer is not None:
            for reply in self.answer(key, message)[0]:
                self.inbox.put(Sample(topic, key, reply, True))

    def _put(self, key: str, payload: bytes) -> None:
        self.sent.append((key, payload))
        if self.on_send is not None:
            self.on_send(key, payload)

    def _reply_now(self, query: FakeQuery, key: str, payload: bytes) -> None:
        query.oks.append((key, payload))

    def _reply_err_now(self, query: FakeQuery, reason: str) -> None:
        query.errors.append(reason)

    def _finalize(self, query: FakeQuery) -> None:
        query.finalized = True
