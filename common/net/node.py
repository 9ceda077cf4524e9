"""One process's view of the run: its inbox of typed events, its sends and counters (docs/ARCHITECTURE.md, "The role shell").

- Zenoh callbacks only put an event on the inbox (:class:`Sample`, :class:`Request`,
  :class:`Liveliness`); the role's main loop drains it with :meth:`Endpoint.next_event`,
  so one thread owns all state and no lock is needed. One slow callback would
  stall the whole session, so they do no work.
- Publications are ``express`` (no batching delay) with ``BLOCK`` congestion
  control: protocol messages are few and must not be dropped by the transport.
- Counters (``sent``, ``received``, ``dropped``, ``rejected``, ``late``, and the
  payload ``bytes_sent``, a publication counted once however many receive it) are
  kept per process and end up in ``summary.json``; a rejected message is logged
  with its reason (rate-limited) and never changes the run. Log lines go to the role's
  :mod:`logging` logger (``mts.<role>``, :mod:`common.runtime.logs`).
- :class:`Endpoint` is all of that but the transport: :class:`Node` puts it on a
  zenoh session, :class:`common.net.fake.FakeNode` in one process for unit tests.
"""

from __future__ import annotations

import json
import logging
import queue
import re
import resource
import time
import uuid
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh
from zenoh.handlers import Callback

from common.contract.keys import Keys
from common.contract.messages import Ask, JoinReply, JoinRequest, Message
from common.errors import DecodeError, RunError
from common.net.faults import PARTITION, MessageFaults
from common.net.recovery import Leases

# payload bytes; ``asked``: recovery asks sent, ``recovered``: messages that came as the answer to one and were news
# ``copies``: the extra copies sent of messages on a lossy channel (:class:`common.net.recovery.Leases`)
COUNTERS = ("sent", "received", "dropped", "rejected", "late", "bytes_sent", "bytes_received", "asked", "recovered",
            "copies")


# ------------------------------------------------------------------ events

@dataclass(frozen=True, slots=True)
class Sample:
    """A publication on a subscribed key; ``topic`` is the name the role subscribed it under.
    ``recovered``: it came as the answer to a recovery ask (:meth:`Endpoint.ask`), not as a publication."""

    topic: str
    key: str
    payload: bytes
    recovered: bool = False


@dataclass(frozen=True, slots=True)
class Request:
    """A query on a declared queryable (on ``key``); answer it with :meth:`Endpoint.reply`,
    :meth:`Endpoint.reply_error` or :meth:`Endpoint.no_reply`."""

    topic: str
    payload: bytes
    query: Any  # the transport's handle of the query (zenoh.Query)
    key: str = ""


@dataclass(frozen=True, slots=True)
class Liveliness:
    """A liveliness token of the run appeared (``alive``) or went."""

    key: str
    alive: bool


Event = Sample | Request | Liveliness


# ------------------------------------------------------------------ the transport-free part

