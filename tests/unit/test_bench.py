"""``mts bench``: the smallest row for real through the CLI, its JSON, and the error and skip paths.

No timing thresholds: speed is what the bench reports, never what a test asserts.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from common.cli import bench

KEYS = {"name", "mode", "grid", "searchers", "steps", "ms_per_step", "peak_rss_mb",
        "cpu_ms_per_step", "decision_ms_per_searcher", "decision_ms_per_step"}


def _mts(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "common.cli", *args], capture_output=True, text=True, timeout=300)


def test_smallest_row_through_the_cli(tmp_path):
    out = tmp_path / "bench.json"
    proc = _mts("bench", "--quick", "--only", "sim-10x10-m3", "--steps", "4", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(out.read_text(encoding="utf-8"))
    assert isinstance(rows, list) and len(rows) == 1
    row = rows[0]
    assert set(row) >= KEYS
    assert (row["name"], row["mode"], row["grid"], row["searchers"], row["steps"]) == ("sim-10x10-m3", "sim", [10, 10], 3, 4)
    for key in ("ms_per_step", "peak_rss_mb", "cpu_ms_per_step", "decision_ms_per_searcher", "decision_ms_per_step",
                "model_ms_per_step", "trace_ms_per_step"):
        assert isinstance(row[key], float) and row[key] > 0.0, key
    assert "sim-10x10-m3" in proc.stdout  # the table


def test_unknown_row_is_a_one_line_error():
    proc = _mts("bench", "--only", "no-such-row")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no-such-row" in lines[0] and "sim-10x10-m3" in lines[0]


def test_run_row_is_skipped_with_the_reason_when_mts_run_is_missing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench, "run_available", lambda: (False, "`mts run` is not registered"))
    out = tmp_path / "bench.json"
    args = argparse.Namespace(quick=True, json=str(out), only=["run-10x10-m3"], steps=None, repeat=1)
    assert bench.main(args) == 0
    assert "run row skipped: `mts run` is not registered" in capsys.readouterr().out
    assert json.loads(out.read_text(encoding="utf-8")) == []


def test_run_available_follows_the_command_list(monkeypatch):
    from common import cli

    monkeypatch.setattr(cli, "COMMANDS", ("sim",))
    assert bench.run_available()[0] is False
    monkeypatch.setattr(cli, "COMMANDS", ("sim", "run"))
    assert bench.run_available() == (True, "")


def test_repeat_reports_the_median_run_of_each_row(tmp_path):
    out = tmp_path / "bench.json"
    proc = _mts("bench", "--only", "sim-10x10-m3", "--steps", "3", "--repeat", "3", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("sim-10x10-m3 ... done") == 3  # one progress line per measurement
    (row,) = json.loads(out.read_text(encoding="utf-8"))
    runs = row["ms_per_step_runs"]
    assert len(runs) == 3 and runs == sorted(runs)
    assert row["ms_per_step"] == runs[1]


def test_median_run_takes_the_lower_middle_and_keeps_single_runs_as_they_are():
    measured = [{"name": "r", "ms_per_step": v, "other": v * 10} for v in (4.0, 1.0, 3.0, 2.0)]
    row = bench._median_run(measured)
    assert (row["ms_per_step"], row["other"], row["ms_per_step_runs"]) == (2.0, 20.0, [1.0, 2.0, 3.0, 4.0])
    assert bench._median_run(measured[:1]) == measured[0]


def test_repeat_below_one_is_a_one_line_error():
    proc = _mts("bench", "--only", "sim-10x10-m3", "--repeat", "0")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["mts bench: invalid --repeat 0: must be an integer >= 1"]
