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


def _cell(steps, runs=30, max_steps=300):
    """A cell of ``runs`` runs (run k = seed k): ``steps[k]`` its detection step for k < len(steps), else censored."""
    return group_stats([{**run(steps[k] if k < len(steps) else None, max_steps=max_steps), "run": k}
                        for k in range(runs)])


def _verdicts(stats):
    return {c["id"]: c["verdict"] for c in evaluate_claims(stats, e1=None, reasons={"E3.sooner": "why"})}


def test_group_stats_has_intervals_and_the_km_median():
    s = _cell([50 + k for k in range(12)], runs=30)  # 12 of 30 detect: the Kaplan-Meier median is beyond 300
    assert (round(s["rate_lo"], 3), round(s["rate_hi"], 3)) == (0.246, 0.577)
    assert s["censored_median"] is None and s["median_hi"] is None and s["km_q1"] == 57.0
    assert s["by_run"][0] == (50.0, True) and s["by_run"][29] == (300.0, False)
    assert group_stats([run(None)] * 3)["median_lo"] is None


def test_ordering_claims_are_paired_sign_tests():
    fast, slow, never = list(range(20, 50)), list(range(60, 90)), []
    good = {"E3": {"high": _cell(fast), "moderate": _cell(slow), "low": _cell(never)},
            "E4": {"m2": _cell(slow[:10]), "m3": _cell(slow), "m4": _cell(fast)}}
    claims = {c["id"]: c for c in evaluate_claims(good, e1=None, reasons={"E3.sooner": "why"})}
    assert claims["E3.sooner"]["verdict"] == "holds"  # 30 of 30 seeds each way: p = 2^-29
    assert "sooner than moderate in 30 of 30 seeds" in claims["E3.sooner"]["ours"]
    assert claims["E4.sooner"]["verdict"] == "holds"
    # 30/30 detect: the Wilson lower bound 88.6 % is below 90 %: more runs would tell
    assert claims["E3.low_fails"]["verdict"] == "cannot tell" and claims["E3.low_fails"]["runs_needed"] > 30
    assert claims["E1.detects"]["verdict"] == claims["E2.median"]["verdict"] == "not run"
    bad = {"E3": {"high": _cell(slow), "moderate": _cell(fast), "low": _cell(fast)}}
    claims = {c["id"]: c for c in evaluate_claims(bad, e1=None, reasons={"E3.sooner": "why"})}
    assert claims["E3.sooner"]["verdict"] == "fails" and claims["E3.sooner"]["reason"] == "why"
    assert claims["E3.low_fails"]["verdict"] == "fails"  # low detects 30/30
    nothing = {"E3": {k: _cell(never) for k in ("high", "moderate", "low")}}
    claims = {c["id"]: c for c in evaluate_claims(nothing, e1=None, reasons={})}
    assert claims["E3.sooner"]["verdict"] == "cannot tell" and claims["E3.sooner"]["runs_needed"] is None
    few = {"E3": {"high": _cell([10, 12, 14]), "moderate": _cell([11, 13]), "low": _cell(never)}}
    claims = {c["id"]: c for c in evaluate_claims(few, e1=None, reasons={})}
    assert claims["E3.sooner"]["verdict"] == "cannot tell" and claims["E3.sooner"]["runs_needed"] > 30


def test_spread_claims_are_a_paired_bootstrap():
    narrow = [100 + (k % 5) for k in range(30)]
    wide = [40 + 6 * k for k in range(30)]
    stats = {"E4": {"m2": _cell(wide), "m3": _cell(wide), "m4": _cell(narrow)}}
    claims = {c["id"]: c for c in evaluate_claims(stats, e1=None, reasons={})}
    assert claims["E4.variance"]["verdict"] == "cannot tell"  # m3 and m2 have the same spread: no count tells
    stats["E4"]["m2"] = _cell([10 + 9 * k for k in range(30)])
    assert _verdicts(stats)["E4.variance"] == "holds"
    stats["E4"]["m4"] = _cell([5 + 10 * k for k in range(30)])
    assert _verdicts(stats)["E4.variance"] == "fails"


