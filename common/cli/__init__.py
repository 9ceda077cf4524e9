"""The ``mts`` command line: one subcommand per module in :mod:`common.cli`.

Every error of the :class:`~common.errors.MtsError` hierarchy ends the command
with its one-line message on stderr and exit code 2. Log lines (:mod:`common.runtime.logs`)
go to stderr as ``mts <command>: <message>`` (``--log-level`` where a command has it).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from common import __version__
from common.errors import MtsError
from common.runtime import logs

# subcommand module names, in the order ``mts --help`` lists them
COMMANDS = ("sim", "run", "router", "compose", "train_target", "detectability", "campaign", "replay", "bench",
            "build_kernels", "security")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose refusals are one line on stderr (exit code 2), like every other error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mts", description="Multi-robot search for an evasive target under imperfect perception."
    )
    parser.add_argument("--version", action="version", version=f"mts {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"common.cli.{name}").add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    logs.setup(label=f"mts {args.command}", level=getattr(args, "log_level", logs.DEFAULT_LEVEL))
    try:
        return int(args.handler(args) or 0)
    except MtsError as exc:
        print(f"mts {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mts {args.command}: interrupted", file=sys.stderr)
        return 130

