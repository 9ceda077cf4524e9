"""The paper's claims (section Numerical Simulations) beside a campaign's numbers, each with a numeric criterion
and a verdict (pure: the statistics of :mod:`common.campaign.statistics` in, plain values out; no I/O).

The verdicts: agrees, partly, disagrees; undecided when our numbers cannot tell (e.g. every run censored);
not run. E5, the sensitivity study beyond the paper (docs/experiments.md, "E5: sensitivity (beyond the paper)"),
applies E2's claims to each of its readings (:func:`e5_summary`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.campaign.statistics import group_stats, one_fusion_test, quartiles, reading_rows
from common.model.strategies import strategy_family

MIN_IQR_DETECTED = 5  # claims about spread use an IQR only when at least this many runs detected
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


def _order_holds(values: Sequence[float | None]) -> bool:
    """Strictly increasing, None (beyond the limit) counted as +inf; two Nones do not order."""
    x = [math.inf if v is None else v for v in values]
    return all(a < b for a, b in zip(x, x[1:]))


def _verdict(hits: int, total: int) -> str:
    """``total`` decidable comparisons, ``hits`` of them as the paper says; none decidable: undecided."""
    if total == 0:
        return "undecided"
    return "agrees" if hits == total else ("disagrees" if hits == 0 else "partly")


def _iqr(cell: dict) -> float | None:
    return cell["iqr"] if cell["detected"] >= MIN_IQR_DETECTED else None


def _all_beyond(values) -> bool:
    return all(v is None for v in values)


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


def _claims_into(out: list[dict], reasons: dict[str, str]):
    """``claim(id, experiment, paper, criterion, ours, verdict)``: appends that claim's dict to ``out``, with
    ``reasons[id]`` as its reason when the verdict is partly or disagrees."""

    def claim(cid, experiment, paper, criterion, ours, verdict) -> None:
        out.append({"id": cid, "experiment": experiment, "paper": paper, "criterion": criterion, "ours": ours,
                    "verdict": verdict,
                    "reason": reasons.get(cid, "") if verdict in ("partly", "disagrees") else ""})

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
    add("E1.detects", "E1", f"reaches alpha-detection at step {E1_PAPER_STEP}",
        f"in >= {E1_MAJORITY:.0%} of the runs it detects the target's cell; the median detection step within a "
        f"factor 2 of {E1_PAPER_STEP} ([{E1_PAPER_STEP // 2}, {2 * E1_PAPER_STEP}])",
        f"{pop['correct']:.0%} of {n} runs detect the right cell ({pop['detection_rate']:.0%} detect); median "
        f"step {_fmt(med)} [{_fmt(pop['q1'])}, {_fmt(pop['q3'])}]",
        "agrees" if pop["correct"] >= E1_MAJORITY and near else
        ("partly" if pop["correct"] >= E1_MAJORITY else "disagrees"))
    within = pop["total_within_alpha"]
    add("E1.total", "E1", "at detection the total entropy has dropped below alpha",
        f"in >= {E1_MAJORITY:.0%} of the detected runs the total posterior entropy at the detection step "
        "<= alpha (the paper's definition bounds each cell's entropy, not their sum)",
        "no run detected" if within is None else
        f"{within:.0%} of the detected runs; median total entropy at detection "
        f"{bits(pop['entropy_at_detection'])} bits (alpha = {alpha:g})",
        "undecided" if within is None else verdict(within))


def _e3_claims(e3: dict, add) -> None:
    """E3's three claims on its accuracy levels (``e3[level]``: :func:`group_stats`), each passed to ``add``."""
    levels = ("high", "moderate", "low")
    limit = e3["high"]["max_steps"]
    meds = [e3[k]["censored_median"] for k in levels]
    add("E3.sooner", "E3", "higher accuracy yields shorter detection times",
        "censored medians high < moderate < low",
        ", ".join(f"{k} {_fmt(e3[k]['censored_median'], limit=limit)}" for k in levels),
        "undecided" if _all_beyond(meds) else
        "agrees" if _order_holds(meds) else ("partly" if _order_holds(meds[:2]) else "disagrees"))
    iqrs = [_iqr(e3[k]) for k in ("high", "moderate")]
    add("E3.variance", "E3", "... and smaller variance",
        f"IQR of detected runs: high <= moderate (an IQR counts only from >= {MIN_IQR_DETECTED} detected runs)",
        ", ".join(f"{k} {_fmt(e3[k]['iqr'])} ({e3[k]['detected']} detected)" for k in levels),
        "undecided" if None in iqrs else "agrees" if iqrs[0] <= iqrs[1] else "disagrees")
    rates = {k: e3[k]["detection_rate"] for k in levels}
    ok = (rates["low"] < 0.5) + (rates["high"] >= 0.9 and rates["moderate"] >= 0.9)
    add("E3.low_fails", "E3", f"only the low-accuracy case fails to detect within {limit} steps",
        "low detects in < 50% of runs; high and moderate in >= 90%",
        ", ".join(f"{k} {rates[k]:.0%} detected" for k in levels), _verdict(ok, 2))


