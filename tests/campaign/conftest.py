"""Shared pieces of the campaign tests: tiny overrides so every experiment runs in seconds."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

# A few steps per run and a small Phase 1 (its own cache key), so the whole folder stays fast.
TINY = ["max_steps=8", "training.episodes=2", "training.steps=4"]
# 12 steps: long enough for E5's lenient readings and E6's categorical belief to detect sometimes, short enough
# for their dozens of scenarios in seconds
SHORT = ["max_steps=12", "training.episodes=2", "training.steps=4"]


def _short_campaign(tmp_path_factory, experiment: str, *, runs: int):
    """``(out, result)``: ``experiment`` run end to end at :data:`SHORT`, ``runs`` runs a scenario, 2 jobs."""
    from common.campaign.runner import run_campaign

    out = tmp_path_factory.mktemp(experiment.lower())
    return out, run_campaign([experiment], out=out, runs=runs, jobs=2, progress=False, overrides=list(SHORT))


@pytest.fixture(scope="session")
def short_campaign() -> callable:
    return _short_campaign


def png_size(path: Path) -> tuple[int, int]:
    """Width and height of a PNG, checking its signature and IHDR chunk."""
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    assert data[-8:-4] == b"IEND", f"{path} is truncated"
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="session")
def tiny() -> list[str]:
    return list(TINY)


@pytest.fixture(scope="session")
def png() -> callable:
    return png_size


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory) -> Path:
    """A fresh Phase 1 cache for this session (children inherit it through the environment)."""
    path = tmp_path_factory.mktemp("mts-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MTS_CACHE_DIR", str(path))
        yield path
