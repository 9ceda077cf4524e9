"""E5, the sensitivity study: its figures and its part of ``report.md`` (an edge module: it writes PNG files).

The numbers are :func:`common.campaign.claims.e5_summary`'s; what E5 is and why is in
docs/experiments.md, "E5: sensitivity (beyond the paper)".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.campaign.claims import E2_SEARCHERS, E2_TARGETS, e5_summary
from common.campaign.markdown import table as _table

RULES = ("max_cell", "total", "non_peak")
SHORT = {"lookahead": "proposed", "greedy": "greedy", "max_coverage": "max-cov",
         "learned": "learned", "random": "random", "max_distance": "max-dist"}
CLAIM_LETTERS = {"E2.detects": "D", "E2.median": "M", "E2.variance": "V", "E2.learned_hardest": "H"}
PREDICTION_TEXT = {"learned": "learned (Algorithm 1)", "uniform": "uniform walk", "lazy0.75": "lazy walk, stay 0.75"}


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.0f}%"


def _rate_ci(cell: dict | None) -> str:
    """A cell's detection rate with its Wilson 95 % interval: ``40% [25, 58]``; ``–`` without runs."""
    if cell is None or not cell["runs"]:
        return "–"
    return f"{cell['detection_rate']:.0%} [{100 * cell['rate_lo']:.0f}, {100 * cell['rate_hi']:.0f}]"


def _rate(cell: dict | None, key: str, missing=np.nan):
    """``cell[key]`` of a :func:`group_stats` cell; ``missing`` for no cell, no runs or no value."""
    if cell is None or not cell["runs"] or cell[key] is None:
        return missing
    return cell[key]


def _barred(summary: dict, prediction: str, rule: str, alpha: float) -> bool:
    """The one-fusion test bars ``rule`` (max_cell and total only) under ``prediction`` at ``alpha``."""
    if rule == "non_peak":
        return False
    row = next((r for r in summary["analytic"] if r["prediction"] == prediction and r["alpha"] == alpha), None)
    return row is not None and not row["open"]


def section(experiment: dict, selected: dict, curves: dict, *, fig_dir: Path, reasons: dict) -> tuple[list[str], list[Path]]:
    """E5's report lines and figures from ``configs.json``'s entry for it, its runs and the curve lines."""
    summary = e5_summary(experiment["scenarios"], selected, curves, readings=experiment["readings"],
                         reasons=reasons)
    pngs: list[Path] = []
    L = ["## E5: sensitivity (beyond the paper)", "", experiment["claim"], "",
         "Every run went on after its own detection and was scored for each reading (detection rule, alpha) at "
         "once; a reading's detection step is what a run configured with it reports. Rates are over the runs of a "
         "cell; the wrong-cell rate is over its detections.", ""]
    predictions = [p for p in ("learned", "uniform", "lazy0.75") if p in summary["pairs"]] + \
        [p for p in summary["pairs"] if p not in ("learned", "uniform", "lazy0.75")]
    if predictions:
        pngs += _pair_figures(summary, predictions, fig_dir=fig_dir)
    if summary["team"]:
        pngs.append(_team_figure(summary, fig_dir=fig_dir))
    L += _verdict_lines(summary, predictions, pngs)
    L += _analytic_lines(summary)
    if summary["team"]:
        L += _team_lines(summary, selected, pngs)
    return L, pngs


