"""Shared fixtures of the unit and property tests.

- Hypothesis runs a moderate number of examples with no deadline (the test
  machine is shared and loaded; speed is measured by ``mts bench``, never here).
- Every test gets a private Phase 1 cache (``MTS_CACHE_DIR``), so a stale table
  from an earlier code version can never stand in for a fresh one; the kernel
  builds stay shared (``MTS_KERNEL_DIR``).
- ``tiny_config`` resolves a config small enough for a test (tiny training,
  greedy searchers unless asked otherwise); ``value_for`` trains its Phase 1
  table once per session and config hash.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from hypothesis import settings

from common.kernels import compiled

settings.register_profile("mts", max_examples=60, deadline=None)
settings.register_profile("mts-thorough", max_examples=1000, deadline=None)
settings.load_profile(os.environ.get("MTS_HYPOTHESIS_PROFILE", "mts"))

# Phase 1 tiny enough for tests: a handful of simulated steps, 5 belief points.
TINY_TRAINING = ("training.episodes=1", "training.steps=2", "training.belief_points=5")


# The ahead-of-time kernels (common/kernels/compiled.py) stay where scripts/test.sh built them: they are keyed by
# their source, so they cannot be stale, and without them every process of a test compiles just in time.
# Set for the whole session, before any fixture of any scope starts a process.
os.environ["MTS_KERNEL_DIR"] = str(compiled.kernel_dir())


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("MTS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "mts-cache"))


@pytest.fixture
def tiny_config():
    """``tiny_config(*overrides, seed=None)``: a resolved config for a quick run."""
    from common.model.config import resolve

    def make(*overrides: str, seed: int | None = None) -> dict:
        base = ("grid=[5,5]", "max_steps=20", 'searcher_policy="greedy"', *TINY_TRAINING)
        return resolve(overrides=[*base, *overrides], seed=seed)

    return make


_VALUES: dict[str, object] = {}


@pytest.fixture
def value_for():
    """``value_for(config)``: the Phase 1 table of ``config`` (trained once per session)."""
    from common.model.target_learning import train_target_value, training_hash

    def get(config: dict):
        key = training_hash(config)
        if key not in _VALUES:
            _VALUES[key] = train_target_value(config)
        return _VALUES[key]

    return get


@pytest.fixture
def cli(capsys):
    """``cli(*argv)`` runs ``mts`` in process: ``(exit_code, stdout, stderr)``."""
    from common.cli import main

    def run(*argv: str) -> tuple[int, str, str]:
        capsys.readouterr()
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse refusals
            code = exc.code if isinstance(exc.code, int) else 2
        out, err = capsys.readouterr()
        return code, out, err

    return run


@pytest.fixture
def mts_process(tmp_path):
    """``mts_process(*argv)`` runs ``mts`` as a real OS process with a private cache."""
    env = {**os.environ, "MTS_CACHE_DIR": str(tmp_path / "proc-cache")}

    def run(*argv: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "common.cli", *argv], capture_output=True, text=True, env=env,
            timeout=timeout_s, check=False,
        )

    return run
