"""The campaign's statistics and claims (common.campaign.statistics, common.campaign.claims) on hand-made runs."""

from __future__ import annotations

import pytest

from common.campaign.claims import E2_SEARCHERS, E2_TARGETS, e1_population, e5_summary, evaluate_claims
from common.campaign.statistics import (
    censored_quantile,
    curve_band,
    entropy_shape,
    group_stats,
    one_fusion_test,
    theorem_check,
)
from common.model.config import resolve
from common.model.detection import detectability
from common.model.strategies import strategy_family


def run(detected_at, correct=True, *, steps=None, rho=0.5, cells=20.0, lam=1.2, max_steps=300):
    return {"detected_at": detected_at, "correct": None if detected_at is None else correct,
            "steps": steps or (max_steps if detected_at is None else detected_at + 1), "wall_s": 1.0, "cpu_s": 0.9,
            "max_steps": max_steps, "rho": rho, "mean_cells": cells, "mean_lambda": lam}


def test_group_stats_by_hand():
    rows = [run(10), run(20), run(30, correct=False), run(40), run(None)]
    s = group_stats(rows)
    assert (s["runs"], s["detected"], s["censored"]) == (5, 4, 1)
    assert s["detection_rate"] == pytest.approx(0.8)
    assert (s["q1"], s["median"], s["q3"]) == (17.5, 25.0, 32.5)  # linear interpolation on 10, 20, 30, 40
    assert s["false_detections"] == 1 and s["false_detection_rate"] == pytest.approx(0.25)
    assert s["censored_median"] == 30.0  # 10, 20, 30, 40, inf: the middle one


def test_censored_median_is_beyond_the_limit_when_more_than_half_never_detect():
    assert censored_quantile([5, None, None], 0.5) is None
    assert censored_quantile([5, None, None, 7], 0.5) == 7.0  # exactly half censored: the middle point
    assert censored_quantile([5, None, 9], 0.5) == 9.0
    assert group_stats([run(None), run(None)])["median"] is None


def test_theorem_check_uses_pooled_rho_and_rounded_c_and_lambda():
    rows = [run(None, steps=100, rho=0.2, cells=24.0, lam=1.1), run(49, rho=0.6, cells=26.0, lam=1.5)]
    th = theorem_check(rows, pd=0.8, pf=0.1, alpha=0.4)
    rho = (0.2 * 100 + 0.6 * 50) / 150
    assert th["rho"] == pytest.approx(rho)
    assert th["mean_cells"] == pytest.approx((24 * 100 + 26 * 50) / 150)
    assert (th["cells"], th["lam"]) == (25, 1)
    direct = detectability(pd=0.8, pf=0.1, lam=1, cells=25, rho=rho, alpha=0.4)
    assert th["lower"] == direct["lower"] and th["upper"] == direct["upper"] and th["holds"] == direct["holds"]


def test_curve_band_is_over_runs_still_searching():
    band = curve_band([[10, 8, 6], [12, 9], [14]], min_active=1)
    assert band["t"] == [0, 1, 2] and band["active"] == [3, 2, 1]
    assert band["median"] == [12, 8.5, 6]
    assert curve_band([[10, 8, 6], [12, 9], [14]], min_active=2)["t"] == [0, 1]


def test_entropy_shape_finds_fall_rebound_and_persistent_hits():
    h = [100, 60, 40, 30, 50, 70, 40, 20]
    hits = [0, 0, 1, 1, 1, 1, 1, 0]
    s = entropy_shape(h, hits, early_steps=5, persist=3)
    assert (s["h0"], s["early_min"], s["t_min"], s["rebound"]) == (100, 30, 3, 40)
    assert s["rises"] == 1 and s["first_persistent_hit"] == 2 and s["hit_steps"] == 5


def _cell(rate, med, iqr=10.0, runs=100):
    return {"detection_rate": rate, "censored_median": med, "median": med, "iqr": iqr,
            "q1": None if iqr is None else 1, "q3": None if iqr is None else 1 + iqr,
            "runs": runs, "detected": int(rate * runs), "max_steps": 300}


def test_spread_claims_ignore_an_iqr_of_too_few_detections():
    stats = {"E4": {"m2": _cell(0.02, None, 0.0), "m3": _cell(0.95, 90, 20), "m4": _cell(1.0, 60, 15)}}
    assert _verdicts(stats)["E4.variance"] == "partly"  # m2's IQR of 2 runs is not compared
    stats["E4"]["m4"] = _cell(1.0, 60, 30)
    assert _verdicts(stats)["E4.variance"] == "disagrees"


