"""Logging for every process of a run: one format, a logger per role, ``--log-level``.

A role's log lines go to its stderr (``mts run`` sends it to ``logs/<role>[-<id>].log``) as
``<role>: <message>``, the label the role was set up with. What a command prints as its
*output* (a table, a verdict) is not logging and stays on stdout; the launcher's line
protocol has its own writer (:mod:`common.runtime.lineproto`).
"""

from __future__ import annotations

import argparse
import logging
import sys

LEVELS = ("debug", "info", "warning", "error")
DEFAULT_LEVEL = "info"
ROOT = "mts"


def logger(name: str) -> logging.Logger:
    """The logger of one part of the program (``logger("server")`` -> ``mts.server``)."""
    return logging.getLogger(f"{ROOT}.{name}")


def add_log_level_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--log-level", choices=LEVELS, default=DEFAULT_LEVEL,
                        help=f"the least severe log lines written to stderr (default {DEFAULT_LEVEL})")


class _Stderr(logging.StreamHandler):
    """A handler that writes to ``sys.stderr`` as it is when a record is written (a test may replace it)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler.__init__ sets it; the property always reads sys.stderr
        pass


def setup(*, label: str, level: str = DEFAULT_LEVEL, stream=None) -> None:
    """Send every ``mts.*`` record of ``level`` or above to ``stream`` (stderr) as ``<label>: <message>``.

    Called once per process, at its entry point; calling it again replaces the handler.
    """
    if level not in LEVELS:
        raise ValueError(f"log level {level!r}: expected one of {', '.join(LEVELS)}")
    root = logging.getLogger(ROOT)
    for handler in list(root.handlers):
        root.removeHandler(handler)
    handler = logging.StreamHandler(stream) if stream is not None else _Stderr()
    handler.setFormatter(logging.Formatter(label.replace("%", "%%") + ": %(message)s"))
    root.addHandler(handler)
    root.setLevel(level.upper())
    root.propagate = False
