"""Docker: build the image offline and run the swarm under docker compose, for real.

Skipped only where no Docker engine answers; ``.ci/run`` sets ``MTS_REQUIRE_DOCKER=1``
on machines that have one, and then a missing engine is a failure, not a skip.
The compose run's trace must equal ``mts sim``'s for the same config and seed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from common.cli.replay import recording_of
from common.contract.rundir import PARTS_DIR, recording_id_for
from common.contract.trace import read_trace, step_lines

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker" / "compose.yaml"
IMAGE = f"mts:test-{os.getpid()}"
SETTINGS = ["--set", "grid=[5,5]", "--set", "max_steps=25", "--set", "searcher_policy=greedy"]

pytestmark = pytest.mark.docker


def _engine_ok() -> bool:
    if shutil.which("docker") is None:
        return False
    return subprocess.run(["docker", "info"], capture_output=True, timeout=60).returncode == 0


def _compose_cmd() -> list[str]:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return ["docker", "compose"]


def _sim_step_lines(out: Path, *, seed: int, searchers: int) -> list[str]:
    """The step lines of ``mts sim`` for SETTINGS with this seed and team size."""
    sim = subprocess.run([sys.executable, "-m", "common.cli", "sim", "--quiet", "--no-record", "--out", str(out),
                          "--seed", str(seed), "--set", f"searchers.count={searchers}", *SETTINGS],
                         capture_output=True, text=True, timeout=600, cwd=REPO)
    assert sim.returncode == 0, sim.stderr
    return step_lines(out / "trace.jsonl")


@pytest.fixture(scope="module")
def image():
    if not _engine_ok():
        if os.environ.get("MTS_REQUIRE_DOCKER") == "1":
            pytest.fail("MTS_REQUIRE_DOCKER=1 but no Docker engine answers `docker info`")
        pytest.skip("no Docker engine on this machine")
    env = {**os.environ, "MTS_IMAGE": IMAGE, "PYTHON": sys.executable}
    build = subprocess.run(["bash", str(REPO / "docker" / "build.sh")], env=env, capture_output=True, text=True,
                           timeout=1500)
    assert build.returncode == 0, f"docker/build.sh failed:\n{build.stdout[-3000:]}\n{build.stderr[-3000:]}"
    yield IMAGE
    subprocess.run(["docker", "image", "rm", "-f", IMAGE], capture_output=True, timeout=120)


def test_compose_run_equals_sim(image, tmp_path):
    out = tmp_path / "compose"
    out.mkdir()
    project = f"mtstest{uuid.uuid4().hex[:8]}"
    env = {
        **os.environ, "MTS_IMAGE": image, "MTS_OUT": str(out), "MTS_SEARCHERS": "3", "MTS_SEED": "4",
        "MTS_SET": " ".join(SETTINGS),
    }
    base = _compose_cmd() + ["-p", project, "-f", str(COMPOSE)]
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

    assert step_lines(out / "trace.jsonl") == _sim_step_lines(tmp_path / "sim", seed=4, searchers=3)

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
    base = _compose_cmd() + ["-p", project, "-f", str(compose_file)]
    try:
        up = subprocess.run(base + ["up", "--abort-on-container-exit", "--exit-code-from", "server"], env=env,
                            capture_output=True, text=True, timeout=600)
        assert up.returncode == 0, f"compose up failed:\n{up.stdout[-4000:]}\n{up.stderr[-4000:]}"
    finally:
        subprocess.run(base + ["down", "-v", "--remove-orphans"], env=env, capture_output=True, timeout=300)
    header, steps, end = read_trace(out / "trace.jsonl")
    assert end is not None and [s["id"] for s in header["config"]["searchers"]] == [0, 1]
    assert step_lines(out / "trace.jsonl") == _sim_step_lines(tmp_path / "sim", seed=6, searchers=2)
