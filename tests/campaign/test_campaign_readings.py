"""A campaign of one's own: a [sweep] of config keys and runs scored for many readings of the detection test."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from common.campaign.experiment import load_experiment
from common.campaign.runner import run_campaign
from common.contract import configfile
from common.errors import ConfigError
from common.model.sim import Simulation
from common.runtime.tables import target_value

EXPERIMENT = """
[experiment]
id = "S1"
title = "a sweep with readings"
runs = 3
readings = { detection_rule = ["max_cell", "total", "non_peak"], alpha = [0.4, 0.8] }

[config]
grid = [5, 5]
max_steps = 40
searcher_policy = "greedy"
training = { episodes = 2, steps = 4, belief_points = 5 }

[sweep]
"searchers.count" = [2, 3]
"searchers.pf" = [0.1, 0.3]

[[scenario]]
name = "random"
target_policy = "random"
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("experiments")
    (d / "S1.toml").write_text(EXPERIMENT)
    return d


def test_a_sweep_is_the_cartesian_product_of_its_values(folder):
    exp = load_experiment("S1", directory=folder)
    names = [s.name for s in exp.scenarios]
    assert names == ["random[searchers.count=2,searchers.pf=0.1]", "random[searchers.count=2,searchers.pf=0.3]",
                     "random[searchers.count=3,searchers.pf=0.1]", "random[searchers.count=3,searchers.pf=0.3]"]
    teams = [(len(s.config["searchers"]), s.config["searchers"][0]["pf"]) for s in exp.scenarios]
    assert teams == [(2, 0.1), (2, 0.3), (3, 0.1), (3, 0.3)]
    assert len(exp.readings) == 6 and ("non_peak", 0.8) in exp.readings


@pytest.mark.parametrize(("edit", "match"), [
    (('alpha = [0.4, 0.8]', 'alpha = [1.4]'), r"experiment.readings.alpha = \[1.4\]"),
    (('"max_cell", "total"', '"max_cell", "sum"'), r"experiment.readings.detection_rule"),
    (('"searchers.pf" = [0.1, 0.3]', '"searchers.pf" = []'), r"sweep.searchers.pf = \[\]: must be a non-empty list"),
    (('"searchers.pf" = [0.1, 0.3]', '"searchers.pf" = [0.1, 7]'), r"S1/random\[searchers.count=2,searchers.pf=7\]"),
])
def test_bad_sweeps_and_readings_are_refused_in_one_line(tmp_path, edit, match):
    (tmp_path / "S1.toml").write_text(EXPERIMENT.replace(*edit))
    with pytest.raises(ConfigError, match=match):
        load_experiment("S1", directory=tmp_path)


def test_the_readings_of_a_campaign_are_what_separate_runs_report(folder, tmp_path, cache_dir):
    out = tmp_path / "campaign"
    run_campaign(["S1"], out=out, jobs=2, experiments_dir=folder, progress=False)
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 * 3
    curves = [json.loads(line) for line in (out / "curves.jsonl").read_text().splitlines()]
    exp = load_experiment("S1", directory=folder)
    configs = {s.name: s.config for s in exp.scenarios}
    checked = 0
    for curve in curves:
        assert [(r["detection_rule"], r["alpha"]) for r in curve["readings"]] == list(exp.readings)
        row = next(r for r in rows if (r["scenario"], int(r["run"])) == (curve["scenario"], curve["run"]))
        for reading in curve["readings"]:
            if (curve["run"], reading["alpha"]) != (0, 0.4):
                continue  # one run and alpha per scenario, every rule: separate runs are the slow part
            config = {**configs[curve["scenario"]], "seed": int(row["seed"]),
                      "detection_rule": reading["detection_rule"], "alpha": reading["alpha"]}
            *_, end = Simulation(config, target_value(config, quiet=True)).records()
            assert (reading["detected_at"], reading["correct"]) == (end["detected_at"], end["correct"])
            checked += 1
    assert checked == 4 * 3
    report = (out / "report.md").read_text()
    assert "S1: the same runs under each reading of the detection test" in report
    assert report.count("| non_peak | 0.8 |") == 4