def _pair_figures(summary: dict, predictions: list[str], *, fig_dir: Path) -> list[Path]:
    """The detection and wrong-cell rates of E2's pairs per prediction, rule and alpha (hatched where barred)."""
    from common.campaign import figures  # matplotlib is the campaign extra's: imported only to draw, as report's

    alphas = summary["alphas"]
    pngs = []
    pairs = [f"{s}-{t}" for t in E2_TARGETS for s in E2_SEARCHERS]
    ylabels, groups = [], []
    for k, pred in enumerate(predictions):
        ylabels += [f"{pred}: {SHORT[p.split('-')[0]]} / {SHORT[p.split('-')[1]]}" for p in pairs]
        if k < len(predictions) - 1:
            groups.append(len(ylabels) - 1)
    for name, key, what, lo, hi in (
            ("E5_detection_rate.png", "detection_rate", "detection rate", "rate_lo", "rate_hi"),
            ("E5_wrong_cell_rate.png", "false_detection_rate", "wrong-cell rate (of detections)", "wrong_lo", "wrong_hi")):
        panels, widest = [], 0.0
        for rule in RULES:
            values, marks = [], []
            for pred in predictions:
                for pair in pairs:
                    row, mrow = [], []
                    for alpha in alphas:
                        cell = summary["pairs"][pred].get((rule, alpha), {}).get(pair)
                        row.append(_rate(cell, key))
                        mrow.append(_barred(summary, pred, rule, alpha))
                        if not np.isnan(row[-1]):
                            widest = max(widest, _rate(cell, hi, 0.0) - _rate(cell, lo, 0.0))
                    values.append(row)
                    marks.append(mrow)
            panels.append({"title": f"rule {rule}", "values": values, "marks": marks, "groups": groups,
                           "xticks": [f"{a:g}" for a in alphas], "yticks": ylabels})
        pngs.append(figures.rate_heatmaps(
            fig_dir / name, panels=panels, xlabel="alpha", ylabel="prediction: searcher / target",
            colorbar=what,
            title=f"E5: {what} of E2's pairs (5x5, m = 3, p_d 0.8, p_f 0.3, 400 steps)\n"
                  "hatched: the one-fusion test says it cannot detect; "
                  f"the widest Wilson 95 % interval of a cell spans {100 * widest:.0f} points (report.md: each)"))
    return pngs


def _team_figure(summary: dict, *, fig_dir: Path) -> Path:
    """The team sweep's detection rate per rule by team size and false-alarm rate, at the smallest alpha."""
    from common.campaign import figures  # as above

    alphas = summary["alphas"]
    ms = sorted({m for m, _ in summary["team"]})
    pfs = sorted({pf for _, pf in summary["team"]})
    team_alpha = min(alphas)
    panels = []
    for rule in RULES:
        values = [[_rate(summary["team"].get((m, pf), {}).get((rule, team_alpha)), "detection_rate")
                   for pf in pfs] for m in ms]
        marks = [[rule != "non_peak" and (m, pf) in summary["team_analytic"] and
                  not summary["team_analytic"][(m, pf)][team_alpha]["uniform"]["open"] for pf in pfs] for m in ms]
        panels.append({"title": f"rule {rule}, alpha {team_alpha:g}", "values": values, "marks": marks,
                       "xticks": [f"{pf:g}" for pf in pfs], "yticks": [str(m) for m in ms]})
    return figures.rate_heatmaps(
        fig_dir / "E5_team.png", panels=panels, xlabel="p_f", ylabel="searchers m", colorbar="detection rate",
        title="E5: proposed vs learned target by team size and false alarms (5x5, p_d 0.8)\nhatched: the "
              "one-fusion test bars it under the uniform walk (the learned prediction's commonest strategy)")


