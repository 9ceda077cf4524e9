"""A plug-in policy as a swarm of processes (docs/policies.md): the example's searcher policy under
``mts run`` with 30 % of the messages lost on every channel writes ``mts sim``'s step lines, byte for byte."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from common.contract.trace import step_lines

from .conftest import RUN_TIMEOUT_S, mts, set_args

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
# the example's package and the tests' plug-ins, importable by every process the launcher starts
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "examples" / "sweep"), str(ROOT / "tests")])}
SCENE = ("grid=[10,10]", "searchers.count=3", "alpha=1e-6", "max_steps=30", 'searcher_policy="mts_sweep:Sweep"',
         'target_policy="plugin_policies:Dodge"')
LOSS = "".join(f"[messages.{channel}]\ndrop = 0.3\n" for channel in ("belief", "coverage", "report", "sense"))


def _mts(tmp_path, command: str, name: str, *extra: str) -> Path:
    out = tmp_path / name
    proc = subprocess.run(mts(command, "--quiet", "--no-record", "--out", str(out), "--seed", "5", *extra),
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S, env=ENV, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_a_plugin_swarm_under_loss_is_the_sim(tmp_path):
    faults = tmp_path / "loss.toml"
    faults.write_text(LOSS)
    sim = _mts(tmp_path, "sim", "sim", *set_args(*SCENE))
    run = _mts(tmp_path, "run", "run", *set_args(*SCENE), "--faults", str(faults))
    assert len(step_lines(sim / "trace.jsonl")) == 30
    assert step_lines(run / "trace.jsonl") == step_lines(sim / "trace.jsonl")
    messages = json.loads((run / "summary.json").read_text())["messages"]
    assert messages["dropped"] > 0 and messages["recovered"] > 0 and messages["rejected"] == 0


def test_a_searcher_process_refuses_an_infeasible_move_and_counts_it(tmp_path):
    run = _mts(tmp_path, "run", "refused", *set_args("grid=[6,6]", "searchers.count=2", "alpha=1e-6", "max_steps=6",
                                                       'searcher_policy="plugin_policies:OffGrid"'))
    summary = json.loads((run / "summary.json").read_text())
    assert summary["steps"] == 6 and summary["messages"]["rejected"] == 2 * 5  # each searcher, each step t >= 1
    log = (run / "logs" / "searcher-0.log").read_text()
    assert "OffGrid" in log and "is refused" in log
