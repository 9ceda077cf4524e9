"""The paper's claims (section Numerical Simulations) beside a campaign's numbers, each with a numeric criterion
and a verdict (pure: the statistics of :mod:`common.campaign.statistics` in, plain values out; no I/O).

E1's claims are about shares of its runs (agrees, partly, disagrees). The E2-E4 claims are tested: a rate
against its threshold by its Wilson 95 % interval, an ordering of times to detection by the exact sign test over
paired seeds, an ordering of spreads by a paired bootstrap; each says holds, fails or cannot tell (at this many
runs, with the runs that would tell: :func:`common.campaign.statistics.combine_tests`). Not run: not run.
E5, the sensitivity study beyond the paper (docs/experiments.md, "E5: sensitivity (beyond the paper)"),
applies E2's claims to each of its readings (:func:`e5_summary`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.campaign.statistics import (
    combine_tests,
    group_stats,
    one_fusion_test,
    paired_cells,
    paired_spread,
    quartiles,
    rate_verdict,
    reading_rows,
    wilson_interval,
)
from common.model.strategies import strategy_family

E2_SEARCHERS = ("lookahead", "greedy", "max_coverage")  # E2's pairs are named "<searcher>-<target>"
E2_TARGETS = ("learned", "random", "max_distance")

# E1's claims, as numbers (the paper states them for one run; we test them on E1's runs, each a seed):
E1_FALL = 0.75  # "drops sharply": the lowest entropy in the first 40 steps is at most this share of H(0)
E1_REBOUND = 0.10  # "rebounds": after that low the entropy climbs by at least this share of H(0) ...
E1_CYCLES = 2  # ... "through several cycles": at least this many climbs of 5% of H(0)
E1_ARGMAX_STEPS = (15, 45)  # "around step 30": the median first persistent argmax hit within this range
E1_FAR_ABOVE = 10.0  # "while entropy is still far above the threshold": total entropy >= this many alphas
E1_PAPER_STEP = 82  # "reaches alpha-detection at step 82": the median detection step within a factor 2 of it
E1_MAJORITY = 0.5  # a claim about the run holds in at least this share of the runs


def e1_population(runs: Sequence[dict], *, alpha: float) -> dict:
    """E1's claims over its runs. Each run: ``shape`` (:func:`entropy_shape` of its curve), ``detected_at``,
    ``correct`` and ``entropy`` (its total posterior entropy per step). Shares are of all runs (of the detected
    ones for ``total_within_alpha``); medians and quartiles over the runs that have the value (None if none)."""
    n = len(runs)
    shapes = [r["shape"] for r in runs]

    def share(flags) -> float:
        return sum(bool(f) for f in flags) / n if n else math.nan

    def median(values) -> float | None:
        values = [v for v in values if v is not None]
        return float(np.median(values)) if values else None

    persistent = [s["first_persistent_hit"] for s in shapes]
    at_hit = [r["entropy"][t] for r, t in zip(runs, persistent) if t is not None]
    detected = [r["detected_at"] for r in runs if r["detected_at"] is not None]
    at_detection = [r["entropy"][r["detected_at"]] for r in runs if r["detected_at"] is not None]
    qs = quartiles(detected)
    hq = quartiles([t for t in persistent if t is not None])
    return {
        "runs": n,
        "falls": share(s["early_min"] <= E1_FALL * s["h0"] for s in shapes),
        "rebound": share(s["rebound"] >= E1_REBOUND * s["h0"] for s in shapes),
        "cycles": share(s["rebound"] >= E1_REBOUND * s["h0"] and s["rises"] >= E1_CYCLES for s in shapes),
        "rebound_bits": median(s["rebound"] for s in shapes),
        "rises": median(s["rises"] for s in shapes),
        "persistent_hit": share(t is not None for t in persistent),
        "first_hit_median": hq[1] if hq else None,
        "first_hit_q1": hq[0] if hq else None,
        "first_hit_q3": hq[2] if hq else None,
        "entropy_at_first_hit": median(at_hit),
        "detection_rate": len(detected) / n if n else math.nan,
        "correct": share(r["detected_at"] is not None and r["correct"] for r in runs),
        "median": qs[1] if qs else None, "q1": qs[0] if qs else None, "q3": qs[2] if qs else None,
        "entropy_at_detection": median(at_detection),
        "total_within_alpha": (sum(h <= alpha for h in at_detection) / len(at_detection)) if at_detection else None,
        "alpha": alpha,
    }


def _fmt(x: float | None, *, limit: int | None = None) -> str:
    if x is None:
        return f"> {limit}" if limit is not None else "n/a"
    return f"{x:g}"










def evaluate_claims(stats: dict[str, dict[str, dict]], *, e1: dict | None, reasons: dict[str, str]) -> list[dict]:
    """Each claim of the paper's section Numerical Simulations beside our numbers.

    ``stats[experiment][scenario]`` is :func:`group_stats`; ``e1`` holds E1's
    run (``detected_at``, ``steps``, and :func:`entropy_shape` keys) and
    optionally ``population``: the fractions of E3 "moderate" runs (E1's config)
    with a rebound, >= 2 rises, and a persistent argmax hit. Returns
    dicts with ``id``, ``experiment``, ``paper``, ``ours``, ``criterion``,
    ``verdict`` (agrees, partly, disagrees; undecided when our numbers
    cannot tell, e.g. every run censored; not run) and ``reason`` (from
    ``reasons[id]`` when the verdict is partly or disagrees).
    """
    out: list[dict] = []
    claim = _claims_into(out, reasons)
    pop = (e1 or {}).get("population")  # every E1 claim on E1's runs (e1_population), with a numeric criterion
    if pop and pop["runs"]:
        _e1_claims(pop, claim)
    else:
        claim("E1.detects", "E1", f"reaches alpha-detection at step {E1_PAPER_STEP}", "", "E1 not run", "not run")
    e2 = stats.get("E2")
    if e2 and all(f"{s}-{t}" in e2 for s in E2_SEARCHERS for t in E2_TARGETS):
        out += e2_claims(e2, reasons=reasons)
    else:
        claim("E2.median", "E2", "proposed has low median and variance; learned target is hardest", "", "E2 not run",
              "not run")
    e3 = stats.get("E3")
    if e3 and all(k in e3 for k in ("high", "moderate", "low")):
        _e3_claims(e3, claim)
    else:
        claim("E3.sooner", "E3", "higher accuracy detects sooner; low fails", "", "E3 not run", "not run")
    e4 = stats.get("E4")
    if e4 and all(k in e4 for k in ("m2", "m3", "m4")):
        _e4_claims(e4, claim)
    else:
        claim("E4.m2_fails", "E4", "m = 2 often fails; more searchers detect sooner", "", "E4 not run", "not run")
    return out


NOT_AS_THE_PAPER = ("partly", "disagrees", "fails", "cannot tell")  # verdicts shown with the likeliest reason


def _claims_into(out: list[dict], reasons: dict[str, str], *, experiment: str | None = None):
    """``claim(id, experiment, paper, criterion, ours, verdict, runs_needed=None)``: appends that claim's dict to
    ``out`` (its experiment ``experiment`` when given), with ``reasons[id]`` as its reason when the verdict is not
    the paper's (:data:`NOT_AS_THE_PAPER`)."""

    def claim(cid, exp, paper, criterion, ours, verdict, runs_needed=None, *, reason_key=None) -> None:
        out.append({"id": cid, "experiment": experiment or exp, "paper": paper, "criterion": criterion,
                    "ours": ours, "verdict": verdict, "runs_needed": runs_needed,
                    "reason": reasons.get(reason_key or cid, "") if verdict in NOT_AS_THE_PAPER else ""})

    return claim


def _e1_claims(pop: dict, add) -> None:
    """E1's five claims on its runs (``pop``: :func:`e1_population`), each passed to ``add``."""
    n, alpha = pop["runs"], pop["alpha"]

    def bits(x: float | None) -> str:
        return "-" if x is None else f"{x:.1f}"

    def verdict(share_ok: float, *, partly: bool = False) -> str:
        return "agrees" if share_ok >= E1_MAJORITY else ("partly" if partly else "disagrees")

    add("E1.falls", "E1", "total posterior entropy drops sharply from its initial value",
        f"in >= {E1_MAJORITY:.0%} of the runs, the lowest entropy within the first 40 steps <= "
        f"{E1_FALL:.0%} of H(0)", f"{pop['falls']:.0%} of {n} runs", verdict(pop["falls"]))
    add("E1.rebounds", "E1", "then rebounds and goes through several cycles of decline and increase",
        f"in >= {E1_MAJORITY:.0%} of the runs, after that low a climb by >= {E1_REBOUND:.0%} of H(0) and "
        f">= {E1_CYCLES} climbs of 5% of H(0)",
        f"{pop['cycles']:.0%} of {n} runs ({pop['rebound']:.0%} rebound by >= {E1_REBOUND:.0%} of H(0)); "
        f"median rebound {bits(pop['rebound_bits'])} bits, median {_fmt(pop['rises'])} climbs",
        verdict(pop["cycles"], partly=pop["rebound"] >= E1_MAJORITY))
    lo, hi = E1_ARGMAX_STEPS
    med, far = pop["first_hit_median"], pop["entropy_at_first_hit"]
    in_range = med is not None and lo <= med <= hi
    far_above = far is not None and far >= E1_FAR_ABOVE * alpha
    add("E1.argmax", "E1", "the argmax cell first persistently sits on the target around step 30, "
        "while entropy is still far above the threshold",
        f"in >= {E1_MAJORITY:.0%} of the runs the argmax is the target for 5 steps in a row; the median first "
        f"such step in [{lo}, {hi}], at a median total entropy >= {E1_FAR_ABOVE:g} alpha",
        f"{pop['persistent_hit']:.0%} of {n} runs; first at median step {_fmt(med)} "
        f"[{_fmt(pop['first_hit_q1'])}, {_fmt(pop['first_hit_q3'])}], total entropy there {bits(far)} bits",
        "agrees" if pop["persistent_hit"] >= E1_MAJORITY and in_range and far_above else
        ("partly" if pop["persistent_hit"] >= E1_MAJORITY else "disagrees"))
    med = pop["median"]
    near = med is not None and E1_PAPER_STEP / 2 <= med <= 2 * E1_PAPER_STEP
    within = pop["total_within_alpha"]
    text_fails = within is not None and within < E1_MAJORITY  # the E1 text's reading (total entropy) fails
    correct = round(pop["correct"] * n)
    lo, hi = wilson_interval(correct, n)
    detects = ("agrees" if pop["correct"] >= E1_MAJORITY and near else
               ("partly" if pop["correct"] >= E1_MAJORITY else "disagrees"))
    add("E1.detects", "E1", f"reaches alpha-detection at step {E1_PAPER_STEP}",
        f"in >= {E1_MAJORITY:.0%} of the runs it detects the target's cell; the median detection step within a "
        f"factor 2 of {E1_PAPER_STEP} ([{E1_PAPER_STEP // 2}, {2 * E1_PAPER_STEP}]); under the paper's "
        "definition (detection_rule = max_cell) and under its E1 text (the total entropy below alpha, E1.total)",
        f"{correct}/{n} = {pop['correct']:.0%} [{lo:.0%}, {hi:.0%}] of the runs detect the right cell under "
        f"max_cell ({pop['detection_rate']:.0%} detect); median step {_fmt(med)} [{_fmt(pop['q1'])}, "
        f"{_fmt(pop['q3'])}]" + (f"; under the E1 text's total entropy only {within:.0%} of them are within alpha "
                                 "at that step" if text_fails else ""),
        "partly" if detects == "agrees" and text_fails else detects,
        reason_key="E1.detects.total" if detects == "agrees" and text_fails else None)
    add("E1.total", "E1", "at detection the total entropy has dropped below alpha",
        f"in >= {E1_MAJORITY:.0%} of the detected runs the total posterior entropy at the detection step "
        "<= alpha (the paper's definition bounds each cell's entropy, not their sum)",
        "no run detected" if within is None else
        f"{within:.0%} of the detected runs; median total entropy at detection "
        f"{bits(pop['entropy_at_detection'])} bits (alpha = {alpha:g})",
        "undecided" if within is None else verdict(within))


def _rate_text(cell: dict) -> str:
    """``12/30 = 40% [25, 58]``: detected / runs, the rate and its Wilson 95 % interval."""
    return (f"{cell['detected']}/{cell['runs']} = {cell['detection_rate']:.0%} "
            f"[{cell['rate_lo']:.0%}, {cell['rate_hi']:.0%}]")


def _median_text(cell: dict, limit: int) -> str:
    """The Kaplan-Meier median with its bootstrap 95 % interval: ``92 [80, 110]``, ``> 300 [250, > 300]``."""
    return (f"{_fmt(cell['censored_median'], limit=limit)} "
            f"[{_fmt(cell['median_lo'], limit=limit)}, {_fmt(cell['median_hi'], limit=limit)}]")


def _pair_text(name_a: str, name_b: str, test: dict) -> str:
    """``high before moderate in 20, after in 3, tied 7 (p = 0.0004)``."""
    return (f"{name_a} sooner than {name_b} in {test['a_sooner']} of {test['pairs']} seeds, later in "
            f"{test['b_sooner']}, tied {test['ties']} (sign test p = {test['p']:.2g})")


def _spread_text(name_a: str, name_b: str, test: dict) -> str:
    if test["diff"] is None:
        return f"IQR {name_a} - {name_b}: no paired runs"
    if test["both_unbounded"]:
        return f"IQR {name_a} and {name_b} both beyond the step limit (KM Q3 > limit): no spread to compare"
    if math.isinf(test["diff"]):  # one cell's Q3 is beyond the step limit: its IQR is unbounded
        wide, narrow = (name_b, name_a) if test["diff"] < 0 else (name_a, name_b)
        return f"IQR {narrow} finite, {wide}'s beyond the step limit (its KM Q3 > limit) in the point estimate"
    return (f"IQR {name_a} - {name_b} = {_fmt(test['diff'])} [{_fmt(test['lo'])}, {_fmt(test['hi'])}]")


def _tested(tests: Sequence[dict]) -> tuple[str, int | None]:
    """The verdict of a claim on ``tests`` (:func:`combine_tests`) and the runs that would tell."""
    combined = combine_tests(tests)
    return combined["verdict"], combined["runs_needed"]


def _order_tests(cells: dict, names: Sequence[str]) -> list[dict]:
    """The paired sign tests "each of ``names`` is sooner than the next" over the seeds both cells have."""
    return [paired_cells(cells[a], cells[b]) for a, b in zip(names, names[1:])]


def _spread_tests(cells: dict, names: Sequence[str], seed: int) -> list[dict]:
    """The paired bootstrap tests "each of ``names`` has an IQR at most the next one's"."""
    return [paired_spread(cells[a], cells[b], rng=np.random.default_rng([seed, i]))
            for i, (a, b) in enumerate(zip(names, names[1:]))]


def _sooner_text(stats: dict, names, order, tests, limit: int) -> str:
    """The evidence of a "sooner" claim: each group's KM median (in ``names`` order), then the paired test of
    each neighbouring pair of ``order``."""
    return ("KM medians " + ", ".join(f"{k} {_median_text(stats[k], limit)}" for k in names) + "; "
            + "; ".join(_pair_text(a, b, t) for (a, b), t in zip(zip(order, order[1:]), tests)))


def _e3_claims(e3: dict, add) -> None:
    """E3's three claims on its accuracy levels (``e3[level]``: :func:`group_stats`), each passed to ``add``."""
    levels = ("high", "moderate", "low")
    limit = e3["high"]["max_steps"]
    tests = _order_tests(e3, levels)
    add("E3.sooner", "E3", "higher accuracy yields shorter detection times",
        "over paired seeds, high detects sooner than moderate and moderate sooner than low (exact sign tests, "
        "two-sided 5 %; censored runs order when the other detected before the limit)",
        _sooner_text(e3, levels, levels, tests, limit), *_tested(tests))
    spread = _spread_tests(e3, ("high", "moderate"), 3)
    add("E3.variance", "E3", "... and smaller variance",
        "over paired seeds, high's Kaplan-Meier IQR is smaller than moderate's (paired bootstrap 95 % interval of "
        "the difference below 0)", _spread_text("high", "moderate", spread[0]), *_tested(spread))
    rates = [rate_verdict(e3["low"]["detected"], e3["low"]["runs"], threshold=0.5, above=False),
             *[rate_verdict(e3[k]["detected"], e3[k]["runs"], threshold=0.9, above=True) for k in ("high", "moderate")]]
    add("E3.low_fails", "E3", f"only the low-accuracy case fails to detect within {limit} steps",
        "low detects in < 50 % of runs; high and moderate in >= 90 % (Wilson 95 % intervals clear of the "
        "thresholds)", ", ".join(f"{k} {_rate_text(e3[k])}" for k in levels), *_tested(rates))


def _e4_claims(e4: dict, add) -> None:
    """E4's three claims on its team sizes (``e4["m2"]`` ..: :func:`group_stats`), each passed to ``add``."""
    sizes = ("m2", "m3", "m4")
    limit = e4["m2"]["max_steps"]
    rates = [rate_verdict(e4["m2"]["detected"], e4["m2"]["runs"], threshold=0.75, above=False),
             *[rate_verdict(e4[k]["detected"], e4[k]["runs"], threshold=0.9, above=True) for k in ("m3", "m4")]]
    add("E4.m2_fails", "E4", f"only m = 2 frequently fails to detect within {limit} steps",
        "m = 2 fails in >= 25 % of runs (detects in < 75 %); m = 3 and m = 4 detect in >= 90 % (Wilson 95 % "
        "intervals clear of the thresholds)", ", ".join(f"{k} {_rate_text(e4[k])}" for k in sizes), *_tested(rates))
    order = ("m4", "m3", "m2")
    tests = _order_tests(e4, order)
    add("E4.sooner", "E4", "increasing the team size accelerates detection",
        "over paired seeds, m = 4 detects sooner than m = 3 and m = 3 sooner than m = 2 (exact sign tests, "
        "two-sided 5 %)",
        _sooner_text(e4, sizes, order, tests, limit), *_tested(tests))
    spread = _spread_tests(e4, order, 4)
    add("E4.variance", "E4", "... and reduces variability",
        "over paired seeds, Kaplan-Meier IQR m = 4 < m = 3 < m = 2 (paired bootstrap 95 % intervals of the "
        "differences below 0)",
        "; ".join(_spread_text(a, b, t) for (a, b), t in zip(zip(order, order[1:]), spread)), *_tested(spread))


def e2_claims(e2: dict[str, dict], *, reasons: dict[str, str], experiment: str = "E2") -> list[dict]:
    """E2's four claims (detects, median, variance, learned hardest) on ``e2["<searcher>-<target>"]``
    (:func:`group_stats` of the nine pairs, their runs paired by seed); dicts as :func:`evaluate_claims`'. E5
    applies them to each of its readings."""
    out: list[dict] = []
    add = _claims_into(out, reasons, experiment=experiment)
    searchers, targets = E2_SEARCHERS, E2_TARGETS
    limit = e2["lookahead-learned"]["max_steps"]
    pairs = [f"{s}-{t}" for s in searchers for t in targets]
    rates = [rate_verdict(e2[k]["detected"], e2[k]["runs"], threshold=0.5, above=True) for k in pairs]
    add("E2.detects", "E2", f"every pair detects within {limit} steps (the box plots show detection steps for "
        "all nine pairs)", "each pair detects in >= 50 % of its runs (Wilson 95 % interval at or above 50 %)",
        "detection rates: " + ", ".join(f"{k} {_rate_text(e2[k])}" for k in pairs), *_tested(rates))
    med_tests, parts, spread_tests, spread_parts = [], [], [], []
    for j, t in enumerate(targets):
        mine = e2[f"lookahead-{t}"]
        found = []
        for s in searchers[1:]:
            test = paired_cells(mine, e2[f"{s}-{t}"])
            found.append(test)
            parts.append(f"vs {t}: " + _pair_text("proposed", s, test))
            spread = paired_spread(mine, e2[f"{s}-{t}"], rng=np.random.default_rng([2, j, len(spread_parts)]))
            spread_tests.append(spread)
            spread_parts.append(f"vs {t}: " + _spread_text("proposed", s, spread))
        med_tests += found
    add("E2.median", "E2", "the proposed searcher has a relatively low median detection step",
        "per target policy, over paired seeds the proposed searcher detects sooner than each other searcher "
        "(exact sign tests, two-sided 5 %)",
        "KM medians: " + "; ".join(f"vs {t}: " + ", ".join(f"{s} {_median_text(e2[f'{s}-{t}'], limit)}"
                                                         for s in searchers) for t in targets)
        + ". " + "; ".join(parts), *_tested(med_tests))
    add("E2.variance", "E2", "... and a relatively low variance",
        "per target policy, the proposed searcher's Kaplan-Meier IQR is smaller than each other searcher's "
        "(paired bootstrap 95 % interval of the difference below 0)", "; ".join(spread_parts),
        *_tested(spread_tests))
    hard_tests, hparts = [], []
    for s in searchers:
        for t in targets[1:]:
            test = paired_cells(e2[f"{s}-{t}"], e2[f"{s}-learned"])
            hard_tests.append(test)
            hparts.append(f"{s}: " + _pair_text(t, "learned", test))
    add("E2.learned_hardest", "E2", "the learned target is the hardest adversary for every searcher",
        "per searcher, over paired seeds, each other target is detected sooner than the learned one (exact sign "
        "tests, two-sided 5 %)",
        "detection rates: " + "; ".join(f"{s}: " + ", ".join(f"{t} {_rate_text(e2[f'{s}-{t}'])}" for t in targets)
                                        for s in searchers) + ". " + "; ".join(hparts), *_tested(hard_tests))
    return out


# E5, the sensitivity study (docs/experiments.md, "E5: sensitivity (beyond the paper)")

def _reading_stats(rows: Sequence[dict], curves: dict, experiment: str, reading: tuple[str, float]) -> dict:
    return group_stats(reading_rows(rows, curves, experiment=experiment, reading=reading))


def e5_summary(scenarios: dict[str, dict], selected: dict[str, list[dict]], curves: dict, *,
               readings: Sequence[tuple[str, float]], reasons: dict[str, str], experiment: str = "E5") -> dict:
    """E5's numbers from its runs, each scored for every reading.

    ``scenarios[name]`` holds ``label`` and ``config`` (as ``configs.json``); ``selected[name]`` the runs. A
    scenario whose config is E2's (3 searchers, p_f 0.3) with a base name ``<searcher>-<target>`` is a *pair*
    cell, keyed by its ``prediction``; one named ``team[...]`` a *team* cell, keyed by ``(m, p_f)``. Returns:

    - ``pairs[prediction][reading][pair]`` and ``team[(m, pf)][reading]``: :func:`group_stats`;
    - ``claims[prediction][reading]``: :func:`e2_claims` on that prediction's nine pairs under that reading;
    - ``reproduces``: the ``(prediction, rule, alpha)`` under which all four E2 claims agree;
    - ``analytic``: per prediction and alpha, :func:`one_fusion_test` for the team of three (for ``learned``,
      per strategy the server predicted with, and the share of steps whose strategy leaves the test open),
      beside the measured ``max_cell`` and ``total`` detection rates (the best pair) and whether they agree:
      a barred reading must never detect;
    - ``team_analytic[(m, pf)][alpha]``: the same test for the team sweep (learned prediction).
    """
    readings = [tuple(r) for r in readings]
    pairs: dict[str, dict] = {}
    team: dict[tuple[int, float], dict] = {}
    pair_runs: dict[str, list[dict]] = {}
    team_runs: dict[tuple[int, float], tuple[dict, list[dict]]] = {}
    some_config = None
    for name, sc in scenarios.items():
        cfg, rows = sc["config"], selected.get(name, [])
        base = name.split("[", 1)[0]
        if base == "team":
            key = (len(cfg["searchers"]), float(cfg["searchers"][0]["pf"]))
            team[key] = {r: _reading_stats(rows, curves, experiment, r) for r in readings}
            team_runs[key] = (cfg, rows)
        else:
            some_config = cfg
            pred = cfg["prediction"]
            pair_runs.setdefault(pred, []).extend(rows)
            for r in readings:
                pairs.setdefault(pred, {}).setdefault(r, {})[base] = _reading_stats(rows, curves, experiment, r)
    claims, reproduces = {}, []
    for pred, by_reading in pairs.items():
        for reading, cells in by_reading.items():
            if all(f"{s}-{t}" in cells and cells[f"{s}-{t}"]["runs"] for s in E2_SEARCHERS for t in E2_TARGETS):
                found = e2_claims(cells, reasons=reasons, experiment=experiment)
                claims.setdefault(pred, {})[reading] = found
                if all(c["verdict"] == "holds" for c in found):
                    reproduces.append((pred, *reading))
    alphas = sorted({a for _, a in readings})
    analytic = _analytic(pairs, pair_runs, some_config, alphas=alphas, curves=curves, experiment=experiment)
    team_analytic = _team_analytic(team_runs, alphas=alphas, curves=curves, experiment=experiment)
    return {"pairs": pairs, "team": team, "claims": claims, "reproduces": reproduces, "analytic": analytic,
            "team_analytic": team_analytic, "readings": readings, "alphas": alphas}


def _analytic(pairs: dict, pair_runs: dict[str, list[dict]], some_config: dict | None, *, alphas: list[float],
              curves: dict, experiment: str) -> list[dict]:
    """:func:`e5_summary`'s ``analytic``: per prediction and alpha, the one-fusion test for the pairs' team beside
    the measured ``max_cell`` and ``total`` detection rates of the best pair."""
    analytic: list[dict] = []
    if some_config is None:
        return analytic
    shape = tuple(some_config["grid"])
    names, pis = strategy_family(some_config["target_mobility"])
    family = dict(zip(names, pis))
    sensor = some_config["searchers"][0]
    m = len(some_config["searchers"])
    for pred in pairs:
        for alpha in alphas:
            row = {"prediction": pred, "alpha": alpha, "sensors": m}
            if pred == "learned":
                used = _strategy_steps(pair_runs[pred], curves, experiment)
                total = sum(used.values())
                tests = {n: one_fusion_test(pd=sensor["pd"], pf=sensor["pf"], alpha=alpha, pi=family[n],
                                            shape=shape, sensors=m) for n in used}
                row["open_share"] = (sum(c for n, c in used.items() if tests[n]["open"]) / total) if total else 0.0
                row["open"] = row["open_share"] > 0.0
                row["strategies"] = {n: {"steps": c, **tests[n]} for n, c in used.items()}
            else:
                row.update(one_fusion_test(pd=sensor["pd"], pf=sensor["pf"], alpha=alpha, pi=family[pred],
                                           shape=shape, sensors=m))
            for rule in ("max_cell", "total"):
                cells = [c for c in pairs[pred].get((rule, alpha), {}).values() if c["runs"]]
                best = max(cells, key=lambda c: c["detection_rate"], default=None)
                row[rule] = None if best is None else best["detection_rate"]
                row[f"{rule}_cell"] = best  # the best pair's cell: its rate with its Wilson interval
            measured = [row[r] for r in ("max_cell", "total") if row[r] is not None]
            row["agrees"] = None if not measured else (row["open"] or all(x == 0.0 for x in measured))
            analytic.append(row)
    return analytic


def _team_analytic(team_runs: dict[tuple[int, float], tuple[dict, list[dict]]], *, alphas: list[float],
                   curves: dict, experiment: str) -> dict[tuple[int, float], dict]:
    """:func:`e5_summary`'s ``team_analytic``: per team cell ``(m, p_f)`` and alpha, the share of the steps whose
    predicted strategy leaves the one-fusion test open, and the test under the uniform walk."""
    team_analytic: dict[tuple[int, float], dict] = {}
    for (m, pf), (cfg, rows) in team_runs.items():
        names, pis = strategy_family(cfg["target_mobility"])
        family = dict(zip(names, pis))
        used = _strategy_steps(rows, curves, experiment)
        total = sum(used.values())
        for alpha in alphas:
            def test(name, alpha=alpha, cfg=cfg, pf=pf, m=m, family=family):
                return one_fusion_test(pd=cfg["searchers"][0]["pd"], pf=pf, alpha=alpha, pi=family[name],
                                       shape=tuple(cfg["grid"]), sensors=m)

            opened = sum(c for n, c in used.items() if test(n)["open"])
            uniform = test("uniform")
            team_analytic.setdefault((m, pf), {})[alpha] = {
                "open_share": opened / total if total else 0.0, "uniform": uniform}
    return team_analytic


def _strategy_steps(rows: Sequence[dict], curves: dict, experiment: str) -> dict[str, int]:
    """Steps per strategy the server predicted with, over ``rows`` (their curve lines' ``pi_names``)."""
    used: dict[str, int] = {}
    for row in rows:
        for name, count in (curves.get((experiment, row["scenario"], row["run"])) or {}).get("pi_names", {}).items():
            used[name] = used.get(name, 0) + int(count)
    return used