def _verdicts(stats):
    return {c["id"]: c["verdict"] for c in evaluate_claims(stats, e1=None, reasons={"E3.sooner": "why"})}


def test_claims_agree_disagree_and_undecided():
    good = {"E3": {"high": _cell(1.0, 40, 5), "moderate": _cell(0.95, 90, 20), "low": _cell(0.1, None)},
            "E4": {"m2": _cell(0.5, 250), "m3": _cell(0.95, 90, 20), "m4": _cell(1.0, 60, 15)}}
    v = _verdicts(good)
    assert v["E3.sooner"] == v["E3.variance"] == v["E3.low_fails"] == "agrees"
    assert v["E4.m2_fails"] == "agrees" and v["E4.sooner"] == "agrees"
    assert v["E1.detects"] == v["E2.median"] == "not run"
    bad = {"E3": {"high": _cell(0.3, None), "moderate": _cell(0.9, 100), "low": _cell(0.95, 50)}}
    claims = {c["id"]: c for c in evaluate_claims(bad, e1=None, reasons={"E3.sooner": "why"})}
    assert claims["E3.sooner"]["verdict"] == "disagrees" and claims["E3.sooner"]["reason"] == "why"
    assert claims["E3.low_fails"]["verdict"] == "disagrees"
    nothing = {"E3": {k: _cell(0.0, None, None) for k in ("high", "moderate", "low")}}
    assert _verdicts(nothing)["E3.sooner"] == "undecided"


def test_learned_hardest_needs_a_difference_to_decide():
    def e2(learned, others):
        return {"E2": {f"{s}-{t}": (learned if t == "learned" else others)
                       for s in ("lookahead", "greedy", "max_coverage")
                       for t in ("learned", "random", "max_distance")}}

    assert _verdicts(e2(_cell(0.5, None), _cell(0.9, 80)))["E2.learned_hardest"] == "agrees"
    assert _verdicts(e2(_cell(0.95, 50), _cell(0.9, 80)))["E2.learned_hardest"] == "disagrees"
    assert _verdicts(e2(_cell(0.0, None, None), _cell(0.0, None, None)))["E2.learned_hardest"] == "undecided"


def _e1_run(entropy, hits, detected_at, correct=True):
    return {"shape": entropy_shape(entropy, hits, early_steps=40, persist=5), "detected_at": detected_at,
            "correct": correct, "entropy": entropy}


def test_e1_claims_are_tested_on_every_run_with_numeric_criteria():
    falling = [94.0 - 2 * t for t in range(40)] + [14.0] * 60  # falls, never rebounds
    cycling = [94.0 - 3 * t for t in range(25)] + [30.0, 40.0, 28.0, 26.0, 45.0, 30.0] + [25.0] * 9 + [0.3] * 60
    hit_at_30 = [t >= 30 for t in range(100)]
    runs = [_e1_run(falling, hit_at_30, 80), _e1_run(cycling, hit_at_30, 90), _e1_run(cycling, [False] * 100, None)]
    pop = e1_population(runs, alpha=0.4)
    assert pop["runs"] == 3 and pop["falls"] == 1.0 and pop["cycles"] == pytest.approx(2 / 3)
    assert pop["persistent_hit"] == pytest.approx(2 / 3) and pop["first_hit_median"] == 30
    assert pop["detection_rate"] == pytest.approx(2 / 3) and pop["median"] == 85
    assert pop["entropy_at_detection"] == pytest.approx((14.0 + 0.3) / 2)
    assert pop["total_within_alpha"] == 0.5  # the cycling run's 0.3 bits, not the falling run's 14
    claims = {c["id"]: c for c in evaluate_claims({}, e1={"population": pop}, reasons={})}
    assert claims["E1.falls"]["verdict"] == claims["E1.rebounds"]["verdict"] == "agrees"
    assert claims["E1.argmax"]["verdict"] == "agrees"  # median step 30, at >= 10 alpha (34 and 30 bits there)
    assert claims["E1.detects"]["verdict"] == "agrees"  # 2 of 3 detect the right cell, median 85 in [41, 164]
    assert claims["E1.total"]["verdict"] == "agrees"  # half the detected runs are within alpha
    assert "in >= 50% of the runs" in claims["E1.falls"]["criterion"]
    long = falling + [14.0] * 200
    late = e1_population([_e1_run(long, hit_at_30, 200), _e1_run(long, hit_at_30, 250, correct=False)], alpha=0.4)
    late_claims = {c["id"]: c["verdict"] for c in evaluate_claims({}, e1={"population": late}, reasons={})}
    assert late_claims["E1.detects"] == "partly"  # half detect the right cell, but the median 225 is beyond 164
    assert late_claims["E1.total"] == "disagrees"
    assert late_claims["E1.rebounds"] == "disagrees"