class Endpoint(ABC):
    """Inbox, counters, faults, logging and the join protocol; the transport is the subclass's."""

    def __init__(self, keys: Keys, *, name: str, faults: MessageFaults | None = None,
                 logger: logging.Logger | None = None):
        self.keys = keys
        self.name = name
        self.inbox: queue.SimpleQueue[Event] = queue.SimpleQueue()
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.faults = faults
        self.leases = Leases()  # the copies receivers asked for, per key
        self.logger = logger or logging.getLogger(f"mts.{name.split()[0]}")  # the role's (common.runtime.logs)
        self._reject_log: dict[str, tuple[int, float, int]] = {}  # kind -> (lines, last time, not logged)
        self._cpu_at_steps: float | None = None  # process CPU time when the steps began
        self.wait_server_s = 0.0  # a member: how long a lost server may take to come back
        self._server_lost_at: float | None = None

    # -------------------------------------------------------------- the transport (subclasses)
    @abstractmethod
    def subscribe(self, key: str, topic: str, *, remote_only: bool = False) -> None:
        """Samples on ``key`` as :class:`Sample` events of ``topic``; ``remote_only``: not this session's
        own publications (a searcher's coverage, which it would only drop)."""
        ...

    @abstractmethod
    def queryable(self, key: str, topic: str) -> None:
        """Queries on ``key`` as :class:`Request` events of ``topic``."""
        ...

    @abstractmethod
    def watch_alive(self) -> None:
        """Liveliness changes of the run's tokens (and the ones already alive) as :class:`Liveliness` events."""
        ...

    @abstractmethod
    def declare_alive(self, role: str, node_id: int = 0) -> None:
        """Declare this process's liveliness token (after every subscriber: it means 'ready')."""
        ...

    @abstractmethod
    def wait_queryable(self, key: str, *, timeout_s: float) -> bool:
        """Wait until a queryable for ``key`` is reachable; False at the timeout."""
        ...

    @abstractmethod
    def query(self, key: str, message: Message, *, timeout_s: float) -> tuple[list[bytes], list[str]]:
        """``(ok payloads, error texts)`` of the replies to a query (both empty when nobody answers;
        a timeout is the error text ``Timeout``)."""
        ...

    @abstractmethod
    def _get(self, key: str, payload: bytes, topic: str, *, timeout_s: float) -> None:
        """Send a query and return at once; each ok reply comes as a recovered :class:`Sample` of ``topic``."""
        ...

    @abstractmethod
    def _put(self, key: str, payload: bytes) -> None:
        ...

    @abstractmethod
    def _reply_now(self, query: Any, key: str, payload: bytes) -> None:
        ...

    @abstractmethod
    def _reply_err_now(self, query: Any, reason: str) -> None:
        ...

    @abstractmethod
    def _finalize(self, query: Any) -> None:
        ...

    # -------------------------------------------------------------- receiving
    def next_event(self, timeout_s: float | None) -> Event | None:
        """The next inbox event, or None after ``timeout_s`` (None: wait forever).

        Delayed sends of the fault layer are released here. A member that lost the
        server (:meth:`member_liveliness`) waits at most until ``wait_server_s`` has
        passed since, then raises :class:`RunError`."""
        if self._server_lost_at is not None:
            remaining = self._server_lost_at + self.wait_server_s - time.monotonic()
            if remaining <= 0:
                raise RunError(f"lost the server: its liveliness token went and did not come back within "
                               f"{self.wait_server_s:g} s")
            timeout_s = remaining if timeout_s is None else min(timeout_s, remaining)
        if self.faults is not None:
            self.faults.release_due()
            wake = self.faults.next_due_s()
            if wake is not None:
                timeout_s = wake if timeout_s is None else min(timeout_s, wake)
        return self._take(timeout_s)

    def _take(self, timeout_s: float | None) -> Event | None:
        try:
            event = self.inbox.get() if timeout_s is None else self.inbox.get(timeout=max(timeout_s, 0.0))
        except queue.Empty:
            return None
        if not isinstance(event, Liveliness):
            if PARTITION.active:  # cut off: it never came (a query is ended with no reply)
                self.counts["dropped"] += 1
                if isinstance(event, Request):
                    self._finalize(event.query)
                return None
            self.counts["bytes_received"] += len(event.payload)
        return event

    def settled(self) -> bool:
        """Nothing waits in the inbox: a message missing now is not one that came in and is still to handle
        (a recovery ask is sent only then; on two cores a process woken late finds several events at once)."""
        return self.inbox.empty()

    def pump(self, handle: Callable[[Event], None], timeout_s: float | None) -> None:
        """Handle the next event, if one comes within ``timeout_s``."""
        event = self.next_event(timeout_s)
        if event is not None:
            handle(event)

    def liveliness(self, event: Liveliness) -> tuple[str, int] | None:
        """``(role, id)`` of a liveliness change, or None for a key that is not one of this run's
        (rejected, with its reason)."""
        try:
            return self.keys.parse_alive(event.key)
        except DecodeError as exc:
            self.reject(str(exc))
            return None

    def member_liveliness(self, event: Liveliness) -> tuple[str, int] | None:
        """:meth:`liveliness` for a searcher or the target, which cannot go on without the server:
        :class:`RunError` when the server's token goes (unless ``wait_server_s`` gives it time to come back)."""
        change = self.liveliness(event)
        if change is None or change[0] != "server":
            return change
        if event.alive and self._server_lost_at is not None:
            self.log(f"the server is back after {time.monotonic() - self._server_lost_at:.1f} s")
            self._server_lost_at = None
        elif not event.alive and self.wait_server_s <= 0:
            raise RunError("lost the server: its liveliness token went (it died, or this process was frozen "
                           "or cut off)")
        elif not event.alive:
            self.log(f"lost the server; waiting up to {self.wait_server_s:g} s for it to come back")
            self._server_lost_at = time.monotonic()
        return change

    # -------------------------------------------------------------- sending
    def publish(self, key: str, message: Message | bytes, *, channel: str | None = None) -> None:
        """Publish ``message`` on ``key``, as :meth:`publish_to`."""
        self.publish_to((key,), message, channel=channel)

    def publish_to(self, keys, message: Message | bytes, *, channel: str | None = None) -> None:
        """Publish ``message`` (or its encoding) on each of ``keys`` (encoded once; each a message of its own to
        the fault layer). A message of a ``channel`` goes in as many copies as its receiver asked for
        (:class:`common.net.recovery.Leases`)."""
        payload = message if isinstance(message, bytes) else message.to_msgpack()
        for key in keys:
            self._through_faults(channel, lambda key=key: self._send(key, payload), key=key)

    def _delays(self, channel: str | None, *, key: str | None = None, copies: int | None = None) -> list[float]:
        """The delays of the copies of one message to send (empty: the fault layer drops it): ``copies``, or on
        a ``channel`` as many as the lease of ``key`` holds (:class:`common.net.recovery.Leases`), or 1."""
        if copies is None:
            copies = 1 if channel is None or key is None else self.leases.take(key)
        self.counts["copies"] += copies - 1
        if self.faults is None or channel is None:
            return [0.0] * copies
        delays = [delay_s for _ in range(copies) for delay_s in self.faults.plan(channel)]
        if not delays:
            self.counts["dropped"] += 1
        return delays

    def _through_faults(self, channel: str | None, send: Callable[[], None], *, key: str | None = None) -> None:
        for delay_s in self._delays(channel, key=key):
            if self.faults is None:
                send()
            else:
                self.faults.later(delay_s, send)

    def _send(self, key: str, payload: bytes) -> None:
        if PARTITION.active:
            self.counts["dropped"] += 1
            return
        self._put(key, payload)
        self.counts["sent"] += 1
        self.counts["bytes_sent"] += len(payload)

    def ask(self, key: str, message: Message, *, topic: str, channel: str | None = None,
            timeout_s: float = 1.0) -> None:
        """A recovery ask (docs/recovery.md, "Asks"): query ``key`` for a message again, and go on at
        once. The answer comes later, as a recovered :class:`Sample` of ``topic``, and is handled as the
        publication it replaces; no answer means there is none yet. The ask is a message of ``channel`` to
        the fault layer (dropped, delayed, sent twice), as the answer is to the answerer's."""
        payload = message.to_msgpack()
        self.counts["asked"] += 1

        def send() -> None:
            if PARTITION.active:
                self.counts["dropped"] += 1
                return
            self._get(key, payload, topic, timeout_s=timeout_s)
            self.counts["sent"] += 1
            self.counts["bytes_sent"] += len(payload)

        self._through_faults(channel, send)

    def reply(self, query: Any, key: str, message: Message | bytes, *, channel: str | None = None,
              copies: int | None = None) -> None:
        """Answer a query from the main loop and finalize it (else the asker waits its timeout).

        On a faulty ``channel`` the reply may be dropped (the query is finalized with
        no reply), sent twice, or delayed (the query is held until then). It goes in
        ``copies`` copies (by default, on a ``channel``, as many as the asker asked for
        on ``key``: :meth:`publish_to`).
        """
        payload = message if isinstance(message, bytes) else message.to_msgpack()
        delays = self._delays(channel, key=key, copies=copies)

        def send() -> None:
            try:
                if PARTITION.active:
                    self.counts["dropped"] += 1
                    return
                for _ in delays:
                    self._reply_now(query, key, payload)
                    self.counts["sent"] += 1
                    self.counts["bytes_sent"] += len(payload)
            finally:
                self._finalize(query)

        if self.faults is None:
            send()
        else:
            self.faults.later(max(delays, default=0.0), send)

    def reply_error(self, query: Any, reason: str) -> None:
        try:
            self._reply_err_now(query, reason)
        finally:
            self._finalize(query)

    def no_reply(self, query: Any) -> None:
        """Finalize a query without an answer (a recovery ask for a message there is none of yet)."""
        self._finalize(query)

    # -------------------------------------------------------------- accounting
    def received(self) -> None:
        self.counts["received"] += 1

    def accept(self, decode: Callable[[], Any], *, query: Any = None) -> Any | None:
        """Count a received message and run ``decode`` (parse and validate it): what it returns.

        A :class:`DecodeError` is counted and logged as a rejection (:meth:`reject`), the ``query`` it came
        with (if any) answered with the reason, and None returned: every role handles a bad message here, once.
        """
        self.received()
        return self._checked(decode, query=query)

    def valid(self, check: Callable[[], Any], *, query: Any = None) -> bool:
        """Run ``check`` on a message already taken in (:meth:`accept`): False if it raised a :class:`DecodeError`,
        rejected as :meth:`accept` rejects."""
        return self._checked(lambda: check() or True, query=query) is not None

    def _checked(self, decode: Callable[[], Any], *, query: Any) -> Any | None:
        try:
            return decode()
        except DecodeError as exc:
            self.reject(str(exc))
            if query is not None:
                self.reply_error(query, str(exc))
            return None

    def accept_ask(self, request: Request) -> Ask | None:
        """A recovery ask taken in on a queryable (counted): the :class:`Ask`, or None for one that is not valid
        (rejected, with its reason, and answered with it). The caller grants its ``copies``
        (:meth:`common.net.recovery.Leases.grant`) once the key is one it publishes on."""
        return self.accept(lambda: Ask.from_msgpack(request.payload), query=request.query)

    def reject(self, reason: str) -> None:
        """Count an invalid message and log why: per kind of reason the first 3, then one line a second."""
        self.counts["rejected"] += 1
        kind = re.sub(r"\d+", "#", reason)[:64]  # the reason without its numbers
        logged, last, suppressed = self._reject_log.get(kind, (0, 0.0, 0))
        now = time.monotonic()
        if logged < 3 or now - last >= 1.0:
            more = f" (+{suppressed} more like it)" if suppressed else ""
            self.logger.warning("rejected a message: %s%s", reason, more)
            self._reject_log[kind] = (logged + 1, now, 0)
        else:
            self._reject_log[kind] = (logged, last, suppressed + 1)

    def late(self) -> None:
        self.counts["late"] += 1

    def asked_again(self) -> None:
        """A message asked for again otherwise than by :meth:`ask` (a sense query retried, a belief sent again
        for an overdue truth): it counts in ``asked`` as an ask does."""
        self.counts["asked"] += 1

    def recovered(self) -> None:
        """A message that came as the answer to a recovery ask was news (not a duplicate)."""
        self.counts["recovered"] += 1

    def duplicate(self) -> None:
        self.counts["dropped"] += 1

    def log(self, text: str) -> None:
        """A line of this role's log (``<role>: <text>`` on its stderr)."""
        self.logger.info("%s", text)

    def steps_begin(self) -> None:
        """Note that the run's steps begin here (once): ``step_cpu_s`` in the stats is this process's
        CPU time (every thread) from here on, start-up excluded."""
        if self._cpu_at_steps is None:
            self._cpu_at_steps = time.process_time()

    @property
    def cpu_at_steps(self) -> float | None:
        """This process's CPU time (every thread) when its steps began (None before)."""
        return self._cpu_at_steps

    def step_cpu_s(self) -> float | None:
        """This process's CPU time (every thread) since :meth:`steps_begin` (None before it)."""
        return None if self._cpu_at_steps is None else time.process_time() - self._cpu_at_steps

    def write_stats(self, path: str | None, **extra) -> None:
        if not path:
            return
        with open(path, "w", encoding="utf-8") as handle:
            json.dump({"name": self.name, "messages": self.counts, "step_cpu_s": self.step_cpu_s(),
                       "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, **extra}, handle)

    # -------------------------------------------------------------- joining
    def join(self, *, role: str, node_id: int | None, timeout_s: float, patient: bool = False) -> JoinReply:
        """Ask the server for the run config (retrying until it answers or ``timeout_s`` passes);
        ``patient``: a refusal is retried too, until ``timeout_s`` (a restarted process, whose
        previous incarnation the server may not have seen go yet)."""
        give_up = time.monotonic() + timeout_s
        request = JoinRequest(role=role, id=node_id, asker=uuid.uuid4().hex)  # one asker for every retry
        while True:
            oks, errors = self.query(self.keys.join(role, node_id), request, timeout_s=max(1.0, min(5.0, timeout_s)))
            refusals = [e for e in errors if e != "Timeout"]
            if refusals and (not patient or time.monotonic() >= give_up):
                raise RunError(f"the server refused to let {role} {node_id} join: {refusals[0][:200]}")
            for payload in oks:
                reply = self.accept(lambda payload=payload: _join_reply(payload, role=role, node_id=node_id))
                if reply is not None:
                    return reply
            if time.monotonic() >= give_up:
                raise RunError(f"no answer from the server on {self.keys.join(role, node_id)} within {timeout_s:.0f} s")
            time.sleep(0.1)  # start-up only: the server's queryable is not declared yet


def _join_reply(payload: bytes, *, role: str, node_id: int | None) -> JoinReply:
    reply = JoinReply.from_msgpack(payload)
    if reply.role != role or (node_id is not None and reply.id != node_id):
        raise DecodeError(f"join reply for {reply.role} {reply.id}, asked {role} {node_id}")
    return reply


# ------------------------------------------------------------------ on a zenoh session

class Node(Endpoint):
    """An :class:`Endpoint` on a zenoh session (:mod:`common.net.session` opens it)."""

    def __init__(self, session: zenoh.Session, keys: Keys, *, name: str, faults: MessageFaults | None = None,
                 logger: logging.Logger | None = None):
        super().__init__(keys, name=name, faults=faults, logger=logger)
        self.session = session
        self._publishers: dict[str, Any] = {}
        self._handles: list[Any] = []

    def subscribe(self, key: str, topic: str, *, remote_only: bool = False) -> None:
        put = self.inbox.put

        def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread: enqueue only
            put(Sample(topic, str(sample.key_expr), sample.payload.to_bytes()))

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._handles.append(self.session.declare_subscriber(key, on_sample, allowed_origin=origin))

    def queryable(self, key: str, topic: str) -> None:
        put = self.inbox.put

        def on_query(query: zenoh.Query) -> None:  # zenoh thread: enqueue only (replied by the main loop)
            put(Request(topic, query.payload.to_bytes() if query.payload is not None else b"", query,
                        str(query.key_expr)))

        self._handles.append(self.session.declare_queryable(key, on_query))

    def watch_alive(self) -> None:
        put = self.inbox.put

        def on_token(sample: zenoh.Sample) -> None:
            put(Liveliness(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._handles.append(
            self.session.liveliness().declare_subscriber(self.keys.alive_all, on_token, history=True)
        )

    def declare_alive(self, role: str, node_id: int = 0) -> None:
        self._handles.append(self.session.liveliness().declare_token(self.keys.alive(role, node_id)))

    def wait_queryable(self, key: str, *, timeout_s: float) -> bool:
        """Declarations travel on their own: a query sent before the answerer's declaration has reached
        this session gets no reply at all (zenoh routes a query only to the queryables it knows), which a
        searcher would take for a lost answer; so a member waits for the route first."""
        querier = self.session.declare_querier(key)
        try:
            give_up = time.monotonic() + timeout_s
            while not querier.matching_status.matching:
                if time.monotonic() > give_up:
                    return False
                time.sleep(0.002)
            return True
        finally:
            querier.undeclare()

    def query(self, key: str, message: Message, *, timeout_s: float) -> tuple[list[bytes], list[str]]:
        if PARTITION.active:  # cut off: no answer
            self.counts["dropped"] += 1
            time.sleep(min(timeout_s, 0.001))
            return [], []
        payload = message.to_msgpack()
        self.counts["sent"] += 1
        self.counts["bytes_sent"] += len(payload)
        oks, errors = [], []
        for reply in self.session.get(key, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                oks.append(reply.ok.payload.to_bytes())
                self.counts["bytes_received"] += len(oks[-1])
            else:
                errors.append(reply.err.payload.to_bytes().decode("utf-8", "replace"))
        return oks, errors

    def _get(self, key: str, payload: bytes, topic: str, *, timeout_s: float) -> None:
        put = self.inbox.put

        def on_reply(reply: zenoh.Reply) -> None:  # zenoh's own thread (not indirect): enqueue only
            if reply.ok is not None:
                put(Sample(topic, str(reply.ok.key_expr), reply.ok.payload.to_bytes(), True))

        self.session.get(key, handler=Callback(on_reply, indirect=False), payload=payload,
                         timeout=timeout_s)

    def _put(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key, express=True, congestion_control=zenoh.CongestionControl.BLOCK
            )
            self._publishers[key] = pub
        pub.put(payload)

    def _reply_now(self, query: zenoh.Query, key: str, payload: bytes) -> None:
        query.reply(key, payload)

    def _reply_err_now(self, query: zenoh.Query, reason: str) -> None:
        query.reply_err(reason.encode())

    def _finalize(self, query: zenoh.Query) -> None:
        query.drop()
