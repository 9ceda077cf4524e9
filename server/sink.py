"""Where each step of the server goes once ``b(t+1)`` is out: one sink for the trace, the recording,
the checkpoint and the status line, in that order ("status t" means step ``t`` is on disk).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path

from common.contract.trace import TraceWriter
from common.runtime.checkpoint import ServerCheckpoint, write_checkpoint
from common.runtime.lineproto import LineWriter


class StepSink:
    """The server's outputs: ``trace`` (the run directory's ``trace.jsonl``), the ``recorder``
    (:class:`common.recording.Recorder`, or None), the ``checkpoint`` file (or None) and the launcher's
    protocol ``lines`` (:mod:`common.runtime.lineproto`)."""

    def __init__(self, trace: Path, *, lines: LineWriter, recorder=None, checkpoint: str | None = None):
        self.path = trace
        self.lines = lines
        self.recorder = recorder
        self.checkpoint = checkpoint
        self._trace: TraceWriter | None = None

    @contextlib.contextmanager
    def open(self, *, resume_at_byte: int | None = None):
        """The trace open for writing (cut back to ``resume_at_byte``: a resumed server's)."""
        with TraceWriter(self.path, resume_at_byte=resume_at_byte) as trace:
            self._trace = trace
            try:
                yield self
            finally:
                self._trace = None

    def write(self, record: dict) -> None:
        """A line of the trace (its header, its end)."""
        self._trace.write(record)

    def step(self, record: dict, *, checkpoint: Callable[[int], ServerCheckpoint] | None,
             status: Callable[[], dict]) -> None:
        """Step ``record``: its trace line, its part of the recording (flushed), the ``checkpoint(trace bytes)``
        (None: none this step) and the ``status`` line (with ``--status``)."""
        self._trace.write(record)
        if self.recorder is not None:  # main thread (rerun's set_time is thread-local)
            self.recorder.server_step(record)
            self.recorder.flush()  # before the status line: "status t" means step t is on disk
        if self.checkpoint is not None and checkpoint is not None:
            write_checkpoint(self.checkpoint, checkpoint(self._trace.size()))
        if self.lines.with_status:
            self.lines.status(status())