def _e4_claims(e4: dict, add) -> None:
    """E4's three claims on its team sizes (``e4["m2"]`` ..: :func:`group_stats`), each passed to ``add``."""
    sizes = ("m2", "m3", "m4")
    limit = e4["m2"]["max_steps"]
    rates = {k: e4[k]["detection_rate"] for k in sizes}
    ok = (rates["m2"] <= 0.75) + (rates["m3"] >= 0.9 and rates["m4"] >= 0.9)
    add("E4.m2_fails", "E4", f"only m = 2 frequently fails to detect within {limit} steps",
        "m = 2 fails in >= 25% of runs; m = 3 and m = 4 detect in >= 90%",
        ", ".join(f"{k} {rates[k]:.0%} detected" for k in sizes), _verdict(ok, 2))
    meds = [e4[k]["censored_median"] for k in ("m4", "m3", "m2")]
    add("E4.sooner", "E4", "increasing the team size accelerates detection",
        "censored medians m = 4 < m = 3 < m = 2",
        ", ".join(f"{k} {_fmt(e4[k]['censored_median'], limit=limit)}" for k in sizes),
        "undecided" if _all_beyond(meds) else "agrees" if _order_holds(meds) else
        ("partly" if _order_holds(meds[:2]) or _order_holds(meds[1:]) else "disagrees"))
    iqrs = [_iqr(e4[k]) for k in ("m4", "m3", "m2")]
    known = [x for x in iqrs if x is not None]
    add("E4.variance", "E4", "... and reduces variability",
        f"IQR of detected runs: m = 4 <= m = 3 <= m = 2 (an IQR counts only from >= {MIN_IQR_DETECTED} "
        "detected runs)",
        ", ".join(f"{k} {_fmt(e4[k]['iqr'])} ({e4[k]['detected']} detected)" for k in sizes),
        "undecided" if len(known) < 2 else "agrees" if len(known) == 3 and iqrs[0] <= iqrs[1] <= iqrs[2] else
        ("partly" if known[0] <= known[1] else "disagrees"))


def e2_claims(e2: dict[str, dict], *, reasons: dict[str, str], experiment: str = "E2") -> list[dict]:
    """E2's four claims (detects, median, variance, learned hardest) on ``e2["<searcher>-<target>"]``
    (:func:`group_stats` of the nine pairs); dicts as :func:`evaluate_claims`'. E5 applies them to each of its
    readings."""
    out: list[dict] = []
    searchers, targets = E2_SEARCHERS, E2_TARGETS

    def add(cid, _experiment, paper, criterion, ours, verdict):
        out.append({"id": cid, "experiment": experiment, "paper": paper, "criterion": criterion, "ours": ours,
                    "verdict": verdict,
                    "reason": reasons.get(cid, "") if verdict in ("partly", "disagrees") else ""})

    limit = e2["lookahead-learned"]["max_steps"]
    rates = {f"{s}-{t}": e2[f"{s}-{t}"]["detection_rate"] for s in searchers for t in targets}
    add("E2.detects", "E2", f"every pair detects within {limit} steps (the box plots show detection steps for "
        "all nine pairs)", "each pair detects in >= 50% of its runs (so its median is a detection step)",
        "detection rates: " + ", ".join(f"{k} {v:.0%}" for k, v in rates.items()),
        _verdict(sum(v >= 0.5 for v in rates.values()), 9))
    lows, low_iqr, parts, iqr_parts = 0, 0, [], []
    decided_med = decided_iqr = 0
    for t in targets:
        med = {s: e2[f"{s}-{t}"]["censored_median"] for s in searchers}
        best = min(math.inf if v is None else v for v in med.values())
        mine = math.inf if med["lookahead"] is None else med["lookahead"]
        if not _all_beyond(med.values()):
            decided_med += 1
            lows += mine <= best
        parts.append(f"vs {t}: " + ", ".join(f"{s} {_fmt(med[s], limit=limit)}" for s in searchers))
        iqr = {s: _iqr(e2[f"{s}-{t}"]) for s in searchers}
        rate = {s: e2[f"{s}-{t}"]["detection_rate"] for s in searchers}
        ok = iqr["lookahead"] is not None and all(
            iqr[s] is None or iqr["lookahead"] <= iqr[s] or rate[s] < rate["lookahead"] for s in searchers)
        if not _all_beyond(iqr.values()):
            decided_iqr += 1
            low_iqr += ok
        iqr_parts.append(f"vs {t}: " + ", ".join(f"{s} {_fmt(iqr[s])} ({rate[s]:.0%} detected)" for s in searchers))
    add("E2.median", "E2", "the proposed searcher has a relatively low median detection step",
        "per target policy, the proposed searcher's censored median is the lowest of the three searchers",
        "censored medians: " + "; ".join(parts), _verdict(lows, decided_med))
    add("E2.variance", "E2", "... and a relatively low variance",
        "per target policy, the proposed searcher's IQR (detected runs, counted from >= "
        f"{MIN_IQR_DETECTED}) is the lowest, or the other searcher detects less often",
        "IQR: " + "; ".join(iqr_parts), _verdict(low_iqr, decided_iqr))
    hardest, decided, hparts = 0, 0, []
    for s in searchers:
        cell = {t: e2[f"{s}-{t}"] for t in targets}
        key = {t: (cell[t]["detection_rate"], -(math.inf if cell[t]["censored_median"] is None
                                                  else cell[t]["censored_median"])) for t in targets}
        if len(set(key.values())) > 1:  # all three equal (e.g. all censored): cannot tell
            decided += 1
            hardest += key["learned"] == min(key.values())
        hparts.append(f"{s}: " + ", ".join(
            f"{t} {cell[t]['detection_rate']:.0%}/{_fmt(cell[t]['censored_median'], limit=limit)}" for t in targets))
    add("E2.learned_hardest", "E2", "the learned target is the hardest adversary for every searcher",
        "per searcher, the learned target has the lowest detection rate (ties: the highest censored median)",
        "detection rate / censored median: " + "; ".join(hparts), _verdict(hardest, decided))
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
                if all(c["verdict"] == "agrees" for c in found):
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
                cells = pairs[pred].get((rule, alpha), {})
                row[rule] = max((c["detection_rate"] for c in cells.values() if c["runs"]), default=None)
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