def _verdict_lines(summary: dict, predictions: list[str], pngs: list[Path]) -> list[str]:
    """Which readings reproduce E2's claims: the verdict, each claim over the readings, and the table of them."""
    alphas = summary["alphas"]
    L = ["### Verdict", ""]
    if summary["reproduces"]:
        by_pred: dict[str, list[str]] = {}
        for pred, rule, alpha in summary["reproduces"]:
            by_pred.setdefault(pred, []).append(f"{rule} {alpha:g}")
        L += ["All four of the paper's E2 claims (every pair detects, the proposed searcher has the lowest censored "
              "median and IQR, the learned target is the hardest) hold under these readings only:", ""]
        L += [f"- prediction **{PREDICTION_TEXT.get(p, p)}**: " + ", ".join(v) for p, v in by_pred.items()]
    else:
        L += ["No reading reproduces all four of the paper's E2 claims."]
    scored = [(pred, reading, found) for pred, by_reading in summary["claims"].items()
              for reading, found in by_reading.items()]
    if scored:
        L += ["", f"Each claim over the {len(scored)} readings (prediction x rule x alpha):", ""]
        for cid, letter in CLAIM_LETTERS.items():
            where = [f"{pred} {rule} {alpha:g}" for pred, (rule, alpha), found in scored
                     if any(c["id"] == cid and c["verdict"] == "holds" for c in found)]
            untold = sum(any(c["id"] == cid and c["verdict"] == "cannot tell" for c in found) for *_, found in scored)
            L.append(f"- {letter} ({cid}) holds in {len(where)}" + (f" ({', '.join(where)})" if 0 < len(where) <= 8 else "")
                     + f"; cannot tell in {untold}.")
    pooled = []
    for rule in RULES:
        cells = [c for by_reading in summary["pairs"].values() for (r, _), by_pair in by_reading.items() if r == rule
                 for c in by_pair.values()]
        detected, wrong = sum(c["detected"] for c in cells), sum(c["false_detections"] for c in cells)
        if detected:
            pooled.append(f"{rule} {wrong / detected:.0%} of {detected}")
    if pooled:
        L += ["", "Detections at a wrong cell, pooled over the pairs, predictions and alphas: " + ", ".join(pooled) + "."]
    default = summary["claims"].get("learned", {}).get(("max_cell", 0.4))
    if default:
        L += ["", "Under the paper's own reading (learned prediction, rule max_cell, alpha 0.4): " + "; ".join(
            f"{c['id']} {c['verdict']}" for c in default) + "."]
    L += ["", "Which E2 claims hold, per reading (D: every pair detects in >= 50% of runs; M: the proposed "
          "searcher's censored median is the lowest per target; V: its IQR is the lowest; H: the learned target is "
          "the hardest per searcher; the criteria and tests are those of the E2 claims above; `-` a claim that "
          "fails, `?` one the runs cannot tell):", ""]
    rows = []
    for pred in predictions:
        for rule in RULES:
            cells = []
            for alpha in alphas:
                found = summary["claims"].get(pred, {}).get((rule, alpha))
                if not found:
                    cells.append("–")
                    continue
                cells.append("".join(CLAIM_LETTERS[c["id"]] if c["verdict"] == "holds" else
                                     ("?" if c["verdict"] == "cannot tell" else "-") for c in found))
            rows.append([pred, rule, *cells])
    L += _table(["prediction", "rule", *[f"alpha {a:g}" for a in alphas]], rows)
    L += ["", *_image(pngs, "E5_detection_rate.png", "E5 detection rate"),
          *_image(pngs, "E5_wrong_cell_rate.png", "E5 wrong-cell rate")]
    return L


def _analytic_lines(summary: dict) -> list[str]:
    """The one-fusion test beside the measured rates, and where they disagree."""
    L = ["### The one-fusion test beside the measured rates", "",
          "After the prediction a cell keeps at most the share w of its own belief (1/9 inside, 1/6 on an edge, "
          "1/4 in a corner for the uniform walk); lambda positive reports multiply its odds by (p_d/p_f)^lambda, and "
          "its entropy is within alpha only from 1 - delta (h(delta) = alpha). So the max_cell rule (and total, "
          "which implies it) needs lambda* = ln((1-delta)(1-w)/(delta w)) / ln(p_d/p_f) sensors on one cell in one "
          "step (`common.model.detection.sensors_to_detect`). The test is *open* when the team (m = 3, all on one "
          "cell) reaches the smallest lambda* of the grid, else *barred*. Under the learned prediction the "
          "strategy changes every step: the column gives the share of all steps whose predicted strategy leaves "
          "the test open. Criterion: a barred reading never detects (the best of the nine pairs has rate 0 under "
          "max_cell and total); an open one may.", ""]
    rows, decided, missed = [], 0, []
    for r in summary["analytic"]:
        if r["prediction"] == "learned":
            need, gap = f"{r['open_share']:.1%} of steps open", "per strategy"
        else:
            need = f"{r['corner']:.2f} / {r['edge']:.2f} / {r['inside']:.2f}"
            gap = f"{r['prior_needed']:.3f} / {r['w_max']:.3f}"
        if r["agrees"] is not None:
            decided += 1
            if not r["agrees"]:
                missed.append(r)
        rows.append([r["prediction"], f"{r['alpha']:g}", need, r["sensors"], "open" if r["open"] else "barred", gap,
                     _rate_ci(r.get("max_cell_cell")), _rate_ci(r.get("total_cell")),
                     "–" if r["agrees"] is None else ("open: cannot fail" if r["open"] else
                                                      ("yes" if r["agrees"] else "**no**"))])
    L += _table(["prediction", "alpha", "lambda* corner / edge / inside", "m", "test",
                 "prior m reports need / most w leaves", "max_cell (best pair) [95 % CI]",
                 "total (best pair) [95 % CI]", "agrees"], rows)
    barred = [r for r in summary["analytic"] if r["agrees"] is not None and not r["open"]]
    passed = sum(bool(r["agrees"]) for r in barred)
    L += ["", f"The check can fail only on a barred reading (an open one may detect or not): {len(barred)} of the "
          f"{decided} readings are barred, and the measured rates agree with the test in {passed} of those "
          f"{len(barred)}. The open readings ({decided - len(barred)}) test nothing."]
    held = [r for r in summary["analytic"] if r["agrees"] and not r["open"]]
    for r in missed:
        gap = r["prior_needed"] - r["w_max"]
        text = (f"Under {r['prediction']} at alpha {r['alpha']:g} the test bars detection, yet the best pair detects "
                f"in {_pct(r['max_cell'])} of its runs: {r['sensors']} positive reports need a prior of "
                f"{r['prior_needed']:.3f}, the prediction leaves at most {r['w_max']:.3f} of a cell's own belief on "
                f"it, and the gap of {gap:.3f} is the inflow from the neighbours that the test neglects")
        if r["prediction"] == "uniform":  # a corner's neighbours: two edge cells (1/6 of theirs each), one inside (1/9)
            text += f" (a corner's three neighbours at about {gap / (2 / 6 + 1 / 9):.2f} each supply it)"
        larger = [h for h in held if h["prediction"] == r["prediction"] and h["prior_needed"] - h["w_max"] > gap]
        if larger:
            text += ("; where the gap is larger (" + ", ".join(
                f"alpha {h['alpha']:g}: {h['prior_needed'] - h['w_max']:.3f}" for h in larger) + "), no run bridges it")
        L += ["", text + "."]
    learned = [r for r in summary["analytic"] if r["prediction"] == "learned"]
    if learned and learned[0].get("strategies"):
        steps = learned[0]["strategies"]
        total = sum(s["steps"] for s in steps.values())
        top = sorted(steps.items(), key=lambda kv: -kv[1]["steps"])[:6]
        L += ["", "The strategies the learned prediction used (share of all steps of its pair runs; lambda* corner / "
              f"edge / inside at alpha {learned[0]['alpha']:g}): " + "; ".join(
                  f"{n} {s['steps'] / total:.1%} ({s['corner']:.2f} / {s['edge']:.2f} / {s['inside']:.2f})"
                  for n, s in top) + "."]
    return L


