"""Seeded message faults (docs/faults.md): the layer that applies a faults file's messages where a process sends.

``[messages.<channel>]`` tables (``drop``, ``delay_ms``, ``jitter_ms``, ``duplicate``, ``reorder``;
parsed by :mod:`common.contract.faultsfile`) act where a process sends (:class:`MessageFaults`, used
by :class:`common.net.node.Endpoint`); ``[[process]]`` entries are the launcher's
(:mod:`common.runtime.launcher`: kill, pause, restart, stall every step, cut off from everyone for
a while: :class:`Partition`).
"""

from __future__ import annotations

import heapq
import time
import zlib
from collections.abc import Callable, Mapping

import numpy as np

from common.contract.faultsfile import MessageFault, read_faults

REORDER_HOLD_MS = 20.0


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

    def __init__(self, spec: Mapping[str, MessageFault], *, seed: int, name: str):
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
        if f.drop and rng.random() < f.drop:
            return []
        copies = 2 if f.duplicate and rng.random() < f.duplicate else 1
        delays = []
        for _ in range(copies):
            delay_ms = f.delay_ms + (rng.uniform(0.0, f.jitter_ms) if f.jitter_ms else 0.0)
            if f.reorder and rng.random() < f.reorder:
                delay_ms += f.delay_ms + f.jitter_ms + REORDER_HOLD_MS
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
    messages = read_faults(path).messages
    return MessageFaults(messages, seed=seed, name=name) if messages else None
