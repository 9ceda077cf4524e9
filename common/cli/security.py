"""``mts security init DIR``: the credentials of secure mode (TLS, a certificate per role, access control).

``mts run --secure DIR`` (or each role's ``--secure DIR``) then uses them; see
:mod:`common.net.security` for what the folder holds and what each role may do.
``mts security add DIR --searchers N`` adds the missing credentials of searchers
0 .. N-1 with the folder's own CA (restart a running server to let them in).
``mts security compose DIR --file FILE`` writes a docker compose file of the secure swarm:
one service per role and per searcher, each with only its own credentials mounted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common.errors import ConfigError
from common.model.config import DEFAULTS
from common.net import security
from common.runtime import compose

compose_doc = compose.__doc__


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("security", help="make the credentials of secure mode", description=__doc__)
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    init = actions.add_parser("init", help="write a CA, one certificate per role and the manifest into DIR",
                              description=security.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    init.add_argument("dir", metavar="DIR", help="a new (or empty) folder")
    init.add_argument("--searchers", type=int, metavar="N", default=DEFAULTS["searchers"]["count"],
                      help="credentials for searchers 0 .. N-1 (default %(default)s)")
    init.add_argument("--host", action="append", default=[], metavar="NAME",
                      help="another name or address the server is reached at (repeatable; localhost, 127.0.0.1 "
                           "and server are always in)")
    init.add_argument("--router", action="append", default=[], metavar="NAME",
                      help="credentials for the router of host NAME too (mts router --name NAME; repeatable)")
    add = actions.add_parser("add", help="add searchers' credentials to DIR, signed by its own CA")
    add.add_argument("dir", metavar="DIR", help="a folder made by mts security init")
    add.add_argument("--searchers", type=int, metavar="N", required=True,
                     help="the folder then holds credentials for searchers 0 .. N-1")
    add.add_argument("--router", action="append", default=[], metavar="NAME",
                     help="credentials for the router of host NAME too (repeatable)")
    compose = actions.add_parser("compose", help="write a docker compose file of the secure swarm of DIR",
                                 description=compose_doc)
    compose.add_argument("dir", metavar="DIR", help="a folder made by mts security init")
    compose.add_argument("--file", required=True, metavar="FILE", help="the compose file to write")
    parser.set_defaults(handler=main, parser=parser)


def main(args: argparse.Namespace) -> int:
    if args.action not in ("init", "add", "compose"):
        args.parser.print_help()
        return 2
    if args.action == "compose":
        text = compose.compose_text(Path(args.dir))
        Path(args.file).write_text(text, encoding="utf-8")
        print(f"wrote {args.file}: server, target and searchers {security.searcher_ids(args.dir)}, each with only "
              f"its own credentials from {args.dir}. Run: MTS_OUT=$PWD/runs/secure docker-compose -f {args.file} up "
              "--abort-on-container-exit --exit-code-from server")
        return 0
    if args.searchers < 1:
        raise ConfigError(f"invalid --searchers {args.searchers}: must be an integer >= 1")
    directory, ids = Path(args.dir), list(range(args.searchers))
    if args.action == "add":
        written = security.add_searchers(directory, searcher_ids=ids, routers=args.router)
        print(f"wrote {len(written)} files to {directory}: it now holds credentials for searchers "
              f"0-{args.searchers - 1} (restart a running server to let new ones in)")
        return 0
    written = security.init(directory, searcher_ids=ids, hosts=args.host, routers=args.router)
    print(f"wrote {len(written)} files to {directory} (CA, server, target, searchers 0-{args.searchers - 1}); "
          f"keep {directory / 'ca.key'} secret. Use: mts run --secure {directory}")
    return 0