# ---- E5: the one-fusion test and the summary of many readings

def _family():
    names, pis = strategy_family(1)
    return dict(zip(names, pis))


def test_the_one_fusion_test_bars_three_sensors_under_the_uniform_walk():
    family = _family()
    test = one_fusion_test(pd=0.8, pf=0.3, alpha=0.4, pi=family["uniform"], shape=(5, 5), sensors=3)
    assert not test["open"]
    assert (round(test["corner"], 2), round(test["edge"], 2), round(test["inside"], 2)) == (3.62, 4.14, 4.62)
    assert test["min"] == test["corner"] and test["max"] == test["inside"]
    assert one_fusion_test(pd=0.8, pf=0.3, alpha=0.4, pi=family["uniform"], shape=(5, 5), sensors=4)["open"]
    assert one_fusion_test(pd=0.8, pf=0.3, alpha=0.4, pi=family["lazy0.75"], shape=(5, 5), sensors=1)["open"]
    assert not one_fusion_test(pd=0.8, pf=0.3, alpha=0.9, pi=family["lazy0"], shape=(5, 5), sensors=6)["open"]


def _e5_inputs(detect: dict):
    """Nine E2 pairs under the uniform prediction, 6 runs each, scored for (max_cell, 0.4) and (non_peak, 0.4):
    ``detect[(rule, searcher, target)]`` = the detection steps of the detected runs (the rest censored)."""
    scenarios, selected, curves = {}, {}, {}
    for s in E2_SEARCHERS:
        for t in E2_TARGETS:
            name = f"{s}-{t}[prediction=uniform]"
            cfg = resolve({"grid": [5, 5], "max_steps": 400, "searchers": {"count": 3, "pd": 0.8, "pf": 0.3},
                           "searcher_policy": s, "target_policy": t, "prediction": "uniform"}, seed=0)
            scenarios[name] = {"label": name, "config": cfg}
            selected[name] = []
            for k in range(6):
                selected[name].append({**run(None, max_steps=400), "scenario": name, "run": k})
                scored = []
                for rule in ("max_cell", "non_peak"):
                    steps = detect.get((rule, s, t), [])
                    at = steps[k] if k < len(steps) else None
                    scored.append({"detection_rule": rule, "alpha": 0.4, "detected_at": at,
                                   "correct": None if at is None else True})
                curves[("E5", name, k)] = {"readings": scored, "pi_names": {"uniform": 400}}
    return scenarios, selected, curves


def test_e5_summary_finds_the_readings_that_reproduce_e2_and_checks_the_test_against_the_rates():
    detect = {}
    for s, base in zip(E2_SEARCHERS, (10, 30, 50)):  # the proposed searcher fastest and steadiest
        for t, late in zip(E2_TARGETS, (40, 0, 20)):  # the learned target the hardest
            spread = 1 if s == "lookahead" else 10
            detect[("non_peak", s, t)] = [base + late + spread * k for k in range(5)]
    scenarios, selected, curves = _e5_inputs(detect)
    summary = e5_summary(scenarios, selected, curves, readings=[("max_cell", 0.4), ("non_peak", 0.4)], reasons={})
    claims = {c["id"]: c["verdict"] for c in summary["claims"]["uniform"][("non_peak", 0.4)]}
    assert claims == {"E2.detects": "agrees", "E2.median": "agrees", "E2.variance": "agrees",
                      "E2.learned_hardest": "agrees"}
    assert summary["reproduces"] == [("uniform", "non_peak", 0.4)]  # max_cell never detects: undecided/disagrees
    row = next(r for r in summary["analytic"] if r["prediction"] == "uniform" and r["alpha"] == 0.4)
    assert (row["open"], row["max_cell"], row["agrees"]) == (False, 0.0, True)
    assert summary["pairs"]["uniform"][("non_peak", 0.4)]["lookahead-learned"]["detected"] == 5

    detect[("max_cell", "greedy", "random")] = [7]  # a barred reading that detects once: the test disagrees
    scenarios, selected, curves = _e5_inputs(detect)
    summary = e5_summary(scenarios, selected, curves, readings=[("max_cell", 0.4), ("non_peak", 0.4)], reasons={})
    row = next(r for r in summary["analytic"] if r["prediction"] == "uniform" and r["alpha"] == 0.4)
    assert row["max_cell"] == pytest.approx(1 / 6) and row["agrees"] is False
