"""E6, the belief-model study: its numbers (:func:`e6_summary`, pure), its figure and its part of ``report.md``.

What E6 is and why: docs/experiments.md, "E6: the belief model (beyond the paper)". Every scenario runs under both
belief models on the same seeds, so a scenario's two cells are compared run by run (paired sign test on the time
to detection); rates are compared with Newcombe's interval for a difference (:func:`rate_difference`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from common.campaign.markdown import median_cell, rate_cell
from common.campaign.markdown import table as _table
from common.campaign.statistics import (
    group_stats,
    one_fusion_test,
    paired_order,
    rate_difference,
    sign_runs_needed,
    sign_test_p,
)
from common.model.config import belief_model
from common.model.strategies import uniform_strategy

MODELS = ("bernoulli", "categorical")
GROUPS = ("pairs", "e3", "team")
GROUP_TEXT = {"pairs": "E2's config: the searcher x target pairs", "e3": "E3's accuracy levels",
              "team": "E5's team sweep (proposed / learned)"}


def _base(name: str, config: dict) -> tuple[str, str]:
    """``(group, base)`` of a scenario: ``team m=4 pf=0.2`` for a team cell, else its name before the sweep tag."""
    base = name.split("[", 1)[0]
    if base == "team":
        return "team", f"team m={len(config['searchers'])} pf={config['searchers'][0]['pf']:g}"
    return ("e3" if base.startswith("e3-") else "pairs"), base


def _arrays(cells: Sequence[tuple[dict, dict]], which: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``(times, events)`` of side ``which`` over the runs both cells of each pair have, concatenated."""
    times, events = [], []
    for pair in cells:
        for k in sorted(set(pair[0]["by_run"]) & set(pair[1]["by_run"])):
            t, e = pair[which]["by_run"][k]
            times.append(t)
            events.append(e)
    return np.array(times, dtype=np.float64), np.array(events, dtype=bool)


def _both_detected(rows_b: Sequence[dict], rows_c: Sequence[dict]) -> tuple[int, int, int]:
    """Over the seeds where both models detected: ``(only B wrong, only C wrong, both detected)``."""
    by_c = {r["run"]: r for r in rows_c}
    only_b = only_c = both = 0
    for r in rows_b:
        c = by_c.get(r["run"])
        if c is None or r["detected_at"] is None or c["detected_at"] is None:
            continue
        both += 1
        only_b += (not r["correct"]) and bool(c["correct"])
        only_c += bool(r["correct"]) and not c["correct"]
    return only_b, only_c, both


def _pooled(cells: Sequence[tuple[dict, dict]]) -> dict:
    """Bernoulli (side 0) against categorical (side 1) over ``cells``: runs, detections and wrong cells per model;
    the wrong share of detections and the detection rate compared; the paired sign test (is Bernoulli sooner?)."""
    out = {}
    for side, model in enumerate(MODELS):
        out[model] = {"runs": sum(c[side]["runs"] for c in cells), "detected": sum(c[side]["detected"] for c in cells),
                      "wrong": sum(c[side]["false_detections"] for c in cells)}
    b, c = out["bernoulli"], out["categorical"]
    out["wrong_share"] = rate_difference(b["wrong"], b["detected"], c["wrong"], c["detected"])
    out["wrong_per_run"] = rate_difference(b["wrong"], b["runs"], c["wrong"], c["runs"])
    out["detection"] = rate_difference(b["detected"], b["runs"], c["detected"], c["runs"])
    out["sooner"] = paired_order(_arrays(cells, 0), _arrays(cells, 1)) if cells else None
    only_b, only_c = sum(c[0]["only_b_wrong"] for c in cells), sum(c[0]["only_c_wrong"] for c in cells)
    # McNemar's exact test: the sign test on the seeds where one model named a wrong cell and the other the right one
    p = sign_test_p(only_b, only_b + only_c)
    out["paired_wrong"] = {"only_b": only_b, "only_c": only_c, "both": sum(c[0]["both_detected"] for c in cells),
                           "p": p, "verdict": "cannot tell" if p >= 0.05 else "holds" if only_b < only_c else "fails",
                           "runs_needed": None if p < 0.05 else sign_runs_needed(
                               only_c, only_b, sum(c[0]["both_detected"] for c in cells) - only_b - only_c)}
    return out


