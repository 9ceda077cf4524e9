"""Seeded message faults (docs/faults.md, "The faults file"): the ``--faults FILE`` format and the layer that applies it.

``[messages.<channel>]`` tables (``drop``, ``delay_ms``, ``jitter_ms``,
``duplicate``, ``reorder``) act where a process sends (:class:`MessageFaults`,
used by :class:`common.net.node.Endpoint`); ``[[process]]`` entries are the
launcher's (:mod:`common.runtime.launcher`: kill, pause, restart, stall every step, cut off
from everyone for a while: :class:`Partition`).
"""

from __future__ import annotations

import heapq
import math
import time
import zlib
from collections.abc import Callable

import numpy as np

from common.contract import configfile
from common.contract.keys import ROLES
from common.errors import ConfigError

FAULT_CHANNELS = ("belief", "coverage", "report", "sense")
PROCESS_FAULT_KEYS = ("role", "id", "kill_at_step", "pause_at_step", "pause_steps", "restart_after_s",
                      "stall_ms", "stall_from_step", "partition_at_step", "partition_ms")
MAX_PARTITION_MS = 600_000
MAX_STALL_MS = 800  # a stall must end within the 1 s liveliness lease, or the others see the role die
REORDER_HOLD_MS = 20.0


def read_faults_file(path: str) -> tuple[dict[str, dict[str, float]], list[dict]]:
    """``--faults FILE`` (TOML): ``[messages.<channel>]`` tables and ``[[process]]`` entries, validated.
    ``[[container]]`` entries are ``mts compose``'s (:mod:`common.runtime.compose_faults`): ignored here."""
    raw = configfile.load_file(path)
    unknown = sorted(set(raw) - {"messages", "process", "container"})
    if unknown:
        raise ConfigError(f"{path}: unknown table {unknown[0]!r}; allowed: messages, process, container")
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
        if "stall_ms" in entry:
            stall = entry["stall_ms"]
            if not isinstance(stall, (int, float)) or isinstance(stall, bool) or not 0 < stall <= MAX_STALL_MS:
                raise ConfigError(f"invalid faults: {where}.stall_ms = {stall!r}: must be milliseconds in "
                                  f"(0, {MAX_STALL_MS}] (a longer stall outlasts the 1 s liveliness lease)")
            if "pause_at_step" in entry:
                raise ConfigError(f"invalid faults: {where}: stall_ms and pause_at_step cannot share an entry "
                                  "(a stall's SIGCONT would end the pause)")
        elif "stall_from_step" in entry:
            raise ConfigError(f"invalid faults: {where}.stall_from_step: needs stall_ms")
        value = entry.get("stall_from_step")
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 0):
            raise ConfigError(f"invalid faults: {where}.stall_from_step = {value!r}: must be an integer >= 0")
        if ("partition_at_step" in entry) != ("partition_ms" in entry):
            raise ConfigError(f"invalid faults: {where}: partition_at_step and partition_ms go together")
        value = entry.get("partition_at_step")
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 0):
            raise ConfigError(f"invalid faults: {where}.partition_at_step = {value!r}: must be an integer >= 0")
        value = entry.get("partition_ms")
        if value is not None and (not isinstance(value, (int, float)) or isinstance(value, bool)
                                  or not 0 < value <= MAX_PARTITION_MS):
            raise ConfigError(f"invalid faults: {where}.partition_ms = {value!r}: must be milliseconds in "
                              f"(0, {MAX_PARTITION_MS}]")
    return messages, processes


class MessageFaults:
    """Seeded message faults of one process, applied where it sends (publishes, and sense replies).

    For every message on a faulty channel: dropped with probability ``drop``;
    otherwise sent once, or twice with probability ``duplicate``; each copy
    after ``delay_ms`` plus a uniform ``[0, jitter_ms]``; with probability
    ``reorder`` a copy is held ``delay_ms + jitter_ms + 20 ms`` longer so that
    later messages overtake it. The stream is seeded by the run's seed and the
    process's name, so a process draws the same faults for the same messages.
    Delayed sends are released by the owner's main loop (:meth:`common.net.node.Endpoint.next_event`).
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


class Partition:
    """Whether this process is cut off from every other (``[[process]]`` ``partition_at_step``, ``partition_ms``).

    The launcher starts a cut with SIGUSR1 and ends it with SIGUSR2 (:mod:`common.runtime.role` sets
    :data:`PARTITION`). While it lasts, :class:`common.net.node.Endpoint` drops everything the process
    sends (publications, asks, replies, queries) and everything it receives (samples and queries; a
    query is ended with no reply), and counts them in ``dropped``. Liveliness tokens are left alone: a
    real cut shorter than the 1 s lease does not cost them either.
    """

    def __init__(self) -> None:
        self.active = False


PARTITION = Partition()  # one per process


def load_faults(path: str | None, *, seed: int, name: str) -> MessageFaults | None:
    """The message-fault layer of ``--faults FILE`` for one process (None without a file or faults)."""
    if not path:
        return None
    messages, _ = read_faults_file(path)
    return MessageFaults(messages, seed=seed, name=name) if messages else None
