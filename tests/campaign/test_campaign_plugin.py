"""The example's campaign file (examples/sweep/SWEEP.toml): a plug-in scenario beside the paper's searcher, in
worker processes that import the plug-in as the config names it (docs/policies.md)."""

from __future__ import annotations

import csv
from pathlib import Path

from common.campaign.runner import run_campaign

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sweep"


def test_the_example_campaign_runs_the_plugin_against_the_lookahead(tmp_path, cache_dir, tiny, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.setenv("PYTHONPATH", str(EXAMPLE))  # the workers' too
    run_campaign(["SWEEP"], out=tmp_path / "out", runs=3, jobs=2, overrides=tiny, progress=False,
                 experiments_dir=EXAMPLE)
    with open(tmp_path / "out" / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert sorted((r["scenario"], r["searcher_policy"]) for r in rows) == sorted(
        [("lookahead", "lookahead")] * 3 + [("sweep", "mts_sweep:Sweep")] * 3)
    seeds = {name: sorted(r["seed"] for r in rows if r["scenario"] == name) for name in ("lookahead", "sweep")}
    assert seeds["lookahead"] == seeds["sweep"]  # common random numbers: the same seeds for both
