"""Per-process checkpoints (docs/restarts.md, "Checkpoints"): what a killed role needs to resume its run.

A role started with ``--checkpoint FILE`` writes, at the end of every step, one
JSON object to ``FILE``: written to ``FILE.tmp`` and renamed over ``FILE``
(``os.replace`` is atomic), so a process killed at any instant leaves either the
previous step's checkpoint or this one's, never a partial file. Started again
with ``--checkpoint FILE --resume`` it reads the file back and goes on from it.

The file is not fsync'ed: it guards against a crashed or killed process, not
against the machine losing power. The design has every process checkpoint
every step; here only a role given ``--checkpoint`` does (in ``mts run``, the
roles that a ``restart_after_s`` fault names), so that runs without restarts
pay nothing for it.

Each role's checkpoint is a frozen dataclass (:class:`ServerCheckpoint`,
:class:`SearcherCheckpoint`, :class:`TargetCheckpoint`), parsed once from the file by
:func:`load_checkpoint` and turned back into its JSON object by ``record()``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from common.errors import ConfigError

CHECKPOINT_VERSION = 1


Position = tuple[int, int]


@dataclass(frozen=True)
class ServerCheckpoint:
    """The server after step ``t``: its model, the last known positions, the members, the trace's size."""

    ROLE: ClassVar[str] = "server"
    FIELDS: ClassVar[dict[str, type]] = {"t": int, "model": dict, "last": dict, "truth_last": list, "members": list,
                                         "lost": list, "trace_bytes": int, "wall_s": float, "config_hash": str}
    run_id: str
    t: int
    model: dict
    last: dict[int, tuple[int, Position]]  # searcher id -> its last known (step, position)
    truth_last: tuple[int, Position]  # the target's last (step, position)
    members: tuple[int, ...]  # the searchers counted at step t
    lost: tuple[int, ...]
    trace_bytes: int  # the trace's size after step t's line
    wall_s: float
    config_hash: str
    id: None = None

    def record(self) -> dict:
        return {"role": self.ROLE, "id": None, "run_id": self.run_id, "t": self.t, "model": self.model,
                "last": {str(j): [tj, *pos] for j, (tj, pos) in self.last.items()},
                "truth_last": [self.truth_last[0], *self.truth_last[1]], "members": list(self.members),
                "lost": list(self.lost), "trace_bytes": self.trace_bytes, "wall_s": self.wall_s,
                "config_hash": self.config_hash}

    @classmethod
    def parse(cls, record: dict) -> ServerCheckpoint:
        tl = record["truth_last"]
        return cls(run_id=record["run_id"], t=record["t"], model=record["model"],
                   last={int(j): (_int(tj), _position(pos)) for j, (tj, *pos) in record["last"].items()},
                   truth_last=(_int(tl[0]), _position(tl[1:])), members=tuple(_int(j) for j in record["members"]),
                   lost=tuple(_int(j) for j in record["lost"]), trace_bytes=record["trace_bytes"],
                   wall_s=record["wall_s"], config_hash=record["config_hash"])


@dataclass(frozen=True)
class SentReport:
    """A searcher's report of step ``t`` and whom it sent its final coverage of ``t`` to."""

    t: int
    pos: Position
    bits: tuple[int, ...]
    send_to: tuple[int, ...]


@dataclass(frozen=True)
class SearcherCheckpoint:
    """Searcher ``id`` after step ``t``: its model, the others' last known positions, its recent reports."""

    ROLE: ClassVar[str] = "searcher"
    FIELDS: ClassVar[dict[str, type]] = {"t": int, "model": dict, "last_final": dict, "reports": dict}
    run_id: str
    id: int
    t: int
    model: dict
    last_final: dict[int, tuple[int, Position]]
    reports: tuple[SentReport, ...]

    def record(self) -> dict:
        return {"role": self.ROLE, "id": self.id, "run_id": self.run_id, "t": self.t, "model": self.model,
                "last_final": {str(j): [tj, *pos] for j, (tj, pos) in self.last_final.items()},
                "reports": {str(r.t): {"pos": list(r.pos), "bits": list(r.bits), "send_to": list(r.send_to)}
                            for r in self.reports}}

    @classmethod
    def parse(cls, record: dict) -> SearcherCheckpoint:
        reports = tuple(SentReport(t=int(t), pos=_position(sent["pos"]), bits=tuple(_int(b) for b in sent["bits"]),
                                   send_to=tuple(_int(j) for j in sent["send_to"]))
                        for t, sent in record["reports"].items())
        return cls(run_id=record["run_id"], id=record["id"], t=record["t"], model=record["model"],
                   last_final={int(j): (_int(t), _position(pos)) for j, (t, *pos) in record["last_final"].items()},
                   reports=reports)


