"""``trace.jsonl`` (DESIGN.md section 5, contract): writing and reading.

One JSON object per line: a ``header``, one ``step`` per step, an ``end``.
Floats are written with ``repr`` precision (JSON round-trips them exactly), with
compact separators; the same function serialises the records of ``mts sim``
and of ``mts run``, which is what makes their step lines byte-identical.
Each line is written whole and flushed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from common.errors import DecodeError

TRACE_VERSION = 1


def dumps(record: dict) -> str:
    return json.dumps(record, separators=(",", ":"), allow_nan=False)


def header_record(config: dict, **extra) -> dict:
    return {"type": "header", "version": TRACE_VERSION, "config": config, **extra}


def step_record(
    *, t: int, searchers: list[dict], target, prior: np.ndarray, posterior: np.ndarray,
    pi_next: np.ndarray, entropy: float, max_cell_entropy: float, peak, detected: bool, **extra,
) -> dict:
    """A step line. ``searchers`` holds ``{"id", "pos", "obs"}`` with ``obs`` None for a lost report."""
    return {
        "type": "step", "t": int(t), "searchers": searchers, "target": [int(target[0]), int(target[1])],
        "prior": prior.tolist(), "posterior": posterior.tolist(), "pi_next": pi_next.tolist(),
        "entropy": float(entropy), "max_cell_entropy": float(max_cell_entropy),
        "peak": None if peak is None else [int(peak[0]), int(peak[1])], "detected": bool(detected), **extra,
    }


def end_record(*, steps: int, detected_at: int | None, correct: bool | None) -> dict:
    return {"type": "end", "steps": int(steps), "detected_at": detected_at, "correct": correct}


class TraceWriter:
    """Appends whole lines to ``trace.jsonl`` and flushes each (``with TraceWriter(path) as w:``)."""

    def __init__(self, path: str | Path, *, append: bool = False):
        self.path = Path(path)
        self._handle = open(self.path, "a" if append else "w", encoding="utf-8")

    def write(self, record: dict) -> None:
        self._handle.write(dumps(record) + "\n")
        self._handle.flush()

    def sync(self) -> None:
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_trace(path: str | Path) -> tuple[dict, list[dict], dict | None]:
    """``(header, steps, end)`` of a trace; ``end`` is None for a run that did not finish."""
    header, steps, end = None, [], None
    with open(path, encoding="utf-8") as handle:
        for number, line in enumerate(handle, 1):
            if not line.endswith("\n"):
                break  # a line still being written
            try:
                record = json.loads(line)
            except json.JSONDecodeError as exc:
                raise DecodeError(f"{path}:{number}: not a JSON line: {exc}") from None
            kind = record.get("type")
            if kind == "header":
                header = record
            elif kind == "step":
                steps.append(record)
            elif kind == "end":
                end = record
            else:
                raise DecodeError(f"{path}:{number}: unknown record type {kind!r}")
    if header is None:
        raise DecodeError(f"{path}: no header record")
    return header, steps, end


def step_lines(path: str | Path) -> list[str]:
    """The raw step lines of a trace (what the sim/run equality compares byte for byte)."""
    with open(path, encoding="utf-8") as handle:
        return [line for line in handle if line.startswith('{"type":"step"')]