def _team_lines(summary: dict, selected: dict, pngs: list[Path]) -> list[str]:
    """The team sweep's rates per rule beside the one-fusion test."""
    team_alpha = min(summary["alphas"])
    runs = max(len(v) for n, v in selected.items() if n.startswith("team["))
    L = ["", "### Team size and false alarms", "",
          f"The proposed searcher against the learned target (learned prediction), {runs} runs a cell. "
          "Detection rate per rule at the paper's alpha, and the one-fusion test: lambda* under the uniform walk "
          "(corner / inside) and the share of steps whose learned strategy leaves it open for that team.", ""]
    rows, agree, decided, barred = [], 0, 0, 0
    for (m, pf), by_reading in sorted(summary["team"].items()):
        test = summary["team_analytic"][(m, pf)][team_alpha]
        rates = [_rate(by_reading.get((rule, team_alpha)), "detection_rate", None) for rule in RULES]
        uniform_open = test["uniform"]["open"]
        if rates[0] is not None:
            decided += 1
            if not uniform_open:  # only a barred cell can disagree with the test
                barred += 1
                agree += rates[0] == 0.0 and (rates[1] or 0.0) == 0.0
        rows.append([m, f"{pf:g}", *[_rate_ci(by_reading.get((rule, team_alpha))) for rule in RULES],
                     _pct(_rate(by_reading.get(("max_cell", team_alpha)), "false_detection_rate", None)),
                     f"{test['uniform']['corner']:.2f} / {test['uniform']['inside']:.2f}",
                     "open" if uniform_open else "barred", f"{test['open_share']:.1%}"])
    L += _table(["m", "p_f", *[f"{rule} rate [95 % CI]" for rule in RULES], "max_cell wrong cell",
                 "lambda* uniform corner / inside", "test (uniform)", "steps open (learned)"], rows)
    L += ["", "Criterion: where the test under the uniform walk bars detection, max_cell and total must never "
          f"detect (an open cell may detect or not, so it tests nothing): {barred} of the {decided} cells are "
          f"barred, and the rates agree with the test in {agree} of those {barred}."]
    L += ["", *_image(pngs, "E5_team.png", "E5 team sweep")]
    return L


def _image(pngs: list[Path], name: str, alt: str) -> list[str]:
    return [f"![{alt}](figures/{name})", ""] if any(p.name == name for p in pngs) else []
