"""Docker: build the image offline and run the swarm under docker compose, for real.

Skipped only where no Docker engine answers (the image fixture and the rules are in conftest.py).
The compose run's trace must equal ``mts sim``'s for the same config and seed.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid

import pytest
from rerun.chunk import RrdReader

from common.cli.replay import recording_of
from common.contract.rundir import PARTS_DIR, recording_id_for
from common.contract.trace import read_trace, step_lines

from .conftest import REPO, compose_cmd, sim_step_lines

COMPOSE = REPO / "docker" / "compose.yaml"
SETTINGS = ["--set", "grid=[5,5]", "--set", "max_steps=25", "--set", "searcher_policy=greedy"]

pytestmark = pytest.mark.docker


def test_compose_run_equals_sim(image, tmp_path):
    out = tmp_path / "compose"
    out.mkdir()
    project = f"mtstest{uuid.uuid4().hex[:8]}"
    env = {
        **os.environ, "MTS_IMAGE": image, "MTS_OUT": str(out), "MTS_SEARCHERS": "3", "MTS_SEED": "4",
        "MTS_SET": " ".join(SETTINGS),
    }
    base = compose_cmd() + ["-p", project, "-f", str(COMPOSE)]
    try:
        up = subprocess.run(base + ["up", "--scale", "searcher=3", "--abort-on-container-exit",
                                    "--exit-code-from", "server"], env=env, capture_output=True, text=True,
                            timeout=600)
        assert up.returncode == 0, f"compose up failed:\n{up.stdout[-4000:]}\n{up.stderr[-4000:]}"
        logs = subprocess.run(base + ["logs", "--no-color"], env=env, capture_output=True, text=True, timeout=120)
    finally:
        subprocess.run(base + ["down", "-v", "--remove-orphans"], env=env, capture_output=True, timeout=300)
    header, steps, end = read_trace(out / "trace.jsonl")
    assert header["mode"] == "run" and end is not None and len(steps) == end["steps"] > 0, logs.stdout[-3000:]
    assert [s["id"] for s in header["config"]["searchers"]] == [0, 1, 2]
    assert all(all(s["obs"] is not None for s in step["searchers"]) for step in steps)

    assert step_lines(out / "trace.jsonl") == sim_step_lines(tmp_path / "sim", seed=4,
                                                        settings=[*SETTINGS, "--set", "searchers.count=3"])

    # every container recorded its part under the id of the run id; mts replay's merge joins them
    parts = sorted(p.name for p in (out / PARTS_DIR).glob("*.rrd"))
    assert parts == ["searcher-0.rrd", "searcher-1.rrd", "searcher-2.rrd", "server.rrd", "target.rrd"]
    reader = RrdReader(recording_of(out))
    assert [r.recording_id for r in reader.recordings()] == [recording_id_for("compose")]
    rows: dict[str, list] = {}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        if "step" in batch.schema.names:
            rows.setdefault(chunk.entity_path, []).extend(batch.column("step").to_pylist())
    n = len(steps)
    for entity in ("/metrics/entropy", "/world/belief/posterior", "/world/target",
                   "/world/searchers/0", "/world/searchers/1", "/world/searchers/2"):
        assert sorted(rows.get(entity, [])) == list(range(n)), entity


def test_the_secure_swarm_under_compose_equals_sim(image, tmp_path):
    """`mts security compose`: one service per searcher, each with only its own credentials; TLS and the access
    rules in containers; the trace is mts sim's."""
    creds, compose_file, out = tmp_path / "creds", tmp_path / "secure.yaml", tmp_path / "out"
    out.mkdir()
    for argv in (["security", "init", str(creds), "--searchers", "2"],
                 ["security", "compose", str(creds), "--file", str(compose_file)]):
        done = subprocess.run([sys.executable, "-m", "common.cli", *argv], capture_output=True, text=True,
                              timeout=120, cwd=REPO)
        assert done.returncode == 0, done.stderr
    text = compose_file.read_text()
    mounts = [line for line in text.splitlines() if ":/secure/" in line]
    assert not any("ca.key" in line for line in mounts)  # the CA's key stays on the host
    assert [sum(f"{who}.key" in line for line in mounts) for who in ("server", "target", "searcher-0", "searcher-1")] \
        == [1, 1, 1, 1] and len(mounts) == 4 * 4  # each service: ca.pem, the manifest, its own .pem and .key
    project = f"mtssec{uuid.uuid4().hex[:8]}"
    env = {**os.environ, "MTS_IMAGE": image, "MTS_OUT": str(out), "MTS_SEED": "6", "MTS_SET": " ".join(SETTINGS),
           "MTS_RECORD_ARGS": ""}
    base = compose_cmd() + ["-p", project, "-f", str(compose_file)]
    try:
        up = subprocess.run(base + ["up", "--abort-on-container-exit", "--exit-code-from", "server"], env=env,
                            capture_output=True, text=True, timeout=600)
        assert up.returncode == 0, f"compose up failed:\n{up.stdout[-4000:]}\n{up.stderr[-4000:]}"
    finally:
        subprocess.run(base + ["down", "-v", "--remove-orphans"], env=env, capture_output=True, timeout=300)
    header, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and [s["id"] for s in header["config"]["searchers"]] == [0, 1]
    assert step_lines(out / "trace.jsonl") == sim_step_lines(tmp_path / "sim", seed=6,
                                                        settings=[*SETTINGS, "--set", "searchers.count=2"])
