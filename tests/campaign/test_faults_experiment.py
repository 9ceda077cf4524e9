"""experiments/faults.py end to end: real ``mts run`` processes per scenario and seed, table, JSON, PNG."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from common.contract import configfile
from common.model.sim import Simulation
from common.runtime.tables import target_value

pytestmark = pytest.mark.integration

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "faults.py"
SETS = ("grid=[7,7]", "max_steps=90", "training.episodes=4", "training.steps=10", "training.belief_points=21")
EXACT = ("none", "latency-10ms", "server-restart")  # faults that must not change a single step


def _sim_detections(seeds: int) -> list[int | None]:
    out = []
    for seed in range(seeds):
        config = configfile.load(None, overrides=list(SETS), seed=seed)
        *_, end = Simulation(config, target_value(config, quiet=True)).records()
        out.append(end["detected_at"])
    return out


def test_the_faults_experiment(tmp_path):
    json_path, png_path = tmp_path / "faults.json", tmp_path / "faults.png"
    drop, lost = "report-drop-30%", "report-drop-30%-no-recovery"
    argv = [sys.executable, str(SCRIPT), "--seeds", "2", "--scenarios", *EXACT, drop, lost,
            "--json", str(json_path), "--png", str(png_path)]
    for item in SETS:
        argv += ["--set", item]
    run = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-2000:]
    table = json.loads(json_path.read_text())["table"]
    assert list(table) == [*EXACT, drop, lost]
    rows = [line for line in run.stdout.splitlines() if line.startswith("| ") and not line.startswith("| scenario")]
    assert [line.split(" | ")[0][2:] for line in rows] == list(table)

    # latency within the deadline and a restarted server change nothing: each run detects where the sim does
    expected = _sim_detections(2)
    assert all(d is not None and d > 20 for d in expected)  # so the server's kill at step 10 came well before the end
    for scenario in EXACT:
        runs = table[scenario]["per_run"]
        assert [r["detected_at"] for r in runs] == expected, scenario
        assert all(r["exit_code"] == 0 and r["missing_reports"] == 0 for r in runs), scenario
    assert table["latency-10ms"]["median_ms_per_step"] > table["none"]["median_ms_per_step"] + 10  # 4 hops delayed
    for scenario in (*EXACT, drop):
        assert table[scenario]["same_as_clean"] == 2 and table[scenario]["failed"] == 0, scenario
    # with recovery the dropped reports are asked for again: no report missing, the clean run's steps
    recovered = table[drop]["per_run"]
    assert all(r["exit_code"] == 0 and r["missing_reports"] == 0 and r["recovered"] > 0 for r in recovered)
    # without, they are missing evidence: the runs go on, with reports missing
    drops = table[lost]["per_run"]
    assert all(r["exit_code"] == 0 and r["missing_reports"] > 0 and r["dropped"] > 0 for r in drops)
    assert table[lost]["same_as_clean"] == 0
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_unknown_scenario_is_one_line_and_exit_code_2():
    run = subprocess.run([sys.executable, str(SCRIPT), "--scenarios", "meteor"], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "faults.py: unknown scenario 'meteor'; known: " + ", ".join(
            ["none", "latency-10ms", "report-drop-30%-no-recovery", "report-drop-30%", "all-drop-30%-no-recovery",
             "all-drop-30%", "all-drop-50%", "all-drop-30%+dup+reorder", "slow-target-50ms", "searcher-crash",
             "searcher-restart", "server-restart", "target-restart", "searcher-partition-300ms",
             "server-partition-300ms", "host-router-restart", "host-cut-2s", "host-latency-5ms"])]
