"""Command-line arguments the commands and the role processes share (docs/contracts.md, "Command line").

``--config``/``--set``/``--seed`` (every command), the endpoints, ``--secure``,
``--stats`` and ``--faults`` of a role, and ``--record``/``--recording-id``.
"""

from __future__ import annotations

import argparse

from common.contract import configfile
from common.contract.rundir import RECORDING_ID_ENV
from common.net.session import DEFAULT_ENDPOINT, LINKS


def add_config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE.toml", help="TOML config file (see README: Configuration)")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override one config key with a TOML value, e.g. --set grid=[5,5] --set searchers.count=4",
    )
    parser.add_argument("--seed", type=int, default=None, help="the run's one integer seed")


def resolve_config(args: argparse.Namespace) -> dict:
    """The resolved config of ``--config``, ``--set`` and ``--seed``."""
    return configfile.load(args.config, overrides=args.overrides, seed=args.seed)


def add_endpoint_args(parser, *, server: bool) -> None:
    parser.add_argument("--run-id", default="default", help="run id: the key prefix is mts/v2/<run_id>/")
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
        parser.add_argument("--link", choices=LINKS, default="auto",
                            help="auto (default): with the server on this host, a zenoh peer linked directly to the "
                                 "other roles; client: a client of the server's router only (mts run picks it for "
                                 "a big team: a full mesh of peers costs more than the router's hop)")
        parser.add_argument("--wait-server-s", type=float, default=0.0, metavar="S",
                            help="when the server's liveliness token goes, wait up to S seconds for it to come "
                                 "back (a restarted server, or the link back after this process was frozen or cut "
                                 "off past the liveliness lease) before giving up (default 0: give up at once; mts "
                                 "run and mts compose give every member network.join_timeout_ms at least)")
    parser.add_argument("--secure", metavar="DIR",
                        help="secure mode: TLS with this role's certificate from DIR (mts security init) and, on the "
                             "server, access control; tcp/ endpoints become tls/")
    parser.add_argument("--stats", metavar="FILE.json", help="write this process's message counters here at exit")
    parser.add_argument("--faults", metavar="FILE.toml", help="seeded message faults ([messages.<channel>])")

def add_record_args(parser) -> None:
    """``--record DIR`` and ``--recording-id ID``: a role's part of the run's Rerun recording
    (docs/recording.md, "Parts and the merge")."""
    parser.add_argument("--record", metavar="DIR",
                        help="write this process's part of the run's Rerun recording to "
                             "DIR/recording/<role>[-<id>].rrd, flushed every step (`mts replay DIR` merges "
                             "the parts); default: no recording")
    parser.add_argument("--recording-id", metavar="ID",
                        help=f"the recording id every process of the run shares (default: ${RECORDING_ID_ENV}, "
                             "else one derived from --run-id, so roles started by hand with the same "
                             "--run-id share a recording)")
