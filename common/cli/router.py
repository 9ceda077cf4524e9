"""``mts router``: the zenoh router of one host, meshed with the other hosts' routers (docs/hosts.md, "The mesh").

The roles of a host are clients of its router (``--connect`` to one of its ``--listen``
endpoints, ``--link client``); the routers link to each other over the ``--connect``
endpoints they are given (the server's router, or the other hosts' routers). The
session is hermetic like every other (explicit endpoints, multicast scouting off) and
gossip is off too: the mesh is exactly the links the routers are given
(docs/hosts.md, "Mesh settings"). With ``--secure DIR`` the router listens and connects
with its own certificate (``router-<name>``, from ``mts security init --router NAME``)
and enforces the access rules on the clients linked to it.

On stdout, the launcher's line protocol (:mod:`common.runtime.lineproto`): ``listening
<locator> ...`` once it listens (the actual locators: port 0 is a free port), then
``ready`` once it links to as many routers as it was given ``--connect`` endpoints.
It runs until SIGINT or SIGTERM, then closes its session and exits 0.
"""

from __future__ import annotations

import argparse
import signal
import socket
import threading

from common.contract.hostsfile import check_host_name
from common.net import security
from common.net.session import DEFAULT_ENDPOINT, close_session, listen_locators, open_session
from common.runtime import logs
from common.runtime.lineproto import LineWriter
from common.runtime.role import die_with_parent

# no gossip; and a mesh link re-tried as a peer's is (session.PEER_RETRY: every 50 ms at first, at most every
# second), so a restarted router, or one whose host was cut off, is back in the mesh within a second of being able
MESH_OPTIONS = {"scouting/gossip/enabled": False}
POLL_S = 0.05  # how often it looks at its links to other routers (for the log and ``ready``; a mesh link up
# for a short run only must still be seen and logged: a 25-step run on a quiet machine was over within 0.25 s)

log = logs.logger("router")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("router", help="run the zenoh router of one host (a mesh of hosts)",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help=f"an endpoint this host's roles connect to (repeatable; default {DEFAULT_ENDPOINT}; "
                             "port 0: a free one)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="another host's router (or the server) to link to (repeatable; default none)")
    parser.add_argument("--secure", metavar="DIR",
                        help="secure mode: TLS with this router's certificate router-<name> from DIR, and the "
                             "access rules enforced on its clients; tcp/ endpoints become tls/")
    parser.add_argument("--name", default=None, metavar="HOST",
                        help="this host's name: the router's identity in logs and its certificate in secure mode "
                             "(default: the host name)")
    logs.add_log_level_arg(parser)
    parser.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    name = check_host_name(args.name or socket.gethostname().split(".")[0])
    listen, connect = args.listen or [DEFAULT_ENDPOINT], list(args.connect)
    options = dict(MESH_OPTIONS)
    if args.secure:
        listen = [security.secure_endpoint(e) for e in listen]
        connect = [security.secure_endpoint(e) for e in connect]
        options.update(security.zenoh_options(args.secure, role="router", name=name))
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    die_with_parent()
    session = open_session(mode="router", listen=listen, connect=connect, adminspace=True, peer_retry=True,
                           options=options)
    try:
        lines = LineWriter(with_status=False)
        locators = listen_locators(session)
        lines.listening(locators)
        log.info("router %s listening on %s, linking to %s", name, " ".join(locators), " ".join(connect) or "none")
        linked: set[str] = set()
        ready = False
        while not stop.wait(POLL_S):
            now = {str(zid) for zid in session.info.routers_zid()}
            for zid in sorted(now - linked):
                log.info("linked to router %s", zid)
            for zid in sorted(linked - now):
                log.warning("lost the link to router %s", zid)
            linked = now
            if not ready and len(linked) >= len(connect):
                ready = True
                lines.ready()
    finally:
        close_session(session)
    log.info("router %s stopped", name)
    return 0
