"""Zenoh sessions of the roles (docs/decisions.md, "Topology"): hermetic configs, the router, its members.

- Sessions are hermetic: explicit endpoints, multicast scouting off, a short
  liveliness lease (``LEASE_MS``) so a frozen process is noticed in about a second.
- The server's session is the router. A searcher or the target on the server's
  host (a loopback endpoint) is a *peer* that also listens on loopback, so zenoh's
  gossip links the roles directly and coverage, sense queries and their answers
  skip the hop through the router (:func:`open_member_session`); elsewhere, and
  always in secure mode, it is a client of the router.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import zenoh

from common.errors import RunError
from common.net import security

log = logging.getLogger("mts.session")  # common.runtime.logs sets up the "mts" loggers

LEASE_MS = 1000
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LOOPBACK_HOSTS = {"127.0.0.1": "127.0.0.1", "localhost": "127.0.0.1", "[::1]": "[::1]"}  # -> its listen host
PEER_RETRY = {"period_init_ms": 50, "period_max_ms": 1000, "period_increase_factor": 2}


def session_config(*, mode: str, listen: Iterable[str] = (), connect: Iterable[str] = (),
                   lease_ms: int = LEASE_MS, adminspace: bool = False, peer_retry: bool = False,
                   options: dict[str, Any] | None = None) -> zenoh.Config:
    """A hermetic zenoh config (values are JSON5 text, hence ``json.dumps``); ``peer_retry``: a
    peer re-tries its ``connect`` endpoints every 50 ms at first (zenoh's default is 1 s);
    ``options``: more entries (the TLS and access control of :func:`common.net.security.zenoh_options`)."""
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


LINKS = ("auto", "client")  # a member's --link (common.runtime.launcher.PEER_MESH_MAX says when mts run picks client)


def open_member_session(*, connect: list[str], listen: list[str], retry_s: float,
                        secure: dict[str, Any] | None = None, link: str = "auto") -> zenoh.Session:
    """The session of a searcher or the target, connected to the server's router at ``connect``.

    With the router on this host (loopback ``connect``, no ``listen`` given) it is a
    peer listening on a free loopback port: the roles then link to each other
    directly, which takes the router hop out of the coverage and sense messages
    (about 0.8 ms a step on E1, 2 cores). A peer's ``open`` does not fail while the
    router is not up yet: it links in the background (retried every 50 ms, like a
    client's ``open``), and the join retries meanwhile. Otherwise, and always in secure
    mode (``secure``: the role's TLS options; the router enforces the access rules only
    on what passes through it), and with ``link = "client"``, a client of the router.
    """
    local = None if member_mode(connect=connect, listen=listen, secure=bool(secure), link=link) == "client" \
        else _loopback_listen(connect)
    if local is None:
        # a client re-links to its router every 50 ms at first, too: back within a second of a restarted router
        return open_session(mode="client", connect=connect, listen=listen, retry_s=retry_s, options=secure,
                            peer_retry=True)
    return open_session(mode="peer", connect=connect, listen=[local], peer_retry=True)


def member_mode(*, connect: list[str], listen: list[str], secure: bool, link: str) -> str:
    """``peer`` or ``client``: the zenoh mode :func:`open_member_session` opens a member's session in."""
    if listen or secure or link == "client" or _loopback_listen(connect) is None:
        return "client"
    return "peer"


@dataclass(frozen=True)
class Endpoints:
    """A role's zenoh endpoints and links, built once from its command line (:func:`common.runtime.args.endpoints_of`):
    in secure mode (``secure``: the credentials folder of ``--secure DIR``) the ``tcp/`` ones are ``tls/`` ones."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    link: str = "auto"  # a member's --link
    secure: str | None = None

    @property
    def mode(self) -> str:
        """A member's zenoh mode: ``peer`` or ``client`` (:func:`member_mode`)."""
        return member_mode(connect=list(self.connect), listen=list(self.listen), secure=self.secure is not None,
                           link=self.link)


def secure_options(endpoints: Endpoints, *, role: str, node_id: int | None = None) -> dict[str, Any] | None:
    """The zenoh options (TLS, and the router's access control) of ``--secure DIR`` for this role; None without it."""
    if endpoints.secure is None:
        return None
    return security.zenoh_options(endpoints.secure, role=role, node_id=node_id)


def open_member(endpoints: Endpoints, *, role: str, node_id: int | None, retry_s: float) -> zenoh.Session:
    """:func:`open_member_session` of a searcher or the target at ``endpoints``."""
    return open_member_session(connect=list(endpoints.connect), listen=list(endpoints.listen), retry_s=retry_s,
                               secure=secure_options(endpoints, role=role, node_id=node_id), link=endpoints.link)


def close_session(session: zenoh.Session) -> None:
    """Close ``session``. A close that times out (``close operation timed out``: zenoh #2675, seen here on a
    machine loaded with 60 processes) is logged, not raised: the role's work is done by then, and its exit
    code must say how the run went, not how the goodbye did. Logged to ``mts.net`` (the role's label, from
:mod:`common.runtime.logs`)."""
    try:
        session.close()
    except zenoh.ZError as exc:
        logging.getLogger("mts.net").warning(
            "closing the zenoh session: %s", str(exc).splitlines()[0][:200] if str(exc) else "failed")


def listen_locators(session: zenoh.Session) -> list[str]:
    """The locators a router actually listens on (after ``tcp/...:0``); needs the admin space."""
    for reply in session.get(f"@/{session.zid()}/router", timeout=5.0):
        if reply.ok is not None:
            return list(json.loads(reply.ok.payload.to_string())["locators"])
    raise RunError("the router did not report its listen locators")
