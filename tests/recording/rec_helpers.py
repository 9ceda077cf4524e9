"""Helpers for the recording tests: running ``mts`` as a real process, reading ``.rrd`` files back."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from common.contract.trace import read_trace
from common.recording import layout

HERE = Path(__file__).parent


def mts_env(**extra) -> dict:
    """The environment for child processes: ``CI=1`` keeps rerun's analytics off in every test."""
    env = {**os.environ, "CI": "1", **extra}
    env.setdefault("MTS_CACHE_DIR", str(Path.cwd() / ".cache" / "mts"))
    return env


def mts(*args: str, env: dict | None = None, timeout_s: float = 600) -> subprocess.CompletedProcess:
    """Run ``mts ARGS`` as a real process (the console script's module), capturing output."""
    return subprocess.run([sys.executable, "-m", "common.cli", *args], env=env or mts_env(), capture_output=True,
                          text=True, stdin=subprocess.DEVNULL, timeout=timeout_s)


class Recording:
    """Read access to one ``.rrd`` file (footer or not) for assertions."""

    def __init__(self, path: Path):
        self.path = Path(path)
        with warnings.catch_warnings():  # part files have no footer on purpose
            warnings.simplefilter("ignore")
            self.reader = RrdReader(self.path)
        self.chunks = list(self.reader.stream())

    def recordings(self):
        return [s for s in self.reader.recordings()]

    def entities(self) -> set[str]:
        return {c.entity_path for c in self.chunks}

    def components(self, entity: str) -> set[str]:
        """The component columns ever logged on one entity (``Archetype:field``)."""
        return {name for c in self.chunks if c.entity_path == entity for name in c.to_record_batch().schema.names
                if ":" in name}

    def rows(self, entity: str, component: str) -> list[tuple[int | None, object]]:
        """(step, value) rows of one component of one entity (static rows have step None), sorted by step."""
        out = []
        for chunk in self.chunks:
            if chunk.entity_path != entity:
                continue
            rb = chunk.to_record_batch()
            if component not in rb.schema.names:
                continue
            steps = rb.column("step").to_pylist() if "step" in rb.schema.names else [None] * rb.num_rows
            out += zip(steps, rb.column(component).to_pylist())
        return sorted(out, key=lambda r: (r[0] is not None, r[0] if r[0] is not None else 0))

    def temporal(self, entity: str, component: str) -> dict[int, object]:
        """step -> value for the temporal rows; fails on two rows for one step."""
        rows = [(t, v) for t, v in self.rows(entity, component) if t is not None]
        steps = [t for t, _ in rows]
        assert len(steps) == len(set(steps)), f"{entity} {component}: several rows for one step: {steps}"
        return dict(rows)


def sim_run(tmp_path_factory, name: str, *sets: str) -> tuple[Path, dict, list[dict], dict]:
    out = tmp_path_factory.mktemp(name)
    args = ["sim", "--out", str(out), "--quiet"]
    for s in sets:
        args += ["--set", s]
    proc = mts(*args)
    assert proc.returncode == 0, proc.stderr
    header, steps, end = read_trace(out / "trace.jsonl")
    return out, header, steps, end


def config_json(rec: Recording) -> dict:
    rows = rec.rows("/__properties/config", "json")
    assert len(rows) == 1, rows
    return json.loads(rows[0][1][0])


def assert_beliefs_decode(levels, belief) -> None:
    """Logged belief levels decode to ``belief`` within the log scale's stated precision.

    For b >= ``BELIEF_FLOOR`` (1e-4): a relative error of at most ``BELIEF_REL_TOL`` (half a level,
    1.8 %); smaller beliefs are level 0 (the colour bar's "<= 1e-4").
    """
    levels = np.asarray(levels)
    b = np.asarray(belief, dtype=np.float64).reshape(levels.shape)
    above = b >= layout.BELIEF_FLOOR
    np.testing.assert_allclose(layout.dequantise_belief(levels[above]), b[above], atol=0,
                               rtol=layout.BELIEF_REL_TOL * (1 + 1e-9))
    assert (levels[~above] == 0).all(), levels[~above]
