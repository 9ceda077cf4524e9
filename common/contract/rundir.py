"""The run directory (docs/contracts.md, "Run directory"): its file names, and the run's recording names.

``--out DIR`` holds ``trace.jsonl`` (:mod:`common.contract.trace`), ``summary.json``
(:func:`write_json`), ``recording.rrd`` merged from one part per process under
``recording/``, and, for ``mts run``, ``logs/`` and ``checkpoints/``. Every
process of a run shares one Rerun recording id. These names live here, away
from :mod:`common.recording`, so that the roles and the commands that only name
a recording need not import rerun (about 0.55 s of CPU on this project's machines).
"""

from __future__ import annotations

import json
import os
import time
import uuid
from pathlib import Path

TRACE_FILE = "trace.jsonl"
SUMMARY_FILE = "summary.json"
RECORDING_ID_ENV = "MTS_RECORDING_ID"  # the run's shared Rerun recording id, set by mts run for every role
PARTS_DIR = "recording"  # DIR/recording/<role>[-<id>].rrd: one part per process
RECORDING_FILE = "recording.rrd"  # DIR/recording.rrd: the parts merged


def new_recording_id() -> str:
    """A fresh recording id for one run (shared by all its processes)."""
    return str(uuid.uuid4())


def recording_id_for(run_id: str) -> str:
    """The recording id of roles started by hand without one: a UUID derived from the run id.

    Every role of a run is given the same ``--run-id``, so they agree on this
    id with no extra flag (two runs reusing one run id would then share a
    recording id too: ``mts run`` gives each run a fresh id instead).
    """
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"mts/v1/{run_id}"))


def new_run_dir(out: str | None) -> Path:
    """``--out DIR`` as given, or a fresh ``runs/<UTC time>`` folder; created."""
    if out:
        path = Path(out)
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        path = Path("runs") / stamp
        n = 1
        while path.exists():
            n += 1
            path = Path("runs") / f"{stamp}-{n}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_json(path: Path, obj) -> None:
    """``obj`` as indented JSON at ``path``, replaced atomically (a reader never sees half a file)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