def one_fusion_bounds(config: dict) -> dict[str, dict]:
    """:func:`one_fusion_test` for a scenario's team (all its sensors on one cell) under the uniform walk, per model
    (a homogeneous team; the lambda* of each model and whether three or more sensors are barred)."""
    sensor = config["searchers"][0]
    return {model: one_fusion_test(pd=sensor["pd"], pf=sensor["pf"], alpha=config["alpha"],
                                   pi=uniform_strategy(config["target_mobility"]), shape=tuple(config["grid"]),
                                   sensors=len(config["searchers"]), model=model) for model in MODELS}


def e6_summary(scenarios: dict[str, dict], selected: dict[str, list[dict]]) -> dict:
    """E6's numbers. ``scenarios[name]`` holds ``label`` and ``config`` (as ``configs.json``), ``selected[name]``
    the runs. Returns ``cells[base][model]`` (:func:`group_stats`), ``paired[base]`` (the sign test over seeds:
    is Bernoulli sooner?), ``bounds[base]`` (:func:`one_fusion_bounds`), ``group_of`` and ``labels`` per base,
    ``pooled[group]`` and ``pooled["all"]`` (:func:`_pooled`; ``all`` counts a config once: E5's team cell m = 3,
    p_f = 0.3 is E2's proposed / learned pair), and ``verdict`` (:func:`verdict`), in the file's order."""
    cells: dict[str, dict[str, dict]] = {}
    group_of, labels, bounds, same, rows_of = {}, {}, {}, {}, {}
    for name, sc in scenarios.items():
        cfg, rows = sc["config"], selected.get(name, [])
        group, base = _base(name, cfg)
        group_of[base] = group
        same[base] = repr(sorted(cfg.items()))  # a team cell that is a pair's config counts once when pooled
        labels[base] = sc["label"].split(" [", 1)[0] if group != "team" else base.removeprefix("team ")
        if rows:
            cells.setdefault(base, {})[belief_model(cfg)] = group_stats(rows)
            rows_of.setdefault(base, {})[belief_model(cfg)] = rows
        bounds[base] = one_fusion_bounds(cfg)
    for base, c in cells.items():
        if set(MODELS) <= set(c):
            c["bernoulli"]["only_b_wrong"], c["bernoulli"]["only_c_wrong"], c["bernoulli"]["both_detected"] = \
                _both_detected(rows_of[base]["bernoulli"], rows_of[base]["categorical"])
    both = {base: (c["bernoulli"], c["categorical"]) for base, c in cells.items() if set(MODELS) <= set(c)}
    paired = {base: paired_order(_arrays([pair], 0), _arrays([pair], 1)) for base, pair in both.items()}
    pooled = {g: _pooled([p for base, p in both.items() if group_of[base] == g]) for g in GROUPS
              if any(group_of[base] == g for base in both)}
    seen, distinct = set(), []
    for base, pair in both.items():
        if same[base] not in seen:
            seen.add(same[base])
            distinct.append(pair)
    pooled["all"] = _pooled(distinct)
    summary = {"cells": cells, "paired": paired, "bounds": bounds, "group_of": group_of, "labels": labels,
               "pooled": pooled}
    summary["verdict"] = verdict(pooled["all"])
    return summary


