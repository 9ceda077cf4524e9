"""E6, the belief-model study, end to end on a few short runs: both models on the same seeds, the report section."""

from __future__ import annotations

import csv
import re

import pytest

from common.campaign.belief_study import e6_summary
from common.campaign.experiment import load_experiment
from common.model.config import belief_model


@pytest.fixture(scope="module")
def e6(tmp_path_factory, cache_dir, short_campaign):
    return short_campaign(tmp_path_factory, "E6", runs=2)  # the categorical belief detects in some on E2's 5x5


def test_e6_runs_every_scenario_under_both_models():
    exp = load_experiment("E6")
    bases: dict[str, set[str]] = {}
    for s in exp.scenarios:
        bases.setdefault(s.name.replace("belief_model=bernoulli", "").replace("belief_model=categorical", ""),
                         set()).add(belief_model(s.config))
    assert all(models == {"bernoulli", "categorical"} for models in bases.values())
    names = {s.name.split("[", 1)[0] for s in exp.scenarios}
    pairs = {f"{s}-{t}" for s in ("lookahead", "greedy", "max_coverage", "expected_peak")
             for t in ("learned", "random", "max_distance")}
    assert names == pairs | {"e3-high", "e3-moderate", "e3-low", "team"}
    assert len(exp.scenarios) == 2 * (12 + 3 + 12)
    e3 = [s for s in exp.scenarios if s.name.startswith("e3-")]
    assert all(s.config["grid"] == [10, 10] and s.config["max_steps"] == 300 for s in e3)


def test_e6_pairs_its_models_on_the_same_seeds(e6):
    out, result = e6
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 2 * 54
    seeds = {}
    for r in rows:
        seeds.setdefault(r["run"], set()).add(r["seed"])
    assert all(len(s) == 1 for s in seeds.values())  # run k of every scenario: one seed, both models


def test_e6_report_has_each_models_bound_the_pooled_test_and_a_verdict(e6, png):
    out, _ = e6
    report = (out / "report.md").read_text()
    assert "## E6: the belief model (beyond the paper)" in report
    assert "### Pooled, and the verdict on Remark rmk_dis" in report
    # E2's config under the uniform walk: three sensors are barred under Bernoulli (3.62 in a corner), not under
    # the categorical belief (1.59)
    assert re.search(r"\| proposed / learned \| B \|[^\n]*\| 3\.62 barred \|", report)
    assert re.search(r"\n\|\s+\| C \|[^\n]*\| 1\.59 \|", report)
    assert re.search(r"Bernoulli names a wrong cell less often\*\* \(wrong share of detections, B - C = [^)]*\): "
                     r"\*\*(holds|fails|cannot tell at \d+ and \d+ detections[^*]*)\*\*", report)
    width, height = png(out / "figures" / "E6_km_e3.png")
    assert width > 600 and height > 300 and "](figures/E6_km_e3.png)" in report


def test_e6_summary_counts_wrong_cells_and_pairs_runs_by_seed():
    """The numbers on fabricated runs: 4 seeds, Bernoulli detects once (right cell), categorical 3 times (one
    wrong), always sooner."""
    cfg = {"grid": [5, 5], "alpha": 0.4, "target_mobility": 1, "max_steps": 10,
           "searchers": [{"id": k, "pd": 0.8, "pf": 0.3} for k in range(3)]}

    def rows(name, detections):
        return [{"scenario": name, "run": k, "detected_at": d, "correct": None if d is None else c, "max_steps": 10,
                 "wall_s": 1.0, "cpu_s": 1.0, "steps": 10 if d is None else d + 1}
                for k, (d, c) in enumerate(detections)]

    scenarios = {"greedy-learned[belief_model=bernoulli]": {"label": "greedy / learned [belief_model=bernoulli]",
                                                           "config": cfg},
                 "greedy-learned[belief_model=categorical]": {"label": "greedy / learned [belief_model=categorical]",
                                                             "config": {**cfg, "belief_model": "categorical"}}}
    selected = {"greedy-learned[belief_model=bernoulli]": rows("b", [(9, True), (None, None), (None, None),
                                                                      (None, None)]),
                "greedy-learned[belief_model=categorical]": rows("c", [(3, True), (4, False), (5, True),
                                                                        (None, None)])}
    s = e6_summary(scenarios, selected)
    pooled = s["pooled"]["all"]
    assert pooled["bernoulli"] == {"runs": 4, "detected": 1, "wrong": 0}
    assert pooled["categorical"] == {"runs": 4, "detected": 3, "wrong": 1}
    assert pooled["sooner"]["b_sooner"] == 3 and pooled["sooner"]["a_sooner"] == 0
    # seed 0 is the only one both detected, both at the right cell: no discordant pair for McNemar
    assert {k: pooled["paired_wrong"][k] for k in ("only_b", "only_c", "both")} == {"only_b": 0, "only_c": 0, "both": 1}
    assert s["labels"]["greedy-learned"] == "greedy / learned"
    assert s["verdict"]["robust"] == "cannot tell"  # 0/1 against 1/3: no count that small tells
    assert s["bounds"]["greedy-learned"]["bernoulli"]["open"] is False
    assert s["bounds"]["greedy-learned"]["categorical"]["open"] is True