@dataclass(frozen=True)
class TargetCheckpoint:
    """The target after its move of step ``t`` (before its truth went out): its model, its recent positions."""

    ROLE: ClassVar[str] = "target"
    FIELDS: ClassVar[dict[str, type]] = {"t": int, "model": dict, "positions": dict}
    run_id: str
    t: int
    model: dict
    positions: dict[int, Position]  # the true positions of its last steps
    id: None = None

    def record(self) -> dict:
        return {"role": self.ROLE, "id": None, "run_id": self.run_id, "t": self.t, "model": self.model,
                "positions": {str(t): list(pos) for t, pos in self.positions.items()}}

    @classmethod
    def parse(cls, record: dict) -> TargetCheckpoint:
        positions = {int(t): _position(pos) for t, pos in record["positions"].items()}
        if record["t"] not in positions:
            raise KeyError(f"no position of its own step {record['t']}")
        return cls(run_id=record["run_id"], t=record["t"], model=record["model"], positions=positions)


Checkpoint = ServerCheckpoint | SearcherCheckpoint | TargetCheckpoint


def _int(value) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f"{value!r} is not an integer")
    return value


def _position(values) -> Position:
    row, col = values
    return _int(row), _int(col)


def load_checkpoint(path: str | Path, kind: type[Checkpoint], *, run_id: str, node_id: int | None = None):
    """The checkpoint of ``kind`` in ``path`` (:func:`read_checkpoint`), parsed; one that does not parse is a
    :class:`ConfigError` naming the file (:func:`restoring`)."""
    record = read_checkpoint(path, role=kind.ROLE, run_id=run_id, node_id=node_id, fields=kind.FIELDS)
    with restoring(path):
        return kind.parse(record)


def write_checkpoint(path: str | Path, record: dict | Checkpoint) -> None:
    """Replace ``path`` with ``record`` (plus the format version) in one atomic rename."""
    if not isinstance(record, dict):
        record = record.record()
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as handle:
        json.dump({"version": CHECKPOINT_VERSION, **record}, handle, separators=(",", ":"), allow_nan=False)
    os.replace(tmp, path)


def read_checkpoint(path: str | Path, *, role: str, run_id: str, node_id: int | None = None,
                    fields: dict[str, type] | None = None) -> dict:
    """The checkpoint in ``path`` of this ``role`` (and ``node_id``) in run ``run_id``, holding ``fields``
    (name -> type).

    Raises :class:`ConfigError` naming the file and what is wrong: missing,
    unreadable, not a checkpoint of this version, another role's or run's, or a
    field missing or of the wrong type.
    """
    try:
        record = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"--resume: no checkpoint at {path}") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--resume: cannot read the checkpoint {path}: {exc}") from None
    if not isinstance(record, dict) or record.get("version") != CHECKPOINT_VERSION:
        raise ConfigError(f"--resume: {path} is not an mts checkpoint of version {CHECKPOINT_VERSION}")
    whose = (record.get("role"), record.get("id"), record.get("run_id"))
    if whose != (role, node_id, run_id):
        raise ConfigError(f"--resume: {path} is the checkpoint of {whose[0]} {whose[1]} in run {whose[2]}, "
                          f"not of {role} {node_id} in run {run_id}")
    for name, kind in (fields or {}).items():
        value = record.get(name)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ConfigError(f"--resume: {path}: field {name!r} is missing or not a {kind.__name__}")
    return record


@contextlib.contextmanager
def restoring(path: str | Path):
    """Around the code that restores a role's state from a checkpoint: a value in it that does not fit
    (a well-formed file with a broken state) is a :class:`ConfigError` naming the file, not a crash."""
    try:
        yield
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise ConfigError(f"--resume: {path} holds a state that does not fit this run: "
                          f"{type(exc).__name__}: {exc}") from None


def config_hash(config: dict) -> str:
    """A digest of a resolved config: a process resumes only the run it checkpointed."""
    text = json.dumps(config, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def add_checkpoint_args(parser) -> None:
    """``--checkpoint FILE`` and ``--resume`` of a role."""
    parser.add_argument("--checkpoint", metavar="FILE",
                        help="write this process's checkpoint to FILE at the end of every step (atomically)")
    parser.add_argument("--resume", action="store_true",
                        help="resume the run from the checkpoint in --checkpoint FILE (after a crash or kill)")


def check_resume_args(args) -> None:
    """``--resume`` needs ``--checkpoint FILE`` (a :class:`ConfigError` otherwise)."""
    if args.resume and not args.checkpoint:
        raise ConfigError("--resume needs --checkpoint FILE (the file to resume from)")
