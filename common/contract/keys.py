"""Zenoh key expressions of the wire protocol (docs/contracts.md, "Wire protocol": a contract), built only here.

Every key starts with ``mts/v2/<run_id>/``. The run id separates runs that
share a router; it is one key chunk of letters, digits, ``-`` and ``_``.
Protocol v2 is scoped by space: each searcher has its own belief key (the window
of the belief it reads) and a coverage mailbox per receiver
(``searcher/<from>/coverage/<to>``), so zenoh delivers a message only to the
processes that need it.
"""

from __future__ import annotations

import re

from common.errors import ConfigError, DecodeError

PREFIX = "mts/v2"
ROLES = ("server", "searcher", "target")
_RUN_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class Keys:
    """The keys of one run (``Keys("r1").report(2) == "mts/v2/r1/searcher/2/report"``)."""

    def __init__(self, run_id: str):
        if not isinstance(run_id, str) or not _RUN_ID.match(run_id):
            raise ConfigError(f"invalid run id {run_id!r}: 1 to 64 letters, digits, '-' or '_'")
        self.run_id = run_id
        self.root = f"{PREFIX}/{run_id}"
        self.target_belief = f"{self.root}/server/belief/target"
        self.belief_all = f"{self.root}/server/belief/**"  # the server answers recovery asks for any belief here
        self.report_all = f"{self.root}/searcher/*/report"
        self.sense = f"{self.root}/target/sense"
        self.truth = f"{self.root}/target/truth"
        self.join = f"{self.root}/control/join"
        self.stop = f"{self.root}/control/stop"
        self.alive_all = f"{self.root}/alive/**"

    def belief(self, searcher_id: int) -> str:
        """Searcher ``searcher_id``'s belief window, from the server."""
        return f"{self.root}/server/belief/searcher/{int(searcher_id)}"

    def coverage(self, from_id: int, to_id: int) -> str:
        """The coverage (or intent) of searcher ``from_id``, for its neighbour ``to_id``."""
        return f"{self.root}/searcher/{int(from_id)}/coverage/{int(to_id)}"

    def coverage_outbox(self, searcher_id: int) -> str:
        """Every mailbox searcher ``searcher_id`` puts its coverage into (it answers recovery asks here)."""
        return f"{self.root}/searcher/{int(searcher_id)}/coverage/*"

    def coverage_inbox(self, searcher_id: int) -> str:
        """Everything sent to searcher ``searcher_id``'s coverage mailbox."""
        return f"{self.root}/searcher/*/coverage/{int(searcher_id)}"

    def parse_coverage(self, key: str) -> tuple[int, int]:
        """``(from_id, to_id)`` of a coverage key; :class:`DecodeError` if it is not one."""
        parts = str(key).split("/")
        head = self.root.split("/")
        n = len(head)
        if len(parts) != n + 4 or parts[:n] != head or parts[n] != "searcher" or parts[n + 2] != "coverage":
            raise DecodeError(f"key {key!r} is not a coverage key of run {self.run_id}")
        return _int_chunk(parts[n + 1], key), _int_chunk(parts[n + 3], key)

    def parse_belief(self, key: str) -> int | None:
        """The searcher id of a belief key, None for the target's; :class:`DecodeError` if it is neither."""
        if str(key) == self.target_belief:
            return None
        parts = str(key).split("/")
        head = self.root.split("/")
        n = len(head)
        if len(parts) != n + 4 or parts[:n] != head or parts[n:n + 3] != ["server", "belief", "searcher"]:
            raise DecodeError(f"key {key!r} is not a belief key of run {self.run_id}")
        return _int_chunk(parts[n + 3], key)

    def report(self, searcher_id: int) -> str:
        return f"{self.root}/searcher/{int(searcher_id)}/report"

    def alive(self, role: str, node_id: int = 0) -> str:
        """Liveliness token of a process: ``alive/<role>/<id>`` (server and target use id 0)."""
        if role not in ROLES:
            raise ValueError(f"unknown role {role!r}")
        return f"{self.root}/alive/{role}/{int(node_id)}"

    def searcher_id(self, key: str) -> int:
        """The id chunk of ``.../searcher/<id>/<what>``; :class:`DecodeError` if the key is not one."""
        parts = str(key).split("/")
        head = self.root.split("/")
        if len(parts) != len(head) + 3 or parts[: len(head)] != head or parts[len(head)] != "searcher":
            raise DecodeError(f"key {key!r} is not a searcher key of run {self.run_id}")
        return _int_chunk(parts[len(head) + 1], key)

    def parse_alive(self, key: str) -> tuple[str, int]:
        """``(role, id)`` of a liveliness token key; :class:`DecodeError` if it is not one."""
        parts = str(key).split("/")
        head = self.root.split("/")
        if len(parts) != len(head) + 3 or parts[: len(head)] != head or parts[len(head)] != "alive":
            raise DecodeError(f"key {key!r} is not a liveliness key of run {self.run_id}")
        role = parts[len(head) + 1]
        if role not in ROLES:
            raise DecodeError(f"liveliness key {key!r} names an unknown role")
        return role, _int_chunk(parts[len(head) + 2], key)


def _int_chunk(chunk: str, key: str) -> int:
    if not chunk.isdigit() or len(chunk) > 9:
        raise DecodeError(f"key {key!r}: id {chunk!r} is not a non-negative integer")
    return int(chunk)
