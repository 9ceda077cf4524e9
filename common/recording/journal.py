"""A part's journal turned into rerun data at the merge: a member's whole part, or a killed process's last steps.

A :class:`~common.recording.recorder.Recorder` appends each step's rows to ``<part>.journal`` when the
step ends. A member of ``mts run`` writes nothing else (its part stays empty): :func:`recover` writes
the journal's rows into the part. A checkpointing recorder (the server's, ``mts sim``'s) keeps in
its journal only what its part may still lack (the steps since its last checkpoint but one) and
removes it at its close; a process killed before leaves one: :func:`recover` writes its rows that
the part does not hold yet (by entity and step: each step once) into ``<part>.rest.rrd``, which the
merge takes with the parts. A truncated last record (a kill inside a ``write``) is dropped.
"""

from __future__ import annotations

import logging
import sys
import warnings
from pathlib import Path

import msgpack

from common.recording.recorder import Recorder, journal_path, replay

log = logging.getLogger(__name__)


def records(path: Path) -> list:
    """The journal's complete records, in order (a header dict, then lists of rows)."""
    data = path.read_bytes()
    out, i = [], 0
    while i + 4 <= len(data):
        n = int.from_bytes(data[i:i + 4], "little")
        if n == 0 or i + 4 + n > len(data):  # 0: the zeros after a member's last record (recorder.MappedJournal)
            break
        out.append(msgpack.unpackb(data[i + 4:i + 4 + n], raw=False))
        i += 4 + n
    return out


def present(part: Path) -> set:
    """(entity, step) of every row the part holds, step None for static rows (what a recovery skips)."""
    from rerun.chunk import RrdReader

    found: set = set()
    if not part.exists() or part.stat().st_size == 0:
        return found
    try:
        with warnings.catch_warnings():  # parts have no footer on purpose
            warnings.simplefilter("ignore")
            for chunk in RrdReader(part).stream():
                entity = chunk.entity_path.lstrip("/")
                batch = chunk.to_record_batch()
                if "step" in batch.schema.names:
                    found.update((entity, t) for t in batch.column("step").to_pylist())
                else:
                    found.add((entity, None))
    except Exception as exc:
        log.warning("could not read %s (%s): recovering all of its journal", part, exc)
    return found


def recover(part: str | Path) -> Path | None:
    """Write the journal's steps that ``part`` lacks into ``<part>.rest.rrd``; None if there are none."""
    part = Path(part)
    journal = journal_path(part)
    if not journal.exists():
        return None
    found = records(journal)
    rows = [row for record in found[1:] for row in record]
    if not found or not rows:
        return None
    header = found[0][0]
    have = present(part)
    rows = [r for r in rows if (r[0], r[1]) not in have]
    if not rows:
        return None
    # a part that was a journal only (a member's, or one killed before its first checkpoint): the rows into it;
    # else the rows it lacks into a file beside it
    inside = part.stat().st_size == 0 if part.exists() else False
    rest = part if inside else part.with_name(part.name.removesuffix(".rrd") + ".rest.rrd")
    rec = Recorder(rest, recording_id=header["recording_id"], application_id=header["application_id"],
                   role=header["role"], role_id=header["role_id"], config=header["config"], journal=False,
                   statics=not any(t is None for _, t in have),  # a part killed before its first checkpoint has none
                   skip=frozenset(have))
    for row in rows:
        replay(rec, row)
    rec.close()
    if inside:  # the part holds it all now
        journal.unlink()
    return rest


if __name__ == "__main__":  # python -m common.recording.journal PART...: print each recovered file's path
    for name in sys.argv[1:]:
        recovered = recover(name)
        if recovered is not None:
            print(recovered, flush=True)
