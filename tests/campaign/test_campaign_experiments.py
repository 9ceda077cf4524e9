"""Every experiment end to end with tiny run counts: CSV, configs, figures, report, CLI."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys

import pytest

from common.campaign.experiment import load_experiment, run_seed
from common.campaign.runner import run_campaign
from common.campaign.store import CSV_COLUMNS
from common.model.target_learning import training_hash

REQUIRED = ("experiment", "scenario", "searcher_policy", "target_policy", "pd", "pf", "m", "seed",
            "detected_at", "correct", "final_entropy", "steps", "wall_s")
SCENARIOS = {"E1": 1, "E2": 9, "E3": 3, "E4": 3}
FIGURES = ("E1_entropy.png", "E1_heatmaps.png", "E1_km.png", "E2_boxplot.png", "E2_km.png", "E3_boxplot.png",
           "E3_entropy.png", "E3_km.png", "E4_boxplot.png", "E4_entropy.png", "E4_km.png")


@pytest.fixture(scope="module")
def campaign(tmp_path_factory, cache_dir, tiny):
    out = tmp_path_factory.mktemp("campaign-all")
    with pytest.MonkeyPatch.context() as mp:  # a cache of its own, to count the tables trained
        mp.setenv("MTS_CACHE_DIR", str(tmp_path_factory.mktemp("cache-all")))
        result = run_campaign(["E1", "E2", "E3", "E4"], out=out, runs=2, jobs=2, overrides=tiny, progress=False)
    return out, result


def _rows(out):
    with open(out / "results.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def test_results_csv_has_one_row_per_run_with_the_columns(campaign):
    out, result = campaign
    rows = _rows(out)
    assert set(REQUIRED) <= set(CSV_COLUMNS) == set(rows[0])
    expected = sum(n * 2 for n in SCENARIOS.values())  # --runs 2 caps every experiment, E1's 30 too
    assert len(rows) == expected == result.ran
    keys = {(r["experiment"], r["scenario"], r["run"]) for r in rows}
    assert len(keys) == expected
    for r in rows:
        assert int(r["seed"]) == run_seed(r["experiment"], int(r["run"]))
        assert 1 <= int(r["steps"]) <= 8
        if r["detected_at"] == "":
            assert r["correct"] == "" and int(r["steps"]) == 8
        else:
            assert int(r["detected_at"]) == int(r["steps"]) - 1 and r["correct"] in ("true", "false")
        assert float(r["final_entropy"]) >= 0 and float(r["wall_s"]) > 0
        assert 0.0 <= float(r["rho"]) <= 1.0
    e4 = {r["scenario"]: int(r["m"]) for r in rows if r["experiment"] == "E4"}
    assert e4 == {"m2": 2, "m3": 3, "m4": 4}
    e3 = {(r["scenario"], float(r["pd"]), float(r["pf"])) for r in rows if r["experiment"] == "E3"}
    assert e3 == {("high", 0.95, 0.02), ("moderate", 0.8, 0.1), ("low", 0.6, 0.2)}
    e2 = {(r["searcher_policy"], r["target_policy"]) for r in rows if r["experiment"] == "E2"}
    assert len(e2) == 9


def test_phase1_is_trained_once_per_distinct_training_config(campaign, tiny):
    out, result = campaign
    hashes = {training_hash(sc.config) for e in SCENARIOS for sc in load_experiment(e, overrides=tiny).scenarios}
    # E1 = E3 moderate = E4 m3; E2; E3 high, low; E4 m2, m4.
    assert result.trained == len(hashes) == 6
    assert {r["training_hash"] for r in _rows(out)} == hashes


def test_configs_json_holds_the_resolved_config_of_every_scenario(campaign):
    out, _ = campaign
    data = json.loads((out / "configs.json").read_text())
    for exp_id, n in SCENARIOS.items():
        scenarios = data["experiments"][exp_id]["scenarios"]
        assert len(scenarios) == n
        for sc in scenarios.values():
            cfg = sc["config"]
            assert cfg["max_steps"] == 8 and cfg["alpha"] == 0.4 and cfg["initial_belief"] == 0.5
            assert "seed" not in cfg  # per run, in results.csv
    assert data["experiments"]["E2"]["scenarios"]["greedy-random"]["config"]["grid"] == [5, 5]
    assert data["experiments"]["E2"]["scenarios"]["greedy-random"]["config"]["searchers"][0]["pf"] == 0.3


def test_e1_keeps_its_trace_and_the_others_only_curves(campaign):
    out, _ = campaign
    traces = sorted(p.relative_to(out).as_posix() for p in (out / "traces").rglob("trace.jsonl"))
    assert traces == ["traces/E1/single/run-0000/trace.jsonl", "traces/E1/single/run-0001/trace.jsonl"]
    lines = (out / traces[0]).read_text().splitlines()
    header, steps = json.loads(lines[0]), [json.loads(x) for x in lines[1:]]
    assert header["type"] == "header" and steps[-1]["type"] == "end"
    curves = [json.loads(x) for x in (out / "curves.jsonl").read_text().splitlines()]
    assert len(curves) == len(_rows(out))
    e1 = next(c for c in curves if (c["experiment"], c["run"]) == ("E1", 0))  # the workers finish in any order
    assert e1["entropy"] == pytest.approx([s["entropy"] for s in steps[:-1]], abs=1e-6)
    assert e1["hit"] == "".join("1" if s["argmax"] == s["target"] else "0" for s in steps[:-1])


def _expected_figures(out) -> list[str]:
    """FIGURES, less the box plot of an experiment none of whose runs detected (the report says so instead)."""
    detected = {r["experiment"] for r in _rows(out) if r["detected_at"] != ""}
    return [f for f in FIGURES if not (f.endswith("_boxplot.png") and f.split("_")[0] not in detected)]


def test_figures_exist_and_are_valid_pngs_of_sensible_size(campaign, png):
    out, result = campaign
    assert sorted(p.name for p in result.figures) == sorted(_expected_figures(out))
    for name in _expected_figures(out):
        width, height = png(out / "figures" / name)
        assert 600 <= width <= 4000 and 300 <= height <= 3000, (name, width, height)


def test_report_has_the_sections_and_every_group(campaign):
    out, _ = campaign
    text = (out / "report.md").read_text()
    for section in ("## How the numbers are made", "## Parameters", "## E1: a single run", "## Detection statistics",
                    "## Theorem homogeneous", "## The paper's claims beside ours",
                    "## Where we differ from the paper"):
        assert section in text, section
    for name in _expected_figures(out):
        assert f"(figures/{name})" in text
    for name in sorted(set(FIGURES) - set(_expected_figures(out))):  # all censored: a sentence, not a plot
        exp_id = name.split("_")[0]
        section = text.split(f"\n## {exp_id}: ")[1].split("\n## ")[0]
        assert "runs were censored: none detected within 8 steps" in section, exp_id
    for claim in ("E1.falls", "E1.rebounds", "E1.argmax", "E1.detects", "E1.total",
                  "E2.median", "E2.learned_hardest", "E3.sooner", "E3.low_fails", "E4.m2_fails",
                  "E4.sooner"):
        assert f"| {claim} |" in text, claim
    stats = text.split("## Detection statistics")[1].split("## Theorem homogeneous")[0]
    assert len([line for line in stats.splitlines() if line.startswith("| E")]) == sum(SCENARIOS.values())
    assert "`max_steps` = 8" in text and "`alpha` = 0.4" in text  # every parameter is stated
    # every rate with its Wilson interval, every median with its bootstrap interval (censored runs counted)
    for line in [line for line in stats.splitlines() if line.startswith("| E")]:
        cells = line.split(" | ")
        assert re.fullmatch(r"\d+/\d+ \d+% \[\d+%, \d+%\]", cells[3]), line
        assert re.fullmatch(r"(> 8|[\d.]+) \[(> 8|[\d.]+), (> 8|[\d.]+)\]", cells[4]), line
    verdicts = {line.split(" | ")[0][2:]: line.split(" | ")[-1] for line in text.splitlines()
                if line.startswith("| E") and line.split(" | ")[0][2:] in ("E2.median", "E3.sooner", "E4.sooner")}
    for claim, verdict in verdicts.items():  # a tested ordering: holds, fails, or cannot tell at this many runs
        assert re.match(r"\*\*(holds|fails|cannot tell at \d+ runs \((about \d+ would tell|no run count tells"
                        r" at the observed effect)\))\*\*", verdict), (claim, verdict)


@pytest.mark.integration
def test_cli_runs_a_campaign_in_spawned_workers(tmp_path, cache_dir, tiny, png):
    out = tmp_path / "cli"
    args = [sys.executable, "-m", "common.cli", "campaign", "E4", "--out", str(out), "--runs", "1",
            "--jobs", "2", "--quiet", *[x for kv in tiny for x in ("--set", kv)]]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert len(_rows(out)) == 3
    png(out / "figures" / "E4_entropy.png")
    text = (out / "report.md").read_text()
    assert "(figures/E4_boxplot.png)" in text or "runs were censored: none detected within 8 steps" in text


@pytest.mark.parametrize("argv, needle", [
    (["campaign", "E9", "--out", "{tmp}"], "invalid experiment 'E9'"),
    (["campaign", "E2", "--out", "{tmp}", "--runs", "0"], "invalid --runs 0"),
    (["campaign", "E2", "--out", "{tmp}", "--set", "max_steps=0"], "max_steps = 0"),
])
@pytest.mark.integration
def test_cli_refuses_bad_input_with_one_line_and_exit_2(tmp_path, argv, needle):
    argv = [a.replace("{tmp}", str(tmp_path / "x")) for a in argv]
    done = subprocess.run([sys.executable, "-m", "common.cli", *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert needle in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