def test_learned_hardest_is_paired_over_seeds():
    def e2(learned, others):
        return {"E2": {f"{s}-{t}": (learned if t == "learned" else others)
                       for s in ("lookahead", "greedy", "max_coverage")
                       for t in ("learned", "random", "max_distance")}}

    assert _verdicts(e2(_cell(list(range(100, 115))), _cell(list(range(50, 80)))))["E2.learned_hardest"] == "holds"
    assert _verdicts(e2(_cell(list(range(10, 40))), _cell(list(range(50, 80)))))["E2.learned_hardest"] == "fails"
    none = e2(_cell([]), _cell([]))
    claims = {c["id"]: c for c in evaluate_claims(none, e1=None, reasons={})}
    assert claims["E2.learned_hardest"]["verdict"] == "cannot tell"
    assert claims["E2.detects"]["verdict"] == "fails"  # 0/30 everywhere: the Wilson upper bound is 11 %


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
    assert "[21%, 94%]" in claims["E1.detects"]["ours"]  # Wilson for 2/3
    assert "in >= 50% of the runs" in claims["E1.falls"]["criterion"]
    long = falling + [14.0] * 200
    late = e1_population([_e1_run(long, hit_at_30, 200), _e1_run(long, hit_at_30, 250, correct=False)], alpha=0.4)
    late_claims = {c["id"]: c["verdict"] for c in evaluate_claims({}, e1={"population": late}, reasons={})}
    assert late_claims["E1.detects"] == "partly"  # half detect the right cell, but the median 225 is beyond 164
    # detects near step 82 under max_cell, but the E1 text's total entropy is above alpha there: partly, and why
    text = [_e1_run(falling, hit_at_30, 80), _e1_run(falling, hit_at_30, 90)]
    found = {c["id"]: c for c in evaluate_claims(
        {}, e1={"population": e1_population(text, alpha=0.4)}, reasons={"E1.detects.total": "two readings"})}
    assert found["E1.detects"]["verdict"] == "partly" and found["E1.detects"]["reason"] == "two readings"
    assert found["E1.total"]["verdict"] == "disagrees"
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
    """Nine E2 pairs under the uniform prediction, 30 runs each (run k = seed k), scored for (max_cell, 0.4) and
    (non_peak, 0.4):
    ``detect[(rule, searcher, target)]`` = the detection steps of the detected runs (the rest censored)."""
    scenarios, selected, curves = {}, {}, {}
    for s in E2_SEARCHERS:
        for t in E2_TARGETS:
            name = f"{s}-{t}[prediction=uniform]"
            cfg = resolve({"grid": [5, 5], "max_steps": 400, "searchers": {"count": 3, "pd": 0.8, "pf": 0.3},
                           "searcher_policy": s, "target_policy": t, "prediction": "uniform"}, seed=0)
            scenarios[name] = {"label": name, "config": cfg}
            selected[name] = []
            for k in range(30):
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
            detect[("non_peak", s, t)] = [base + late + spread * k for k in range(28)]
    scenarios, selected, curves = _e5_inputs(detect)
    summary = e5_summary(scenarios, selected, curves, readings=[("max_cell", 0.4), ("non_peak", 0.4)], reasons={})
    claims = {c["id"]: c["verdict"] for c in summary["claims"]["uniform"][("non_peak", 0.4)]}
    assert claims == {"E2.detects": "holds", "E2.median": "holds", "E2.variance": "holds",
                      "E2.learned_hardest": "holds"}
    assert summary["reproduces"] == [("uniform", "non_peak", 0.4)]  # max_cell never detects: undecided/disagrees
    row = next(r for r in summary["analytic"] if r["prediction"] == "uniform" and r["alpha"] == 0.4)
    assert (row["open"], row["max_cell"], row["agrees"]) == (False, 0.0, True)
    assert summary["pairs"]["uniform"][("non_peak", 0.4)]["lookahead-learned"]["detected"] == 28

    detect[("max_cell", "greedy", "random")] = [7]  # a barred reading that detects once: the test disagrees
    scenarios, selected, curves = _e5_inputs(detect)
    summary = e5_summary(scenarios, selected, curves, readings=[("max_cell", 0.4), ("non_peak", 0.4)], reasons={})
    row = next(r for r in summary["analytic"] if r["prediction"] == "uniform" and r["alpha"] == 0.4)
    assert row["max_cell"] == pytest.approx(1 / 30) and row["agrees"] is False
