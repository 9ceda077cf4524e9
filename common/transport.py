"""The zenoh edge shared by every role: session config, publish / subscribe / query, counters.

- Sessions are hermetic: explicit endpoints, multicast scouting off, a short
  liveliness lease (``LEASE_MS``) so a frozen process is noticed in about a second.
- The server's session is the router. A searcher or the target on the server's
  host (a loopback endpoint) is a *peer* that also listens on loopback, so zenoh's
  gossip links the roles directly and coverage, sense queries and their answers
  skip the hop through the router (:func:`open_member_session`); elsewhere it is a
  client of the router.
- Zenoh callbacks only put ``(tag, ...)`` tuples on :attr:`Node.inbox`; each
  role's main loop drains it (one thread owns all state, no locks). One slow
  callback would stall the whole session (notes A7), so they do no work.
- Publications are ``express`` (no batching delay) with ``BLOCK`` congestion
  control: protocol messages are few and must not be dropped by the transport.
- Counters (``sent``, ``received``, ``dropped``, ``rejected``, ``late``, and the
  payload ``bytes_sent``, a publication counted once however many receive it) are kept
  per process and end up in ``summary.json``; a rejected message is logged with
  its reason (rate-limited) and never changes the run.
"""

from __future__ import annotations

import heapq
import json
import math
import queue
import re
import sys
import time
import zlib
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import zenoh

from common import config as config_mod
from common.errors import ConfigError, DecodeError, RunError
from common.keys import ROLES, Keys
from common.messages import JoinReply, JoinRequest, Message

LEASE_MS = 1000
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LOOPBACK_HOSTS = {"127.0.0.1": "127.0.0.1", "localhost": "127.0.0.1", "[::1]": "[::1]"}  # -> its listen host
PEER_RETRY = {"period_init_ms": 50, "period_max_ms": 1000, "period_increase_factor": 2}
COUNTERS = ("sent", "received", "dropped", "rejected", "late", "bytes_sent")  # bytes_sent: payload bytes