@pytest.mark.integration
def test_the_cli_runs_an_experiment_file_of_ones_own(folder, tmp_path, cache_dir):
    done = subprocess.run([sys.executable, "-m", "common.cli", "campaign", "S1", "--experiments-dir", str(folder),
                           "--out", str(tmp_path / "c"), "--runs", "1", "--quiet", "--no-figures"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    unknown = subprocess.run([sys.executable, "-m", "common.cli", "campaign", "S9", "--experiments-dir", str(folder),
                              "--out", str(tmp_path / "d")], capture_output=True, text=True, timeout=60)
    assert unknown.returncode == 2 and unknown.stderr.count("\n") == 1 and "S9" in unknown.stderr


OWN_SWEEP = """
[experiment]
id = "S2"
runs = 3

[config]
grid = [5, 5]
max_steps = 5
searcher_policy = "greedy"
target_policy = "random"
training = { episodes = 2, steps = 4, belief_points = 5 }

[sweep]
prediction = ["learned", "uniform"]

[[scenario]]
name = "pairs"

[[scenario]]
name = "team"
runs = 2
sweep = { prediction = ["lazy0.75"], "searchers.count" = [2, 4] }
"""


def test_a_scenario_has_its_own_sweep_merged_over_the_files_and_its_own_runs(tmp_path, cache_dir):
    (tmp_path / "S2.toml").write_text(OWN_SWEEP)
    exp = load_experiment("S2", directory=tmp_path)
    assert [(s.name, s.runs) for s in exp.scenarios] == [
        ("pairs[prediction=learned]", 3), ("pairs[prediction=uniform]", 3),
        ("team[prediction=lazy0.75,searchers.count=2]", 2), ("team[prediction=lazy0.75,searchers.count=4]", 2)]
    assert [len(s.config["searchers"]) for s in exp.scenarios] == [3, 3, 2, 4]
    out = tmp_path / "c"
    run_campaign(["S2"], out=out, jobs=1, experiments_dir=tmp_path, progress=False, figures=False)
    with open(out / "results.csv", newline="") as handle:
        runs = sorted((r["scenario"], int(r["run"])) for r in csv.DictReader(handle))
    assert len(runs) == 3 + 3 + 2 + 2 and ("team[prediction=lazy0.75,searchers.count=4]", 1) in runs
    configs = json.loads((out / "configs.json").read_text())["experiments"]["S2"]
    assert configs["scenarios"]["team[prediction=lazy0.75,searchers.count=2]"]["runs"] == 2
    # --runs caps every scenario's count
    capped = run_campaign(["S2"], out=tmp_path / "d", runs=1, jobs=1, experiments_dir=tmp_path, progress=False,
                          figures=False)
    assert capped.ran == 4


@pytest.mark.parametrize(("edit", "match"), [
    (("runs = 2", "runs = 0"), r"scenario team: runs = 0: must be an integer >= 1"),
    (('sweep = { prediction = ["lazy0.75"]', 'sweep = { prediction = []'),
     r"scenario team: sweep.prediction = \[\]: must be a non-empty list"),
    (('sweep = { prediction = ["lazy0.75"], "searchers.count" = [2, 4] }', 'sweep = 3'),
     r"scenario team: sweep must be a table"),
])
def test_bad_scenario_sweeps_and_runs_are_refused_in_one_line(tmp_path, edit, match):
    (tmp_path / "S2.toml").write_text(OWN_SWEEP.replace(*edit))
    with pytest.raises(ConfigError, match=match):
        load_experiment("S2", directory=tmp_path)


def test_a_config_file_with_a_sweep_is_several_scenarios(folder):
    with pytest.raises(ConfigError, match="campaign file with 4 scenarios"):
        configfile.load(folder / "S1.toml")


def test_an_experiment_whose_runs_are_all_censored_gets_a_sentence(tmp_path, cache_dir):
    out = tmp_path / "censored"
    run_campaign(["E3"], out=out, runs=2, jobs=1, progress=False,
                 overrides=["max_steps=3", "alpha=0.01", "training.episodes=2", "training.steps=4"])
    report = (out / "report.md").read_text()
    assert "All 6 runs were censored: none detected within 3 steps" in report
    assert not (out / "figures" / "E3_boxplot.png").exists()
    assert " s of simulation in total" in report and "; 0 s of simulation" not in report
