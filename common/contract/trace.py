"""``trace.jsonl`` (docs/contracts.md, "Trace": a contract): writing and reading.

One JSON object per line: a ``header``, one ``step`` per step, an ``end``.
Floats are written with ``repr`` precision (JSON round-trips them exactly), with
compact separators; the same function serialises the records of ``mts sim``
and of ``mts run``, which is what makes their step lines byte-identical.
Each line is written whole and flushed. The records themselves are made by
:mod:`common.model.records`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from common.errors import DecodeError


def _json(record) -> str:
    return json.dumps(record, separators=(",", ":"), allow_nan=False)


def dumps(record: dict) -> str:
    """``record`` as one compact JSON line (floats as ``repr``, no NaN or infinity).

    The same text as ``json.dumps``; a step's two belief grids are formatted here
    because ``repr`` of their floats is almost all of the cost, and most posterior
    cells (the uncovered ones) hold the prior's very float, whose text is reused.
    """
    prior, posterior = record.get("prior"), record.get("posterior")
    grids = _grid_texts(prior, posterior)
    if grids is None:
        return _json(record)
    text = _json({**record, "prior": _PRIOR_MARK, "posterior": _POSTERIOR_MARK})
    return text.replace(_PRIOR_JSON, grids[0], 1).replace(_POSTERIOR_JSON, grids[1], 1)


_PRIOR_MARK, _POSTERIOR_MARK = "\x00mts-prior", "\x00mts-posterior"
_PRIOR_JSON, _POSTERIOR_JSON = json.dumps(_PRIOR_MARK), json.dumps(_POSTERIOR_MARK)


def _grid_texts(prior, posterior) -> tuple[str, str] | None:
    """The JSON of two same-shaped grids (lists of lists of floats), or None if they are anything else."""
    if not (isinstance(prior, list) and isinstance(posterior, list) and len(prior) == len(posterior) and prior):
        return None
    rep = float.__repr__  # what json.dumps writes for a float; a TypeError for anything else
    prior_rows, posterior_rows = [], []
    try:
        for prow, qrow in zip(prior, posterior):
            if not (type(prow) is list and type(qrow) is list and len(prow) == len(qrow) and prow):
                return None
            ptext = list(map(rep, prow))
            # an equal nonzero float has the same text (0.0 and -0.0 are equal but print differently)
            qtext = [t if x == y and x else rep(y) for t, x, y in zip(ptext, prow, qrow)]
            prior_rows.append(",".join(ptext))
            posterior_rows.append(",".join(qtext))
    except TypeError:
        return None
    out = ("[[" + "],[".join(prior_rows) + "]]", "[[" + "],[".join(posterior_rows) + "]]")
    if "n" in out[0] or "n" in out[1]:  # nan, inf: refused as json.dumps(allow_nan=False) does
        raise ValueError("Out of range float values are not JSON compliant")
    return out


class TraceWriter:
    """Appends whole lines to ``trace.jsonl`` and flushes each (``with TraceWriter(path) as w:``).

    ``resume_at_byte``: go on with an existing trace (a restarted server), cut back to
    that size first, which drops whatever the killed process wrote after its
    checkpoint (a partial line, or the step it must do again).
    """

    def __init__(self, path: str | Path, *, resume_at_byte: int | None = None):
        self.path = Path(path)
        if resume_at_byte is None:
            self._handle = open(self.path, "w", encoding="utf-8")  # noqa: SIM115 - closed by close() / __exit__
            return
        try:
            self._handle = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - closed by close() / __exit__
        except OSError as exc:
            raise DecodeError(f"cannot go on with the trace {self.path}: {exc.strerror or exc}") from None
        size = self.size()
        if size < resume_at_byte:
            self._handle.close()
            raise DecodeError(f"{self.path} is shorter ({size} bytes) than its checkpoint says ({resume_at_byte} bytes)")
        self._handle.truncate(resume_at_byte)

    def write(self, record: dict) -> None:
        self._handle.write(dumps(record) + "\n")
        self._handle.flush()

    def size(self) -> int:
        """Bytes in the file (every line written so far)."""
        return os.fstat(self._handle.fileno()).st_size

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> TraceWriter:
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
