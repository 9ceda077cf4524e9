"""The launcher's line protocol: what the server writes on stdout (docs/contracts.md, "The launcher's line protocol").

One line per event, written whole and flushed: ``listening <locator> ...`` once its router
listens, ``ready`` once every member has joined, ``status <json>`` after each step (only with
``--status``), and ``done <text>`` at the end. :class:`LineWriter` is the one place that writes
them; :func:`parse` is the one place that reads them.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Line:
    """One protocol line: its ``word`` and what follows it (the locators, the status, the text)."""

    word: str
    locators: tuple[str, ...] = ()
    status: dict[str, Any] | None = None
    text: str = ""


class LineWriter:
    """Writes the protocol lines to ``stream`` (stdout); ``status`` lines only if ``with_status``."""

    def __init__(self, *, with_status: bool, stream=None) -> None:
        self.with_status = with_status
        self._stream = stream or sys.stdout

    def _write(self, line: str) -> None:
        self._stream.write(line + "\n")
        self._stream.flush()

    def listening(self, locators) -> None:
        self._write("listening " + " ".join(locators))

    def ready(self) -> None:
        self._write("ready")

    def status(self, status: dict[str, Any]) -> None:
        if self.with_status:
            self._write("status " + json.dumps(status))

    def done(self, text: str) -> None:
        self._write("done: " + text)


def parse(line: str) -> Line | None:
    """The protocol line ``line`` is, or None for a line that is none (or a status that is not JSON)."""
    word, _, rest = line.strip().partition(" ")
    if word == "listening" and rest:
        return Line("listening", locators=tuple(rest.split()))
    if word == "ready":
        return Line("ready")
    if word == "status":
        try:
            status = json.loads(rest)
        except json.JSONDecodeError:
            return None
        return Line("status", status=status) if isinstance(status, dict) else None
    if word == "done:":
        return Line("done", text=rest)
    return None
