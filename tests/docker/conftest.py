"""What the docker tests share: the engine check, the image (built once per session by docker/build.sh), the
compose command and ``mts sim``'s step lines to compare a run with.

Skipped only where no Docker engine answers; ``.ci/run`` sets ``MTS_REQUIRE_DOCKER=1`` on machines that have
one, and then a missing engine is a failure, not a skip.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from common.contract.trace import step_lines

REPO = Path(__file__).resolve().parents[2]
IMAGE = f"mts:test-{os.getpid()}"


def engine_ok() -> bool:
    """A Docker engine answers ``docker info``."""
    if shutil.which("docker") is None:
        return False
    return subprocess.run(["docker", "info"], capture_output=True, timeout=60).returncode == 0


def require_engine() -> None:
    """Skip the test without a Docker engine (fail instead under ``MTS_REQUIRE_DOCKER=1``)."""
    if not engine_ok():
        if os.environ.get("MTS_REQUIRE_DOCKER") == "1":
            pytest.fail("MTS_REQUIRE_DOCKER=1 but no Docker engine answers `docker info`")
        pytest.skip("no Docker engine on this machine")


def compose_cmd() -> list[str]:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return ["docker", "compose"]


def sim_step_lines(out: Path, *, seed: int, settings: list[str]) -> list[str]:
    """The step lines of ``mts sim`` for these ``--set`` arguments and seed."""
    sim = subprocess.run([sys.executable, "-m", "common.cli", "sim", "--quiet", "--no-record", "--out", str(out),
                          "--seed", str(seed), *settings], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert sim.returncode == 0, sim.stderr
    return step_lines(out / "trace.jsonl")


@pytest.fixture(scope="session")
def image():
    """The mts image of this tree, built once for the session's docker tests (and removed after them);
    ``MTS_TEST_IMAGE=TAG``: that image instead, as it is (built from this tree by hand, for a quicker rerun)."""
    require_engine()
    if os.environ.get("MTS_TEST_IMAGE"):
        yield os.environ["MTS_TEST_IMAGE"]
        return
    env = {**os.environ, "MTS_IMAGE": IMAGE, "PYTHON": sys.executable}
    build = subprocess.run(["bash", str(REPO / "docker" / "build.sh")], env=env, capture_output=True, text=True,
                           timeout=1500)
    assert build.returncode == 0, f"docker/build.sh failed:\n{build.stdout[-3000:]}\n{build.stderr[-3000:]}"
    yield IMAGE
    subprocess.run(["docker", "image", "rm", "-f", IMAGE], capture_output=True, timeout=120)
