"""A plug-in policy under ``mts compose`` (docs/policies.md): each container installs the example's package from
its mounted folder, and the swarm, with 30 % of the messages lost, writes ``mts sim``'s step lines."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from common.contract.trace import step_lines

from .conftest import REPO, sim_step_lines

pytestmark = pytest.mark.docker

PACKAGE = REPO / "examples" / "sweep"
ENV = {**os.environ, "PYTHONPATH": str(PACKAGE)}  # the host resolves the config too: it imports the plug-in
SETTINGS = [item for a in ("grid=[6,6]", "searchers.count=2", "max_steps=15", "alpha=1e-6",
                           'searcher_policy="mts_sweep:Sweep"', 'target_policy="random"',
                           "training.episodes=4", "training.steps=10", "training.belief_points=21")
            for item in ("--set", a)]
LOSS = "".join(f"[messages.{channel}]\ndrop = 0.3\n" for channel in ("belief", "coverage", "report", "sense"))


def test_a_plugin_swarm_under_compose_equals_sim(image, tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(PACKAGE))  # for sim_step_lines' mts sim
    faults = tmp_path / "loss.toml"
    faults.write_text(LOSS)
    out = tmp_path / "run"
    run = subprocess.run([sys.executable, "-m", "common.cli", "compose", "--out", str(out), "--image", image,
                          "--plugin", str(PACKAGE), "--faults", str(faults), "--seed", "2", "--no-record", *SETTINGS],
                         capture_output=True, text=True, timeout=900, cwd=REPO, env=ENV)
    assert run.returncode == 0, run.stderr[-3000:]
    sim = sim_step_lines(tmp_path / "sim", seed=2, settings=SETTINGS)
    assert len(sim) == 15 and step_lines(out / "trace.jsonl") == sim
    summary = json.loads((out / "summary.json").read_text())
    assert summary["messages"]["dropped"] > 0 and summary["messages"]["rejected"] == 0
