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
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path

from common.errors import ConfigError

CHECKPOINT_VERSION = 1


def write_checkpoint(path: str | Path, record: dict) -> None:
    """Replace ``path`` with ``record`` (plus the format version) in one atomic rename."""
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
