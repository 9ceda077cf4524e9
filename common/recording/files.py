"""A run's recording files: the part each process writes, their merge into one ``recording.rrd``, and the rerun CLI.

Part files have no RRD footer (bounded memory, see :mod:`common.recording.sdk`):
read them with ``RrdReader(path).stream()``, or open them in the viewer as
they are. A killed process's part merges with everything it flushed. A
restarted process gets a fresh part file from :func:`part_path` (the old one
is kept and merged too). ``mts sim`` streams ``DIR/recording/sim.rrd`` and
merges it into ``DIR/recording.rrd`` at the end (removing the part).

Nothing here imports rerun's SDK: merging runs the rerun CLI.

Usage analytics: the rerun CLI and native viewer (not the logging SDK) send usage
events unless ``rerun analytics disable`` was run; besides that setting the only
switch rerun 0.41's native code honours is the ``CI`` environment variable. mts starts
every rerun CLI process (merge, native viewer) with ``CI=1`` (:func:`rerun_env`). The
*web* viewer's page has no switch at all: ``mts replay --web`` serves it itself, with a
content security policy that lets it reach its own origin only
(:mod:`common.runtime.webviewer`).
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

from common.contract.rundir import PARTS_DIR
from common.errors import RunError

ROLES = ("sim", "server", "searcher", "target")  # the processes that write a part
JOURNAL_SUFFIX = ".journal"  # beside a part: its steps since its last checkpoint (common.recording.journal)


def part_path(run_dir: str | Path, role: str, role_id: int | None = None) -> Path:
    """``DIR/recording/<role>-<id>.rrd`` (``<role>.rrd`` without an id), creating the folder.

    If that file exists (a restarted process), the next free ``<name>.<k>.rrd``,
    so a restart never overwrites what the previous incarnation recorded.
    """
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; expected one of {ROLES}")
    folder = Path(run_dir) / PARTS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    stem = role if role_id is None else f"{role}-{role_id}"
    path, k = folder / f"{stem}.rrd", 0
    while path.exists():
        k += 1
        path = folder / f"{stem}.{k}.rrd"
    return path


def rerun_cli() -> str:
    """The ``rerun`` CLI of the installed rerun-sdk.

    ``rerun`` next to ``sys.executable`` is a Python wrapper that runs the
    real binary (``rerun_cli/rerun`` in site-packages) as a child; the binary
    itself is used when present, so that signals reach the program that
    listens (and a Python start-up is saved). Then the wrapper, then PATH.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        binary = Path(spec.origin).parent / "rerun"
        if os.access(binary, os.X_OK):
            return str(binary)
    wrapper = Path(sys.executable).parent / "rerun"
    if wrapper.exists():
        return str(wrapper)
    found = shutil.which("rerun")
    if found is None:
        raise RunError(f"the rerun CLI was found neither at {wrapper} nor on PATH (it comes with rerun-sdk)")
    return found


def rerun_env() -> dict:
    """The environment for the rerun CLI: this one with rerun's usage analytics and telemetry export off.

    rerun 0.41's native code sends no analytics when ``CI`` is set (any value), unless
    ``FORCE_RERUN_ANALYTICS`` is truthy, so that one is dropped; ``TELEMETRY_ENABLED=false``
    keeps its OpenTelemetry export off whatever the caller's environment says. (The web
    viewer's page has no such switch: see :mod:`common.runtime.webviewer`.)
    """
    env = {k: v for k, v in os.environ.items() if k != "FORCE_RERUN_ANALYTICS"}
    return {**env, "CI": "1", "TELEMETRY_ENABLED": "false"}


def merge_recordings(parts: Iterable[str | Path], out: str | Path, *, remove_parts: bool = False) -> Path:
    """Merge the part files of a run into ``out`` (one recording, compacted, with a footer).

    Runs ``rerun rrd optimize parts... -o out``: ``rrd optimize`` is ``rrd
    merge`` plus chunk compaction. Parts are flushed every step, so they hold
    many one-row chunks whose Arrow schemas dominate their size; compaction
    makes the merged file about 13 times smaller than plain ``rrd merge``
    (measured on E1: 3.95 MB -> 0.29 MB). The part of a killed process, which
    can end in a partly written message, merges with everything before that
    (tested on truncations at arbitrary bytes); a file that is not an RRD
    stream fails the merge with rerun's reason. The journals beside the parts are
    converted first (:mod:`common.recording.journal`: a member's into its empty part, a
    killed process's last steps into one more part); parts still empty are skipped. ``out`` is written under a temporary
    name and renamed, so it is never half-written. With ``remove_parts``, the
    parts (and their folder, if then empty) are deleted after a successful merge.
    """
    parts = [Path(p) for p in parts]
    missing = [str(p) for p in parts if not p.exists()]
    if missing:
        raise RunError(f"recording parts not found: {', '.join(missing)}")
    journals = [p.with_name(p.name + JOURNAL_SUFFIX) for p in parts]
    rests = []
    left = [p for p, j in zip(parts, journals) if j.exists() and j.stat().st_size > 0]
    if left:  # members' parts, killed processes' last steps: converted by a child, so this process needs no rerun SDK
        proc = subprocess.run([sys.executable, "-m", "common.recording.journal", *map(str, left)], env=rerun_env(),
                              stdin=subprocess.DEVNULL, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RunError(f"recovering the journals of {len(left)} recording part(s) failed: "
                           f"{_reason(proc.stderr or proc.stdout)}")
        rests = [Path(line) for line in proc.stdout.splitlines() if line.strip()]
    nonempty = list(dict.fromkeys(p for p in [*parts, *rests] if p.stat().st_size > 0))
    if not nonempty:
        raise RunError(f"no recording data to merge: {len(parts)} part file(s), all empty")
    out = Path(out)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    cmd = [rerun_cli(), "rrd", "optimize", *map(str, nonempty), "-o", str(tmp)]
    try:
        proc = subprocess.run(cmd, env=rerun_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True)
    except BaseException:  # interrupted (Ctrl-C): subprocess.run has killed rerun; leave no temporary
        tmp.unlink(missing_ok=True)
        raise
    if proc.returncode != 0 or not tmp.exists():
        tmp.unlink(missing_ok=True)
        raise RunError(f"merging the recording failed (rerun rrd optimize exit {proc.returncode}): "
                       f"{_reason(proc.stderr or proc.stdout)}")
    os.replace(tmp, out)
    for r in rests:
        if r not in parts:  # a part converted in place stays
            r.unlink()
    if remove_parts:
        for p in parts:
            p.unlink()
        for j in journals:
            j.unlink(missing_ok=True)
        folders = {p.parent for p in parts}
        for folder in folders:
            if folder.name == PARTS_DIR and not any(folder.iterdir()):
                folder.rmdir()
    return out


def _reason(output: str) -> str:
    """The most telling line of rerun CLI output (ANSI colours stripped): the first error, else the last line."""
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", line).strip() for line in output.splitlines()]
    lines = [line for line in lines if line]
    for line in lines:
        if "ERROR" in line or "couldn't" in line:
            return line
    return lines[-1] if lines else "no output"
