"""E5, the sensitivity study, end to end on a few short runs: every scenario, its figures and its report section."""

from __future__ import annotations

import csv
import json
import re

import pytest

from common.campaign.experiment import load_experiment


@pytest.fixture(scope="module")
def e5(tmp_path_factory, cache_dir, short_campaign):
    return short_campaign(tmp_path_factory, "E5", runs=1)


def test_e5_is_e2s_pairs_under_three_predictions_and_the_team_sweep():
    exp = load_experiment("E5")
    pairs = [s for s in exp.scenarios if not s.name.startswith("team[")]
    team = [s for s in exp.scenarios if s.name.startswith("team[")]
    assert len(pairs) == 27 and {s.config["prediction"] for s in pairs} == {"learned", "uniform", "lazy0.75"}
    assert all(s.runs == 100 and len(s.config["searchers"]) == 3 for s in pairs)
    assert sorted((len(s.config["searchers"]), s.config["searchers"][0]["pf"]) for s in team) == [
        (m, pf) for m in (3, 4, 5, 6) for pf in (0.1, 0.2, 0.3)]
    assert all(s.runs == 30 and s.config["searcher_policy"] == "lookahead" and s.config["target_policy"] == "learned"
               for s in team)
    assert len(exp.readings) == 18


def test_every_e5_run_is_scored_for_every_reading_and_counts_its_strategies(e5):
    out, result = e5
    assert result.ran == 39
    with open(out / "results.csv", newline="") as handle:
        assert len(list(csv.DictReader(handle))) == 39
    for line in (out / "curves.jsonl").read_text().splitlines():
        curve = json.loads(line)
        assert len(curve["readings"]) == 18
        assert sum(curve["pi_names"].values()) == len(curve["entropy"])


def test_e5_report_has_the_verdict_the_test_beside_the_rates_and_the_heatmaps(e5, png):
    out, _ = e5
    report = (out / "report.md").read_text()
    for heading in ("## E5: sensitivity (beyond the paper)", "### Verdict",
                    "### The one-fusion test beside the measured rates", "### Team size and false alarms"):
        assert heading in report
    assert "| uniform | 0.4 | 3.62 / 4.14 / 4.62 | 3 | barred |" in report  # the lambda* for the uniform walk
    assert "The check can fail only on a barred reading" in report  # only barred readings are counted
    assert re.search(r"(\d+) of the (\d+) readings are barred, and the measured rates agree with the test in "
                     r"(\d+) of those \1\.", report)
    assert re.search(r"(\d+) of the (\d+) cells are barred, and the rates agree with the test in (\d+) of those "
                     r"\1\.", report)
    assert "### E5: the same runs under each reading" not in report  # the heatmaps replace the long table
    for name in ("E5_detection_rate.png", "E5_wrong_cell_rate.png", "E5_team.png"):
        width, height = png(out / "figures" / name)
        assert width > 800 and height > 300
        assert f"](figures/{name})" in report


def test_a_run_two_scenarios_share_is_simulated_once_and_recorded_under_both(e5):
    out, _ = e5
    with open(out / "results.csv", newline="") as handle:
        rows = {r["scenario"]: r for r in csv.DictReader(handle)}
    pair = rows["lookahead-learned[prediction=learned]"]
    team = rows["team[prediction=learned,searchers.count=3,searchers.pf=0.3]"]
    assert {**pair, "scenario": ""} == {**team, "scenario": ""}  # wall and CPU seconds too: one simulation
    assert "39 runs (38 simulated)" in (out / "report.md").read_text()  # and its time counts once
    curves = {json.loads(line)["scenario"]: json.loads(line) for line in (out / "curves.jsonl").read_text().splitlines()}
    assert curves["lookahead-learned[prediction=learned]"]["readings"] == \
        curves["team[prediction=learned,searchers.count=3,searchers.pf=0.3]"]["readings"]