def session_config(*, mode: str, listen: Iterable[str] = (), connect: Iterable[str] = (),
                   lease_ms: int = LEASE_MS, adminspace: bool = False, peer_retry: bool = False,
                   options: dict[str, Any] | None = None) -> zenoh.Config:
    """A hermetic zenoh config (values are JSON5 text, hence ``json.dumps``); ``peer_retry``: a
    peer re-tries its ``connect`` endpoints every 50 ms at first (zenoh's default is 1 s);
    ``options``: more entries (the TLS and access control of :func:`common.security.zenoh_options`)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms)))
    if adminspace:
        conf.insert_json5("adminspace/enabled", "true")
    if peer_retry:
        conf.insert_json5("connect/retry", json.dumps(PEER_RETRY))
    for key, value in (options or {}).items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def open_session(*, retry_s: float = 0.0, **conf) -> zenoh.Session:
    """``zenoh.open(session_config(**conf))``; a client retries for ``retry_s`` seconds while its
    router is not up yet (a fresh config each time: ``zenoh.open`` consumes it)."""
    give_up = time.monotonic() + retry_s
    while True:
        try:
            return zenoh.open(session_config(**conf))
        except zenoh.ZError as exc:
            if time.monotonic() >= give_up:
                raise RunError(f"cannot open a zenoh session: {str(exc).splitlines()[0][:200]}") from None
            time.sleep(0.05)  # start-up only: the router is still starting


def _loopback_listen(endpoints: Iterable[str]) -> str | None:
    """``tcp/<loopback>:0`` when every endpoint is TCP on a loopback address, else None."""
    hosts = set()
    for endpoint in endpoints:
        proto, _, address = endpoint.partition("/")
        host = address.rpartition(":")[0]
        if proto != "tcp" or host not in LOOPBACK_HOSTS:
            return None
        hosts.add(LOOPBACK_HOSTS[host])
    return f"tcp/{hosts.pop()}:0" if len(hosts) == 1 else None


def open_member_session(*, connect: list[str], listen: list[str], retry_s: float,
                        secure: dict[str, Any] | None = None) -> zenoh.Session:
    """The session of a searcher or the target, connected to the server's router at ``connect``.

    With the router on this host (loopback ``connect``, no ``listen`` given) it is a
    peer listening on a free loopback port: the roles then link to each other
    directly, which takes the router hop out of the coverage and sense messages
    (about 0.8 ms a step on E1, 2 cores). A peer's ``open`` does not fail while the
    router is not up yet: it links in the background (retried every 50 ms, like a
    client's ``open``), and the join retries meanwhile. Otherwise, and always in secure
    mode (``secure``: the role's TLS options; the router enforces the access rules only
    on what passes through it), a client of the router.
    """
    local = None if listen or secure else _loopback_listen(connect)
    if local is None:
        return open_session(mode="client", connect=connect, listen=listen, retry_s=retry_s, options=secure)
    return open_session(mode="peer", connect=connect, listen=[local], peer_retry=True)


def secure_args(args, *, role: str, node_id: int | None = None) -> dict[str, Any] | None:
    """The zenoh options of ``--secure DIR`` for this role (None without it); its ``--listen``
    and ``--connect`` endpoints are made TLS ones in place."""
    if not args.secure:
        return None
    from common import security  # noqa: PLC0415

    options = security.zenoh_options(args.secure, role=role, node_id=node_id)
    args.listen = [security.secure_endpoint(e) for e in args.listen]
    args.connect = [security.secure_endpoint(e) for e in args.connect]
    return options


def open_member(args, *, role: str, node_id: int | None, retry_s: float) -> zenoh.Session:
    """:func:`open_member_session` from a searcher's or the target's command line: ``--connect``
    (default :data:`DEFAULT_ENDPOINT`), ``--listen`` and ``--secure``."""
    args.connect = args.connect or [DEFAULT_ENDPOINT]
    secure = secure_args(args, role=role, node_id=node_id)
    return open_member_session(connect=args.connect, listen=args.listen, retry_s=retry_s, secure=secure)


def listen_locators(session: zenoh.Session) -> list[str]:
    """The locators a router actually listens on (after ``tcp/...:0``); needs the admin space."""
    for reply in session.get(f"@/{session.zid()}/router", timeout=5.0):
        if reply.ok is not None:
            return list(json.loads(reply.ok.payload.to_string())["locators"])
    raise RunError("the router did not report its listen locators")


def add_endpoint_args(parser, *, server: bool) -> None:
    parser.add_argument("--run-id", default="default", help="run id: the key prefix is mts/v1/<run_id>/")
    if server:
        parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                            help=f"endpoint this router listens on (default {DEFAULT_ENDPOINT}; port 0: a free one)")
        parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                            help="other routers to connect to (none by default)")
    else:
        parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                            help=f"the server's endpoint (default {DEFAULT_ENDPOINT})")
        parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                            help="endpoints this role also listens on, as a client of the router (default: with "
                                 "the server on this host, a free loopback port, to link the roles directly)")
        parser.add_argument("--wait-server-s", type=float, default=0.0, metavar="S",
                            help="when the server's liveliness token goes, wait up to S seconds for it to come "
                                 "back (a restarted server) before giving up (default 0: give up at once)")
    parser.add_argument("--secure", metavar="DIR",
                        help="secure mode: TLS with this role's certificate from DIR (mts security init) and, on the "
                             "server, access control; tcp/ endpoints become tls/")
    parser.add_argument("--stats", metavar="FILE.json", help="write this process's message counters here at exit")
    parser.add_argument("--faults", metavar="FILE.toml", help="seeded message faults ([messages.<channel>])")


class Node:
    """One process's view of the run: its session, keys, inbox and counters."""

    def __init__(self, session: zenoh.Session, keys: Keys, *, name: str, faults: "MessageFaults | None" = None,
                 log=None):
        self.session = session
        self.keys = keys
        self.name = name
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.faults: MessageFaults | None = faults
        self._log = log or sys.stderr
        self._publishers: dict[str, Any] = {}
        self._handles: list[Any] = []
        self._reject_log: dict[str, tuple[int, float, int]] = {}  # kind -> (lines, last time, not logged)
        self._cpu_at_steps: float | None = None  # process CPU time when the steps began
        self.wait_server_s = 0.0  # a member: how long a lost server may take to come back
        self._server_lost_at: float | None = None

    # -------------------------------------------------------------- receiving
    def subscribe(self, key: str, tag: str, *, remote_only: bool = False) -> None:
        """Samples on ``key`` as ``(tag, key, payload)``; ``remote_only``: not this session's own
        publications (a searcher's coverage, which it would only drop)."""
        put = self.inbox.put

        def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread: enqueue only
            put((tag, str(sample.key_expr), sample.payload.to_bytes()))

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        self._handles.append(self.session.declare_subscriber(key, on_sample, allowed_origin=origin))

    def queryable(self, key: str, tag: str) -> None:
        put = self.inbox.put

        def on_query(query: zenoh.Query) -> None:  # zenoh thread: enqueue only (replied by the main loop)
            put((tag, query))

        self._handles.append(self.session.declare_queryable(key, on_query))

    def watch_alive(self, tag: str = "alive") -> None:
        """Liveliness changes (and the tokens already alive) as ``(tag, key, alive: bool)``."""
        put = self.inbox.put

        def on_token(sample: zenoh.Sample) -> None:
            put((tag, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._handles.append(
            self.session.liveliness().declare_subscriber(self.keys.alive_all, on_token, history=True)
        )

    def liveliness(self, key: str, alive: bool) -> tuple[str, int] | None:
        """``(role, id)`` of a liveliness change seen by :meth:`watch_alive`, or None for a key that is
        not one of this run's (rejected, with its reason)."""
        try:
            return self.keys.parse_alive(key)
        except DecodeError as exc:
            self.reject(str(exc))
            return None

    def member_liveliness(self, key: str, alive: bool) -> tuple[str, int] | None:
        """:meth:`liveliness` for a searcher or the target, which cannot go on without the server:
        :class:`RunError` when the server's token goes."""
        change = self.liveliness(key, alive)
        if change is None or change[0] != "server":
            return change
        if alive and self._server_lost_at is not None:
            self.log(f"the server is back after {time.monotonic() - self._server_lost_at:.1f} s")
            self._server_lost_at = None
        elif not alive and self.wait_server_s <= 0:
            raise RunError("lost the server: its liveliness token went (it died, or this process was frozen "
                           "or cut off)")
        elif not alive:
            self.log(f"lost the server; waiting up to {self.wait_server_s:g} s for it to come back")
            self._server_lost_at = time.monotonic()
        return change

    def wait_queryable(self, key: str, *, timeout_s: float) -> bool:
        """Wait until this session sees a queryable for ``key``; False at the timeout.

        Declarations travel on their own: a query sent before the answerer's declaration has reached
        this session gets no reply at all (``notes/zenoh-rerun.md`` A3), which a searcher would take for
        a lost answer."""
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

    def declare_alive(self, role: str, node_id: int = 0) -> None:
        """Declare this process's liveliness token (after every subscriber: it means 'ready')."""
        self._handles.append(self.session.liveliness().declare_token(self.keys.alive(role, node_id)))

    def next_event(self, timeout_s: float | None):
        """The next inbox entry, or None after ``timeout_s`` (None: wait forever).

        A member that lost the server (:meth:`member_liveliness`) waits at most until
        ``wait_server_s`` has passed since, then raises :class:`RunError`."""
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
        try:
            if timeout_s is None:
                return self.inbox.get()
            return self.inbox.get(timeout=max(timeout_s, 0.0))
        except queue.Empty:
            return None

    # -------------------------------------------------------------- sending
    def publish(self, key: str, message: Message, *, channel: str | None = None) -> None:
        payload = message.to_msgpack()
        if self.faults is None or channel is None:
            self._send_now(key, payload)
            return
        delays = self.faults.plan(channel)
        if not delays:
            self.counts["dropped"] += 1
        for delay_s in delays:
            self.faults.later(delay_s, lambda: self._send_now(key, payload))

    def _send_now(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key, express=True, congestion_control=zenoh.CongestionControl.BLOCK
            )
            self._publishers[key] = pub
        pub.put(payload)
        self.counts["sent"] += 1
        self.counts["bytes_sent"] += len(payload)

    def query(self, key: str, message: Message, *, timeout_s: float) -> tuple[list[bytes], list[str]]:
        """``(ok payloads, error texts)`` of the replies to a query (both empty when nobody answers;
        a timeout is the error text ``Timeout``)."""
        payload = message.to_msgpack()
        self.counts["sent"] += 1
        self.counts["bytes_sent"] += len(payload)
        oks, errors = [], []
        for reply in self.session.get(key, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                oks.append(reply.ok.payload.to_bytes())
            else:
                errors.append(reply.err.payload.to_bytes().decode("utf-8", "replace"))
        return oks, errors

    def reply(self, query: zenoh.Query, key: str, message: Message, *, channel: str | None = None) -> None:
        """Answer a query from the main loop and finalize it (else the asker waits its timeout).

        On a faulty ``channel`` the reply may be dropped (the query is finalized with
        no reply), sent twice, or delayed (the query is held until then).
        """
        payload = message.to_msgpack()
        delays = [0.0] if self.faults is None or channel is None else self.faults.plan(channel)
        if not delays:
            self.counts["dropped"] += 1

        def send() -> None:
            try:
                for _ in delays:
                    query.reply(key, payload)
                    self.counts["sent"] += 1
                    self.counts["bytes_sent"] += len(payload)
            finally:
                query.drop()

        if self.faults is None:
            send()
        else:
            self.faults.later(max(delays, default=0.0), send)

    def reply_error(self, query: zenoh.Query, reason: str) -> None:
        try:
            query.reply_err(reason.encode())
        finally:
            query.drop()

    # -------------------------------------------------------------- accounting
    def received(self) -> None:
        self.counts["received"] += 1

    def accept(self, decode: Callable[[], Any]) -> Any | None:
        """Count a received message and run ``decode`` (parse and validate it).

        A :class:`DecodeError` is counted and logged as a rejection (:meth:`reject`)
        and None returned: every role handles a bad message here, once.
        """
        self.received()
        try:
            return decode()
        except DecodeError as exc:
            self.reject(str(exc))
            return None

    def reject(self, reason: str) -> None:
        """Count an invalid message and log why: per kind of reason the first 3, then one line a second."""
        self.counts["rejected"] += 1
        kind = re.sub(r"\d+", "#", reason)[:64]  # the reason without its numbers
        logged, last, suppressed = self._reject_log.get(kind, (0, 0.0, 0))
        now = time.monotonic()
        if logged < 3 or now - last >= 1.0:
            more = f" (+{suppressed} more like it)" if suppressed else ""
            print(f"{self.name}: rejected a message: {reason}{more}", file=self._log, flush=True)
            self._reject_log[kind] = (logged + 1, now, 0)
        else:
            self._reject_log[kind] = (logged, last, suppressed + 1)

    def late(self) -> None:
        self.counts["late"] += 1

    def duplicate(self) -> None:
        self.counts["dropped"] += 1

    def log(self, text: str) -> None:
        print(f"{self.name}: {text}", file=self._log, flush=True)

    def steps_begin(self) -> None:
        """Note that the run's steps begin here (once): ``step_cpu_s`` in the stats is this process's
        CPU time (every thread) from here on, start-up excluded."""
        if self._cpu_at_steps is None:
            self._cpu_at_steps = time.process_time()

    def step_cpu_s(self) -> float | None:
        """This process's CPU time (every thread) since :meth:`steps_begin` (None before it)."""
        return None if self._cpu_at_steps is None else time.process_time() - self._cpu_at_steps

    def write_stats(self, path: str | None, **extra) -> None:
        if not path:
            return
        with open(path, "w", encoding="utf-8") as handle:
            json.dump({"name": self.name, "messages": self.counts, "step_cpu_s": self.step_cpu_s(), **extra}, handle)

    # -------------------------------------------------------------- joining
    def join(self, *, role: str, node_id: int | None, timeout_s: float, patient: bool = False) -> JoinReply:
        """Ask the server for the run config (retrying until it answers or ``timeout_s`` passes);
        ``patient``: a refusal is retried too, until ``timeout_s`` (a restarted process, whose
        previous incarnation the server may not have seen go yet)."""
        give_up = time.monotonic() + timeout_s
        request = JoinRequest(role=role, id=node_id)
        while True:
            oks, errors = self.query(self.keys.join, request, timeout_s=max(1.0, min(5.0, timeout_s)))
            refusals = [e for e in errors if e != "Timeout"]
            if refusals and (not patient or time.monotonic() >= give_up):
                raise RunError(f"the server refused to let {role} {node_id} join: {refusals[0][:200]}")
            for payload in oks:
                self.received()
                try:
                    reply = JoinReply.from_msgpack(payload)
                except DecodeError as exc:
                    self.reject(str(exc))
                    continue
                if reply.role != role or (node_id is not None and reply.id != node_id):
                    self.reject(f"join reply for {reply.role} {reply.id}, asked {role} {node_id}")
                    continue
                return reply
            if time.monotonic() >= give_up:
                raise RunError(f"no answer from the server on {self.keys.join} within {timeout_s:.0f} s")
            time.sleep(0.1)  # start-up only: the server's queryable is not declared yet


# ------------------------------------------------------------------ message faults (DESIGN 7)

FAULT_CHANNELS = ("belief", "coverage", "report", "sense")
PROCESS_FAULT_KEYS = ("role", "id", "kill_at_step", "pause_at_step", "pause_steps", "restart_after_s")
REORDER_HOLD_MS = 20.0


def read_faults_file(path: str) -> tuple[dict[str, dict[str, float]], list[dict]]:
    """``--faults FILE`` (TOML): ``[messages.<channel>]`` tables and ``[[process]]`` entries, validated."""
    raw = config_mod.load_file(path)
    unknown = sorted(set(raw) - {"messages", "process"})
    if unknown:
        raise ConfigError(f"{path}: unknown table {unknown[0]!r}; allowed: messages, process")
    messages: dict[str, dict[str, float]] = {}
    for channel, table in (raw.get("messages") or {}).items():
        if channel not in FAULT_CHANNELS:
            raise ConfigError(f"{path}: messages.{channel}: unknown channel; allowed: {', '.join(FAULT_CHANNELS)}")
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: messages.{channel} must be a table")
        spec = {"drop": 0.0, "delay_ms": 0.0, "jitter_ms": 0.0, "duplicate": 0.0, "reorder": 0.0}
        for key, value in table.items():
            if key not in spec:
                raise ConfigError(f"{path}: messages.{channel}.{key}: unknown key; allowed: {', '.join(spec)}")
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            if not ok or value < 0 or (not key.endswith("_ms") and value > 1):
                allowed = "a number >= 0" if key.endswith("_ms") else "a probability in [0, 1]"
                raise ConfigError(f"invalid faults: messages.{channel}.{key} = {value!r}: must be {allowed}")
            spec[key] = float(value)
        messages[channel] = spec
    processes = raw.get("process") or []
    if not isinstance(processes, list):
        raise ConfigError(f"{path}: process must be a list of [[process]] tables")
    for n, entry in enumerate(processes):
        where = f"process[{n}]"
        bad = sorted(set(entry) - set(PROCESS_FAULT_KEYS)) if isinstance(entry, dict) else ["<not a table>"]
        if bad:
            raise ConfigError(f"{path}: {where}.{bad[0]}: unknown key; allowed: {', '.join(PROCESS_FAULT_KEYS)}")
        if entry.get("role") not in ROLES:
            raise ConfigError(f"invalid faults: {where}.role = {entry.get('role')!r}: must be one of {', '.join(ROLES)}")
        if entry["role"] == "searcher" and not isinstance(entry.get("id"), int):
            raise ConfigError(f"invalid faults: {where}.id = {entry.get('id')!r}: a searcher entry needs its integer id")
        if "restart_after_s" in entry:
            after_s = entry["restart_after_s"]
            if not isinstance(after_s, (int, float)) or isinstance(after_s, bool) or not 0 <= after_s <= 3600:
                raise ConfigError(f"invalid faults: {where}.restart_after_s = {after_s!r}: must be seconds in [0, 3600]")
            if entry.get("kill_at_step") is None:
                raise ConfigError(f"invalid faults: {where}.restart_after_s: restarts a killed process; "
                                  "it needs kill_at_step")
        for key in ("kill_at_step", "pause_at_step", "pause_steps"):
            value = entry.get(key)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 0):
                raise ConfigError(f"invalid faults: {where}.{key} = {value!r}: must be an integer >= 0")
        if ("pause_at_step" in entry) != ("pause_steps" in entry):
            raise ConfigError(f"invalid faults: {where}: pause_at_step and pause_steps go together")
    return messages, processes


class MessageFaults:
    """Seeded message faults of one process, applied where it sends (publishes, and sense replies).

    For every message on a faulty channel: dropped with probability ``drop``;
    otherwise sent once, or twice with probability ``duplicate``; each copy
    after ``delay_ms`` plus a uniform ``[0, jitter_ms]``; with probability
    ``reorder`` a copy is held ``delay_ms + jitter_ms + 20 ms`` longer so that
    later messages overtake it. The stream is seeded by the run's seed and the
    process's name, so a process draws the same faults for the same messages.
    Delayed sends are released by the owner's main loop (:meth:`Node.next_event`).
    """

    def __init__(self, spec: dict[str, dict[str, float]], *, seed: int, name: str):
        self.spec = spec
        self.rng = np.random.default_rng([int(seed), zlib.crc32(name.encode())])
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = 0

    def plan(self, channel: str) -> list[float]:
        """Delays in seconds, one per copy to send (empty: drop the message)."""
        f = self.spec.get(channel)
        if f is None:
            return [0.0]
        rng = self.rng
        if f["drop"] and rng.random() < f["drop"]:
            return []
        copies = 2 if f["duplicate"] and rng.random() < f["duplicate"] else 1
        delays = []
        for _ in range(copies):
            delay_ms = f["delay_ms"] + (rng.uniform(0.0, f["jitter_ms"]) if f["jitter_ms"] else 0.0)
            if f["reorder"] and rng.random() < f["reorder"]:
                delay_ms += f["delay_ms"] + f["jitter_ms"] + REORDER_HOLD_MS
            delays.append(delay_ms / 1000.0)
        return delays

    def later(self, delay_s: float, action: Callable[[], None]) -> None:
        if delay_s <= 0:
            action()
            return
        self._seq += 1
        heapq.heappush(self._heap, (time.monotonic() + delay_s, self._seq, action))

    def release_due(self) -> None:
        now = time.monotonic()
        while self._heap and self._heap[0][0] <= now:
            heapq.heappop(self._heap)[2]()

    def next_due_s(self) -> float | None:
        return None if not self._heap else max(0.0, self._heap[0][0] - time.monotonic())


def load_faults(path: str | None, *, seed: int, name: str) -> MessageFaults | None:
    """The message-fault layer of ``--faults FILE`` for one process (None without a file or faults)."""
    if not path:
        return None
    messages, _ = read_faults_file(path)
    return MessageFaults(messages, seed=seed, name=name) if messages else None
