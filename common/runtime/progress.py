"""Progress on stderr for long work (Phase 1 training, campaigns): one line, redrawn in place."""

from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress display on stderr (only when stderr is a terminal, unless forced)."""

    def __init__(self, label: str, *, enabled: bool | None = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.start = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.start
        eta = elapsed / done * (total - done) if done else 0.0
        sys.stderr.write(f"\r{self.label}: {done}/{total}  {elapsed:5.1f}s  eta {eta:5.1f}s ")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()
