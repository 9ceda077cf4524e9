"""A searcher that restarts while the server is down too: it joins the resumed server, and nothing is lost."""

from __future__ import annotations

import json
import subprocess

import pytest

from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.trace import step_lines

from .conftest import FAST_TRAINING, RUN_TIMEOUT_S, mts, set_args

pytestmark = pytest.mark.integration

SCENE = ("grid=[6,6]", "searchers.count=3", "searchers.pd=0.55", "searchers.pf=0.45", "alpha=0.01", "max_steps=60",
         'searcher_policy="greedy"')


def test_a_searcher_restarted_while_the_server_is_down_joins_the_resumed_server(tmp_path):
    """Both killed at step 10 (the server first, so it never sees the searcher go); the searcher comes back first
    and asks to join until the server is back. The resumed server waits for it as a member of the step it does
    again, and the searcher answers that step's broadcast with the report in its checkpoint: the trace is the
    uninterrupted run's and every process ends well."""
    faults = tmp_path / "faults.toml"
    faults.write_text('[[process]]\nrole = "server"\nkill_at_step = 10\nrestart_after_s = 0.8\n'
                      '[[process]]\nrole = "searcher"\nid = 1\nkill_at_step = 10\nrestart_after_s = 0.2\n')
    out = tmp_path / "run"
    run = subprocess.run(mts("run", "--quiet", "--no-record", "--out", str(out), "--faults", str(faults),
                             "--seed", "2", *set_args(*SCENE)), capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["process_faults"][:2] == ["step 10: SIGKILL server", "step 10: SIGKILL searcher 1"]
    assert [p["exit_code"] for p in summary["processes"] if p["role"] == "searcher" and p["id"] == 1] == [-9, 0]
    sim = tmp_path / "sim"
    sim.mkdir()
    run_sim(configfile.load(None, overrides=[*FAST_TRAINING, *SCENE], seed=2), sim)
    assert step_lines(out / "trace.jsonl") == step_lines(sim / "trace.jsonl")