def verdict(pooled: dict) -> dict:
    """Remark rmk_dis put to the test on the pooled runs: ``robust`` (Bernoulli names a wrong cell in a smaller
    share of its detections: holds / fails / cannot tell), ``robust_paired`` (the same on the seeds where both
    detected, which the mix of scenarios cannot bias: McNemar's exact test) and ``cost`` (does Bernoulli detect
    in fewer runs? Newcombe on the rates; is it later? the sign test over paired seeds)."""
    ws, det, soon, pw = pooled["wrong_share"], pooled["detection"], pooled["sooner"], pooled["paired_wrong"]
    return {"robust": ws["verdict"], "robust_runs_needed": ws["runs_needed"],
            "robust_paired": pw["verdict"], "robust_paired_runs_needed": pw["runs_needed"],
            "fewer_detections": det["verdict"], "later": None if soon is None else soon["verdict"]}


# ---------------------------------------------------------------------------------------------- report.md


def _diff_text(d: dict) -> str:
    """``-12.3 pp [-20.1, -4.0]``: a difference of rates (Bernoulli - categorical) with its 95 % interval."""
    if d["diff"] != d["diff"]:  # an empty sample
        return "–"
    return f"{100 * d['diff']:+.1f} pp [{100 * d['lo']:+.1f}, {100 * d['hi']:+.1f}]"


def _verdict_word(v: str, needed: int | None, at: str, unit: str) -> str:
    if v != "cannot tell":
        return v
    return f"cannot tell at {at}" + (f" (about {needed} {unit} would tell)" if needed else "")


def section(experiment: dict, selected: dict, *, fig_dir: Path | None) -> tuple[list[str], list[Path]]:
    """E6's report lines and figure from ``configs.json``'s entry for it and its runs."""
    summary = e6_summary(experiment["scenarios"], selected)
    cells, paired, bounds = summary["cells"], summary["paired"], summary["bounds"]
    L = ["## E6: the belief model (beyond the paper)", "", experiment["claim"], "",
         "Every scenario under the paper's per-cell Bernoulli belief (B) and the categorical one (C, "
         "`belief_model = \"categorical\"`) on the same seeds; the paper's reading of detection (`max_cell`, the "
         "scenario's alpha). Rates with Wilson 95 % intervals, wrong cells over the detections; the KM median with "
         "its bootstrap interval; *B sooner* is the sign test over paired seeds (B sooner / C sooner / tied, p). "
         "lambda* is the one-fusion bound under the uniform walk (the fewest sensors on one cell that could lift it "
         "to 1 - delta in one step; barred when the team has fewer).", ""]
    rows = []
    for base in cells:
        for model in MODELS:
            s = cells[base].get(model)
            if s is None:
                continue
            bound = bounds[base][model]
            p = paired.get(base)
            sooner = "" if p is None or model != "categorical" else \
                f"{p['a_sooner']} / {p['b_sooner']} / {p['ties']}, p = {p['p']:.2g}"
            rows.append([summary["labels"][base] if model == "bernoulli" else "", model[0].upper(), s["runs"],
                         rate_cell(s["detected"], s["runs"], s["rate_lo"], s["rate_hi"]),
                         rate_cell(s["false_detections"], s["detected"], s["wrong_lo"], s["wrong_hi"]),
                         median_cell(s), f"{bound['min']:.2f}{'' if bound['open'] else ' barred'}", sooner])
    L += _table(["scenario", "belief", "runs", "detected [95 % CI]", "wrong cell (of detected) [95 % CI]",
                 "KM median step [95 % CI]", "lambda*", "B sooner / C sooner / tied"], rows)
    L += ["", "### Pooled, and the verdict on Remark rmk_dis", ""]
    prow = []
    for g in (*GROUPS, "all"):
        if g not in summary["pooled"]:
            continue
        pg = summary["pooled"][g]
        b, c = pg["bernoulli"], pg["categorical"]
        so = pg["sooner"]
        prow.append([GROUP_TEXT.get(g, "all scenarios (a config once)"), f"{b['runs']} / {c['runs']}",
                     f"{b['detected']} / {c['detected']}", _diff_text(pg["detection"]), f"{b['wrong']} / {c['wrong']}",
                     _diff_text(pg["wrong_share"]), _diff_text(pg["wrong_per_run"]),
                     "–" if so is None else f"{so['a_sooner']} / {so['b_sooner']} / {so['ties']}, p = {so['p']:.2g}"])
    L += _table(["scenarios", "runs B / C", "detected B / C", "detection rate B - C", "wrong cells B / C",
                 "wrong share of detections B - C", "wrong cells per run B - C", "B sooner / C sooner / tied"], prow)
    L += [""] + verdict_lines(summary)
    pngs = []
    if fig_dir is not None:
        pngs = _km_figures(summary, selected, experiment, fig_dir=fig_dir)
        L += [""] + [f"![{p.stem}](figures/{p.name})" for p in pngs]
    return L + [""], pngs


def verdict_lines(summary: dict) -> list[str]:
    """The verdict in words, from the pooled numbers."""
    pa = summary["pooled"]["all"]
    v = summary["verdict"]
    b, c = pa["bernoulli"], pa["categorical"]
    runs = f"{b['detected']} and {c['detected']} detections"
    robust = _verdict_word(v["robust"], v["robust_runs_needed"], runs, "detections a model")
    fewer = _verdict_word(v["fewer_detections"], pa["detection"]["runs_needed"], f"{b['runs']} runs a model",
                          "runs a model")
    so = pa["sooner"]
    later = "–" if so is None else ("holds" if so["verdict"] == "fails" else "fails" if so["verdict"] == "holds"
                                    else _verdict_word("cannot tell", so["runs_needed"], f"{b['runs']} paired runs",
                                                       "paired runs"))
    pw = pa["paired_wrong"]
    paired = _verdict_word(v["robust_paired"], v["robust_paired_runs_needed"], f"{pw['both']} such seeds",
                           "such seeds")
    return [
        f"- **Bernoulli names a wrong cell less often** (wrong share of detections, B - C = "
        f"{_diff_text(pa['wrong_share'])}): **{robust}**. That pools unlike scenarios (each model's detections "
        f"come from its own mix of them); on the {pw['both']} seeds where both detected, B alone named a wrong "
        f"cell in {pw['only_b']}, C alone in {pw['only_c']} (McNemar's exact test, p = {pw['p']:.2g}): **{paired}**.",
        f"- **... at a cost: it detects in fewer runs** (B - C = {_diff_text(pa['detection'])}): **{fewer}**; "
        f"**and later** (sign test over paired seeds, C sooner in {0 if so is None else so['b_sooner']}, B sooner in "
        f"{0 if so is None else so['a_sooner']}): **{later}**.",
        f"- Per run, Bernoulli names a wrong cell B - C = {_diff_text(pa['wrong_per_run'])} (it detects less).",
    ]


def _km_figures(summary: dict, selected: dict, experiment: dict, *, fig_dir: Path) -> list[Path]:
    """Kaplan-Meier curves per model: E3's levels, and the pairs against the learned target."""
    from common.campaign import figures
    from common.campaign.statistics import detection_times

    pngs = []
    for group, title, pick in (("e3", "E6: E3's levels", lambda b: True),
                               ("pairs", "E6: the pairs against the learned target that detect",
                                lambda b: b.endswith("-learned"))):
        series, limit = [], 0
        for name, sc in experiment["scenarios"].items():
            g, base = _base(name, sc["config"])
            rows = selected.get(name) or []
            if g != group or not pick(base) or not rows:
                continue
            times, events = detection_times([r["detected_at"] for r in rows], [int(r["max_steps"]) for r in rows])
            limit = max(limit, int(sc["config"]["max_steps"]))
            if group == "pairs" and not events.any():
                continue  # a flat line at 100 %: the legend names only the cells that detect
            series.append({"label": f"{summary['labels'][base]} ({belief_model(sc['config'])[0].upper()})",
                           "times": times, "events": events})
        if series:
            pngs.append(figures.kaplan_meier(fig_dir / f"E6_km_{group}.png", series=series, limit=limit,
                                             title=f"{title}:\ntime to detection (Kaplan-Meier, censored at {limit})"))
    return pngs
