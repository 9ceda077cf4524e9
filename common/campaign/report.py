"""The campaign's figures and ``report.md`` from a campaign folder (an edge module: reads and writes files).

The numbers come from :mod:`common.campaign.statistics` and :mod:`common.campaign.claims`; every claim of the paper's
section Numerical Simulations is stated beside ours with the criterion used.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from common import __version__
from common.campaign import belief_study, sensitivity
from common.campaign.claims import e1_population, evaluate_claims
from common.campaign.markdown import fmt as _fmt
from common.campaign.markdown import median_cell, rate_cell, step_cell
from common.campaign.markdown import table as _table
from common.campaign.statistics import detection_times, entropy_shape, group_stats, reading_rows, theorem_check
from common.contract.trace import read_trace
from common.model.config import belief_model

SHORT = {"lookahead": "proposed", "greedy": "greedy", "max_coverage": "max-coverage",
         "learned": "learned", "random": "random", "max_distance": "max-distance"}

# Likeliest reasons when a claim does not hold here (shown only beside a claim that does not agree).
REASONS = {
    "E1.falls": "Our t = 0 already fuses a full round of reports, and the belief outside the coverage only "
                "falls as fast as negative evidence accumulates.",
    "E1.rebounds": "Our total posterior entropy falls almost monotonically: the independent per-cell beliefs away "
                   "from the searchers decay with every negative report and the prediction keeps the belief sum, "
                   "so once the sum is low, spreading a lost peak adds little entropy (a 0.9 cell spread over 9 "
                   "cells adds about 3.7 bits against a starting 94). The paper does not say what restores the "
                   "belief mass in its rebounds; its prediction or its plotted quantity may differ from this "
                   "project's reading (sum over cells of the binary entropy of the posterior).",
    "E1.argmax": "The argmax settles on the target only once it has been covered a few times in a row; when and "
                 "at what entropy depends on where the target starts (the seed).",
    "E1.detects": "The paper shows one run; the seeds here are a fixed function of the run index, not chosen to "
                  "match it, and the spread of the detection step over seeds is wide.",
    "E1.detects.total": "Under the paper's definition of detection (detection_rule = max_cell, each cell's entropy "
                        "within alpha) E1 detects near step 82; the paper's E1 text reads detection as the total "
                        "entropy below alpha, which the runs never reach at that step (see E1.total): the claim "
                        "holds under one of the paper's two readings only.",
    "E1.total": "The paper's E1 text says the total entropy drops below alpha at detection; its definition of "
                "detection (and ours, detection_rule = max_cell) bounds each cell's entropy instead, so the sum "
                "over 100 cells is far above alpha when the rule first holds. detection_rule = total is the "
                "text's reading; it detects much later, if at all (`mts campaign E5` scores the readings).",
    "E2.detects": "With p_f = 0.3 one step's evidence is weak: a cell covered by all three searchers with three "
                  "positive reports gains a likelihood ratio of (0.8/0.3)^3 = 19, so it passes 1 - delta = 0.92 "
                  "(h(delta) = alpha = 0.4) only from a prior of at least 0.38; but the server predicts with the "
                  "learned strategy, which maximises the spread of the belief (Lemma KL): the strategies it picks "
                  "(uniform walk, lazy walks with stay 0 or 0.25, as the traces' pi_name shows) keep 1/9, 0 or 1/4 "
                  "of a cell's posterior on that cell. "
                  "Evidence cannot build up faster than the prediction spreads it, and every other cell must also "
                  "be below delta. That is E5's one-fusion test (docs/experiments.md, E5): three sensors on one cell "
                  "need a prior the prediction never leaves there, so the max_cell rule is barred in every step "
                  "whose strategy is one of these. Theorem homogeneous does not explain it: it is a sufficient "
                  "condition only, and it certifies none of E1-E4 (E1 detects in every run while the theorem's "
                  "inequality fails there too). The paper does not say how its runs reached detection here; its "
                  "prediction step or detection test may differ from this project's reading. `mts campaign E5` "
                  "scores these pairs for 18 readings and three predictions beside the one-fusion test.",
    "E2.median": "Our baselines follow docs/modelling.md literally (plain heuristics, no inertia or "
                 "exploration); on a 5x5 grid three 3x3 sensing squares cover most of the grid from almost any "
                 "position, so the choice of policy matters less than the noise (p_f = 0.3), and the paper's "
                 "baselines may differ in details it does not give.",
    "E2.variance": "As for the median: on a 5x5 grid the coverage is almost total for every policy, so the spread "
                   "of detection steps is set by the sensing noise more than by the searcher policy.",
    "E2.learned_hardest": "Our learned target picks one of 21 fixed mixed strategies from the public belief only "
                          "(Phase 1 trained against the weak searcher on the mean belief); it ignores where the "
                          "searchers are, while max-distance reacts to their positions every step. The paper does "
                          "not give its strategy family or training details, so its learned target may be "
                          "stronger.",
    "E3.sooner": "Detection needs max_a h(b~_a) <= alpha on every cell of the grid, which depends on how fast "
                 "negative evidence drives the unsearched cells down as much as on the target's cell.",
    "E3.variance": "An IQR is a noisy statistic: at this many runs its paired bootstrap interval is wide (see the "
                   "runs that would tell).",
    "E3.low_fails": "The rule needs every cell's entropy below alpha and one cell above 0.5; how often that happens "
                    "depends on our Phase 1 target and on the belief cap at 1 and boundary renormalisation of the "
                    "prediction (docs/modelling.md), which the paper does not specify.",
    "E4.m2_fails": "With fewer searchers the coverage probability rho drops (see the Theorem table); how far it "
                   "must drop before detection fails within 300 steps depends on the target's strategy family and "
                   "training, which the paper does not specify.",
    "E4.sooner": "See the detection rates: a team that rarely detects has a censored median beyond the limit, "
                 "which ties rather than orders.",
    "E4.variance": "An IQR is a noisy statistic: at this many runs its paired bootstrap interval is wide (see the "
                   "runs that would tell).",
}


def _flatten(config: dict) -> dict:
    out = {}
    for key, value in config.items():
        if key == "searchers":
            pds, pfs = {s["pd"] for s in value}, {s["pf"] for s in value}
            out["searchers.count"] = len(value)
            if len(pds) == 1 and len(pfs) == 1:
                out["searchers.pd"], out["searchers.pf"] = pds.pop(), pfs.pop()
            else:
                out["searchers.each"] = json.dumps(value)
        elif isinstance(value, dict):
            for sub, v in value.items():
                out[f"{key}.{sub}"] = v
        elif key == "initial_belief" and isinstance(value, list):
            out[key] = "2-D list (see configs.json)"
        else:
            out[key] = value
    return out


def _select(rows: dict, experiment: str, scenario: str, runs: int) -> list[dict]:
    return [r for (e, s, k), r in sorted(rows.items()) if e == experiment and s == scenario and k < runs]


def write_outputs(store, *, wall_s: float) -> tuple[Path, list[Path]]:
    """Figures under ``figures/`` and ``report.md`` for every experiment recorded in ``configs.json``."""
    configs = store.load_configs()
    rows = store.rows()
    curves = store.curves()
    fig_dir = store.out / "figures"
    stats: dict[str, dict[str, dict]] = {}
    selected: dict[str, dict[str, list[dict]]] = {}
    for exp_id, exp in configs["experiments"].items():
        stats[exp_id], selected[exp_id] = {}, {}
        for name in exp["scenarios"]:
            chosen = _select(rows, exp_id, name, exp["scenarios"][name].get("runs", exp["runs"]))
            selected[exp_id][name] = chosen
            if chosen:
                stats[exp_id][name] = group_stats(chosen)
    e1, pngs, notes = None, [], []
    if "E1" in configs["experiments"] and selected["E1"].get("single"):
        e1, pngs, notes = _e1_figures(store, configs["experiments"]["E1"], selected["E1"]["single"], curves,
                                      fig_dir=fig_dir)
    pngs += _box_and_band_figures(configs, stats, selected, curves, fig_dir=fig_dir)
    if e1:  # E1's claims, over all its runs (seeds)
        alpha = configs["experiments"]["E1"]["scenarios"]["single"]["config"]["alpha"]
        e1["population"] = e1_population(_e1_runs(selected["E1"]["single"], curves), alpha=alpha)
    claims = evaluate_claims(stats, e1=e1, reasons=REASONS)
    sections: list[str] = []  # E5's and E6's
    if "E5" in configs["experiments"] and any(selected["E5"].values()):
        sections, e5_pngs = sensitivity.section(configs["experiments"]["E5"], selected["E5"], curves, fig_dir=fig_dir,
                                                reasons=REASONS)
        pngs += e5_pngs
    if "E6" in configs["experiments"] and any(selected["E6"].values()):
        e6_lines, e6_pngs = belief_study.section(configs["experiments"]["E6"], selected["E6"], fig_dir=fig_dir)
        sections += ["", *e6_lines] if sections else e6_lines
        pngs += e6_pngs
    text = render(configs=configs, stats=stats, selected=selected, e1=e1, claims=claims, pngs=pngs,
                  out=store.out, wall_s=wall_s, notes=notes, curves=curves, sections=sections)
    path = store.out / "report.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path, pngs


def _e1_figures(store, exp: dict, chosen: list[dict], curves: dict, *,
                fig_dir: Path) -> tuple[dict | None, list[Path], list[str]]:
    """E1's run 0: its entropy shape (``e1``, None without its curve), its entropy and heatmap figures, and the
    notes on what is missing."""
    from common.campaign import figures

    e1, pngs, notes = None, [], []
    cfg = exp["scenarios"]["single"]["config"]
    trace = store.trace_dir("E1", "single", 0) / "trace.jsonl"
    curve = curves.get(("E1", "single", 0))
    row = chosen[0]
    if curve:
        hits = [c == "1" for c in curve["hit"]]
        e1 = {**entropy_shape(curve["entropy"], hits), "detected_at": row["detected_at"],
              "correct": row["correct"], "steps": row["steps"], "seed": row["seed"]}
        pngs.append(figures.e1_entropy(
            fig_dir / "E1_entropy.png", entropy=curve["entropy"], max_cell_entropy=curve["max_cell_entropy"],
            hits=hits, alpha=cfg["alpha"], detected_at=row["detected_at"], title=f"E1 (seed {row['seed']})"))
    if trace.exists():
        _, steps, _ = read_trace(trace)
        last = len(steps) - 1
        shown = sorted({t for t in exp["heatmap_steps"] if t < last} | {last})
        if len(shown) < len(exp["heatmap_steps"]) + 1:  # a short run: evenly spaced steps instead
            n = min(len(exp["heatmap_steps"]) + 1, last + 1)
            shown = sorted({round(last * k / max(1, n - 1)) for k in range(n)})
        pngs.append(figures.e1_heatmaps(fig_dir / "E1_heatmaps.png", steps=steps, chosen=shown,
                                        sensing_radius=cfg["sensing_radius"], title="E1"))
        if e1:
            e1["heatmap_steps"] = shown
    else:
        notes.append(f"E1's trace {trace} is missing: no heatmap figure.")
    return e1, pngs, notes


def _e1_runs(chosen: list[dict], curves: dict) -> list[dict]:
    """E1's runs that have a curve line, as :func:`common.campaign.claims.e1_population` takes them."""
    runs = []
    for r in chosen:
        c = curves.get(("E1", "single", r["run"]))
        if c:
            runs.append({"shape": entropy_shape(c["entropy"], [x == "1" for x in c["hit"]]),
                         "detected_at": r["detected_at"], "correct": r["correct"], "entropy": c["entropy"]})
    return runs


def _groups(configs: dict, stats: dict, selected: dict, exp_id: str, order, label) -> list[dict]:
    """The box plot groups of ``exp_id``: per ``(position, scenario)`` of ``order`` that has runs, its label
    (``label(name, scenario label)``), runs and detection steps."""
    exp = configs["experiments"][exp_id]
    out = []
    for pos, name in order:
        if name in stats[exp_id]:
            chosen = selected[exp_id][name]
            out.append({"label": label(name, exp["scenarios"][name]["label"]), "runs": len(chosen), "position": pos,
                        "steps": [r["detected_at"] for r in chosen if r["detected_at"] is not None]})
    return out


def _box_and_band_figures(configs: dict, stats: dict, selected: dict, curves: dict, *, fig_dir: Path) -> list[Path]:
    """E2's box plots (grouped by target policy), and E3's and E4's box plots and entropy bands."""
    from common.campaign import figures

    pngs = []
    if "E2" in stats and stats["E2"]:
        limit = configs["experiments"]["E2"]["scenarios"]["lookahead-learned"]["config"]["max_steps"] \
            if "lookahead-learned" in configs["experiments"]["E2"]["scenarios"] else 400
        order, colors = [], []
        searchers, targets = ("lookahead", "greedy", "max_coverage"), ("learned", "random", "max_distance")
        for j, t in enumerate(targets):
            for i, s in enumerate(searchers):
                if f"{s}-{t}" in stats["E2"]:
                    order.append((j * 4 + i + 1, f"{s}-{t}"))
                    colors.append(figures.COLORS[i])
        groups = _groups(configs, stats, selected, "E2", order, lambda n, lab: SHORT[n.split("-")[0]])
        if any(g["steps"] for g in groups):  # else _per_experiment says that every run was censored
            pngs.append(figures.boxplot(
                fig_dir / "E2_boxplot.png", groups=groups, colors=colors, limit=limit,
                title="E2: detection steps, 5x5, p_d = 0.8, p_f = 0.3, m = 3",
                xlabel="searcher policy, grouped by target policy",
                legend=[(SHORT[s], figures.COLORS[i]) for i, s in enumerate(searchers)],
                group_labels=[(j * 4 + 2, f"target: {SHORT[t]}") for j, t in enumerate(targets)]))
    for exp_id, exp in configs["experiments"].items():  # every scenario's time to detection, censored runs too
        names = [n for n in exp["scenarios"] if stats.get(exp_id, {}).get(n)]
        if exp_id in ("E5", "E6") or not names:  # their own sections draw theirs
            continue
        series = []
        for n in names:
            times, events = detection_times([r["detected_at"] for r in selected[exp_id][n]],
                                            [int(r["max_steps"]) for r in selected[exp_id][n]])
            label = SHORT.get(n.split("-")[0], n) + " vs " + SHORT.get(n.split("-")[1], "") if exp_id == "E2" \
                else exp["scenarios"][n]["label"]
            series.append({"label": label, "times": times, "events": events})
        limit = max(stats[exp_id][n]["max_steps"] for n in names)
        pngs.append(figures.kaplan_meier(fig_dir / f"{exp_id}_km.png", series=series, limit=limit,
                                         title=f"{exp_id}: time to detection (Kaplan-Meier, censored at {limit})"))
    for exp_id, xlabel, what in (("E3", "sensing accuracy (p_d, p_f)", "sensing accuracy, m = 3"),
                                 ("E4", "team size", "team size, p_d = 0.8, p_f = 0.1")):
        if exp_id not in stats or not stats[exp_id]:
            continue
        exp = configs["experiments"][exp_id]
        names = [n for n in exp["scenarios"] if n in stats[exp_id]]
        limit = max(exp["scenarios"][n]["config"]["max_steps"] for n in names)
        groups = _groups(configs, stats, selected, exp_id, list(enumerate(names, 1)), lambda n, lab: lab)
        if any(g["steps"] for g in groups):  # else _per_experiment says that every run was censored
            pngs.append(figures.boxplot(fig_dir / f"{exp_id}_boxplot.png", groups=groups, limit=limit,
                                        colors=[figures.COLORS[k] for k in range(len(groups))],
                                        title=f"{exp_id}: detection steps by {what}", xlabel=xlabel))
        series = [{"label": exp["scenarios"][n]["label"],
                   "curves": [curves[(exp_id, n, r["run"])]["entropy"] for r in selected[exp_id][n]
                              if (exp_id, n, r["run"]) in curves]} for n in names]
        pngs.append(figures.entropy_bands(fig_dir / f"{exp_id}_entropy.png", series=series, limit=limit,
                                          title=f"{exp_id}: total posterior entropy by {what}"))
    return pngs


def _seconds(value: float) -> str:
    """A duration readable at any size: ``0.31 s``, ``12 s``, ``1234 s``."""
    return f"{value:.2g} s" if value < 10 else f"{value:.0f} s"


def _readings_section(configs: dict, selected: dict, curves: dict) -> list[str]:
    """Per experiment scored for several readings: each scenario under each (detection_rule, alpha)."""
    L = []
    for exp_id, exp in configs["experiments"].items():
        readings = [tuple(r) for r in exp.get("readings", [])]
        if not readings or exp_id == "E5":  # E5's own section has them, as heatmaps
            continue
        L += ["", f"### {exp_id}: the same runs under each reading of the detection test", "",
              "Each run went on after its own detection until every reading below had detected (or its step "
              "limit), and is scored for the first step that meets each: what a run configured with that "
              "`detection_rule` and `alpha` reports, from one set of runs.", ""]
        rows = []
        for name, sc in exp["scenarios"].items():
            for rule, alpha in readings:
                s = group_stats(reading_rows(selected[exp_id].get(name, []), curves, experiment=exp_id,
                                             reading=(rule, alpha)))
                if not s["runs"]:
                    continue
                rows.append([sc["label"], rule, f"{alpha:g}", s["runs"],
                             rate_cell(s["detected"], s["runs"], s["rate_lo"], s["rate_hi"]), median_cell(s),
                             rate_cell(s["false_detections"], s["detected"], s["wrong_lo"], s["wrong_hi"])])
        L += _table(["scenario", "rule", "alpha", "runs", "detected [95 % CI]", "KM median step [95 % CI]",
                     "wrong cell (of detected) [95 % CI]"], rows)
    return L


def render(*, configs, stats, selected, e1, claims, pngs, out: Path, wall_s: float, notes: list[str],
           curves: dict, sections: list[str] = ()) -> str:
    L = _header(configs=configs, selected=selected, out=out, wall_s=wall_s)
    L += _parameters(configs)
    L += _per_experiment(configs, stats, e1, pngs, out)
    L += list(sections)
    L += _detection_table(configs, stats)
    L += _readings_section(configs, selected, curves)
    L += _theorem_table(configs, stats, selected)
    runs = {e: min(c["runs"] for c in cells.values()) for e, cells in stats.items() if cells}
    L += _claims_lines(claims, notes, runs)
    L.append("")
    return "\n".join(L)


def _header(*, configs, selected, out: Path, wall_s: float) -> list[str]:
    """The report's title, what it covers and how its numbers are made."""
    total = sum(len(v) for exp in selected.values() for v in exp.values())
    # a run two scenarios share (the same config and seed) was simulated once: its time counts once
    simulated = {(r["experiment"], r["seed"], r["wall_s"], r["cpu_s"]): r
                 for exp in selected.values() for v in exp.values() for r in v}.values()
    run_s = sum(r["wall_s"] for r in simulated)
    cpu_s = sum(r["cpu_s"] for r in simulated)
    L = [
        "# Campaign report: the paper's numerical simulations",
        "",
        f"Written by `mts campaign` (mts {__version__}) on {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())} "
        f"in `{out}`. {total} runs ({len(simulated)} simulated); {_seconds(run_s)} of simulation in total "
        "(sum of per-run step time), "
        f"{_seconds(cpu_s)} of CPU time (sum of per-run thread CPU time: what the runs cost on idle cores, "
        f"e.g. {_seconds(cpu_s / 2)} on 2); this invocation took {_seconds(wall_s)} of wall time (runs already in "
        "the folder were not redone; Phase 1 training included).",
        "",
        "## How the numbers are made",
        "",
        "- Each run is one in-process simulation (`mts sim`'s model code). A run ends at the first step where the "
        "alpha rule holds on the posterior (max_a h(b~_a) <= alpha and exactly one cell above 0.5), or is "
        "*censored* at `max_steps` (t = 0 .. max_steps-1).",
        "- Per table cell: detection rate = detected / runs and false-detection rate = detections at a cell that "
        "is not the target's / detected runs, each with its Wilson 95 % interval. The time to detection is "
        "read from the Kaplan-Meier curve (a censored run counts as not detected before the limit, never dropped): "
        "its median and quartiles (`> limit` when the curve stays above one half, or a quarter, at the limit), "
        "with a bootstrap 95 % interval of the median (2000 resamples of the runs, seeded: the same on every "
        "rewrite). Orderings between scenarios are tested over paired seeds (exact sign test: a pair orders "
        "when one run detected before the other's limit; two censored runs tie), so a policy that rarely "
        "detects cannot look fast on its few detections.",
        "- Box plots show detected runs only (biased toward the runs that happened to detect); each box is "
        "labelled with detected/runs and the number censored, and the Kaplan-Meier figure beside them shows "
        "every run. "
        "Entropy curves: a run stops at its detection step (as in the paper's plots); the median and quartile "
        "band at step t are over the runs still searching at t (drawn while at least 3 remain), and the lower "
        "panel shows how many runs are still searching (so survivors' bias is visible).",
        f"- Seeds: {configs.get('seed_rule', '')}; campaign seed {configs.get('campaign_seed', 0)}. The same seed "
        "for run k of every scenario of an experiment (common random numbers: paired comparisons). Every run's "
        "seed is in `results.csv`.",
        "- Theorem homogeneous: rho = the pooled empirical probability that the true target cell is covered "
        "(`common.model.detection.empirical_rho` over every step of every run of the cell, step-weighted); "
        "C = the mean number of covered cells per step rounded to an integer; lambda = the mean coverage count "
        "of covered cells rounded to an integer (at least 1). The theorem assumes |C(t)| = C and a coverage count "
        "of exactly lambda on every covered cell at every step, and rho a uniform lower bound; our runs meet "
        "neither exactly, and an average rho is optimistic.",
    ]
    mc = sum(r["monte_carlo"] for exp in selected.values() for v in exp.values() for r in v)
    L += [f"- The lookahead's expectation over outcomes was exact in {total - mc} runs and Monte Carlo "
          f"(`lookahead.mc_samples` draws) in {mc} (column `monte_carlo`; exact while the joint outcomes number at "
          "most `lookahead.max_outcomes`). The target's strategy family is the fixed 21 of `common/model/strategies.py` "
          "(uniform walk; lazy walks staying with probability 0, .25, .5, .75; drifts toward the 8 directions at "
          "strengths .4 and .8); the Phase 1 table of each scenario is named by its config hash below.", ""]
    return L


def _detection_table(configs, stats) -> list[str]:
    """Per table cell: runs, detection rate, the Kaplan-Meier median and quartiles, false detections."""
    L = ["## Detection statistics", "",
          "Per cell of each table (experiment / scenario). Rates with their Wilson 95 % intervals; the median time "
          "to detection from Kaplan-Meier (censored runs counted, not dropped) with its bootstrap 95 % interval "
          "over runs; `> limit` where the curve stays above one half (or a quarter) at the step limit.", ""]
    rows = []
    for exp_id, exp in configs["experiments"].items():
        for name, sc in exp["scenarios"].items():
            s = stats[exp_id].get(name)
            if not s:
                rows.append([exp_id, sc["label"], 0, "–", "–", "–", "–", "–"])
                continue
            limit = s["max_steps"]
            rows.append([
                exp_id, sc["label"], s["runs"], rate_cell(s["detected"], s["runs"], s["rate_lo"], s["rate_hi"]),
                median_cell(s), f"{step_cell(s['km_q1'], limit)} – {step_cell(s['km_q3'], limit)}",
                rate_cell(s["false_detections"], s["detected"], s["wrong_lo"], s["wrong_hi"]),
                _fmt(s["mean_cpu_s"]),
            ])
    L += _table(["exp", "scenario", "runs", "detected [95 % CI]", "KM median step [95 % CI]", "KM Q1 – Q3",
                 "wrong cell (of detected) [95 % CI]", "mean CPU s / run"], rows)
    return L


def _theorem_table(configs, stats, selected) -> list[str]:
    """Theorem homogeneous per homogeneous team's table cell, with the empirical rho."""
    L = ["", "## Theorem homogeneous", "",
          "`eq_supermartingale`: lower = (1-d) p_f^l / (d p_d^l + (1-d) p_f^l) <= rho/C <= upper = "
          "rho d (1-p_f)^l / (d (1-p_d)^l + (1-d) (1-p_f)^l), with h(d) = alpha; and alpha >= h(rho/C). "
          "Sufficient, not necessary: a configuration that fails it may still detect (E1 does, in every run), so "
          "it explains no failure to detect. The last column but one is this project's exact check of the "
          "inequality; the paper's Corollary no false alarm (p_f = 0) is not used (its proof is wrong, "
          "docs/modelling.md).", ""]
    trows = []
    for exp_id, exp in configs["experiments"].items():
        for name, sc in exp["scenarios"].items():
            chosen = selected[exp_id].get(name) or []
            cfg = sc["config"]
            pds, pfs = {s["pd"] for s in cfg["searchers"]}, {s["pf"] for s in cfg["searchers"]}
            if not chosen or len(pds) != 1 or len(pfs) != 1 or belief_model(cfg) != "bernoulli":
                continue  # the theorem is about the per-cell Bernoulli belief of a homogeneous team
            th = theorem_check(chosen, pd=pds.pop(), pf=pfs.pop(), alpha=cfg["alpha"])
            s = stats[exp_id][name]
            trows.append([exp_id, sc["label"], f"{th['rho']:.3f}", f"{th['mean_cells']:.1f}", f"{th['mean_lambda']:.2f}",
                          f"{th['cells']}, {th['lam']}", f"{th['delta']:.4f}", f"{th['lower']:.4g}",
                          f"{th['ratio']:.4g}", f"{th['upper']:.4g}", th["holds"], th["alpha_ok"],
                          th["detectable"], rate_cell(s["detected"], s["runs"], s["rate_lo"], s["rate_hi"])])
    L += _table(["exp", "scenario", "rho", "mean C", "mean lambda", "C, lambda used", "delta", "lower", "rho/C",
                 "upper", "holds", "alpha >= h(rho/C)", "theorem certifies", "detected here"], trows)
    return L


def verdict_text(claim: dict, runs: int | None) -> str:
    """A claim's verdict as the report reads it: ``cannot tell at 30 runs (about 120 would tell)``."""
    v = claim["verdict"]
    if v != "cannot tell":
        return v
    at = f" at {runs} runs" if runs else ""
    needed = claim.get("runs_needed")
    if needed is None:
        return f"cannot tell{at} (no run count tells at the observed effect)"
    return f"cannot tell{at} (about {needed} would tell)"


def _claims_lines(claims: list[dict], notes: list[str], runs: dict[str, int] | None = None) -> list[str]:
    """The claims table, the reasons where we differ, what was not run and the notes (``runs[experiment]``: the
    runs per scenario its claims were tested on)."""
    runs = runs or {}
    L = ["", "## The paper's claims beside ours", "",
          "Each claim of the paper's section Numerical Simulations, the criterion we apply to it, our numbers, "
          "and the verdict. E1's claims are shares of its runs (agrees, partly, disagrees). The E2-E4 claims are "
          "tested: rates by their Wilson 95 % intervals, orderings of time to detection by exact sign tests over "
          "paired seeds, orderings of spread by a paired bootstrap. Each says *holds*, *fails* or *cannot tell* "
          "at this many runs, with about how many runs would tell at the observed effect (80 % power). "
          "Nothing was tuned toward the paper.", ""]
    L += _table(["claim", "paper", "criterion", "ours", "verdict"],
                [[c["id"], c["paper"], c["criterion"] or "–", c["ours"],
                  f"**{verdict_text(c, runs.get(c['experiment']))}**"] for c in claims])
    differing = [c for c in claims if c["reason"]]
    L += ["", "## Where we differ from the paper, and the likeliest reasons", ""]
    if differing:
        L += [f"- **{c['id']}** ({c['verdict']}): {c['reason']}" for c in differing]
    else:
        L.append("Every claim that was run agrees with our numbers (or holds).")
    not_run = [c["id"] for c in claims if c["verdict"] == "not run"]
    if not_run:
        L += ["", f"Not run in this folder: {', '.join(not_run)}."]
    if notes:
        L += ["", *[f"- {n}" for n in notes]]
    return L


def _parameters(configs) -> list[str]:
    L = ["## Parameters", "",
         "Every resolved config value (common/model/config.py keys; `network.*` is unused by in-process runs). "
         "The same for all scenarios of an experiment unless listed per scenario.", ""]
    for exp_id, exp in configs["experiments"].items():
        flat = {name: _flatten(sc["config"]) for name, sc in exp["scenarios"].items()}
        keys = list(next(iter(flat.values())))
        shared = [k for k in keys if len({json.dumps(f.get(k)) for f in flat.values()}) == 1]
        varying = [k for k in keys if k not in shared]
        counts = sorted({sc.get("runs", exp["runs"]) for sc in exp["scenarios"].values()})
        per = str(counts[0]) if len(counts) == 1 else f"{counts[0]} to {counts[-1]}"
        L += [f"### {exp_id}: {exp['title']} ({per} run(s) per scenario)", ""]
        first = next(iter(flat.values()))
        L += ["Shared: " + ", ".join(f"`{k}` = {json.dumps(first[k])}" for k in shared) + ".", ""]
        header = ["scenario", *varying, "Phase 1 table"]
        L += _table(header, [[exp["scenarios"][n]["label"], *[json.dumps(f[k]) for k in varying],
                              f"`{exp['scenarios'][n]['training_hash']}`"] for n, f in flat.items()])
        L.append("")
    return L


def _per_experiment(configs, stats, e1, pngs, out: Path) -> list[str]:
    L = []
    names = {p.name for p in pngs}

    def image(name, alt):
        return [f"![{alt}](figures/{name})", ""] if name in names else []

    if "E1" in configs["experiments"]:
        L += ["## E1: a single run", "", configs["experiments"]["E1"]["claim"], ""]
        if e1:
            det = e1["detected_at"]
            L += [f"Seed {e1['seed']}: " + (f"detected at step {det} ({'correct' if e1['correct'] else 'WRONG'} cell)"
                                             if det is not None else f"not detected within {e1['steps']} steps") +
                  f". Entropy at t = 0: {e1['h0']:.1f} bits; lowest in the first 40 steps {e1['early_min']:.1f} bits "
                  f"(step {e1['t_min']}); rebound after it {e1['rebound']:.1f} bits; argmax on the target at "
                  f"{e1['hit_steps']} of {e1['steps']} steps. Heatmaps at steps "
                  f"{', '.join(str(t) for t in e1.get('heatmap_steps', []))} (the paper's 10, 30, 40 and the "
                  "detection step, or the last step; evenly spaced steps when the run is shorter than 41 steps).", ""]
            pop = e1.get("population")
            if pop and pop["runs"] > 1:
                L += [f"The figures show that run (run 0); the paper's claims are tested on all {pop['runs']} runs "
                      f"(one seed each): {pop['correct']:.0%} detect the right cell, median step {_fmt(pop['median'])} "
                      f"[{_fmt(pop['q1'])}, {_fmt(pop['q3'])}]; total entropy at detection median "
                      f"{_fmt(pop['entropy_at_detection'])} bits; {pop['cycles']:.0%} rebound with >= 2 climbs; "
                      f"the argmax first sits on the target for 5 steps at median step "
                      f"{_fmt(pop['first_hit_median'])}. Criteria and verdicts: see the claims table.", ""]
        L += (image("E1_entropy.png", "E1 entropy") + image("E1_heatmaps.png", "E1 heatmaps")
              + image("E1_km.png", "E1 Kaplan-Meier"))
    for exp_id in ("E2", "E3", "E4"):
        if exp_id in configs["experiments"]:
            exp = configs["experiments"][exp_id]
            L += [f"## {exp_id}: {exp['title']}", "", exp["claim"], ""]
            cells = stats.get(exp_id, {}).values()
            if cells and not any(s["detected"] for s in cells):
                runs, limit = sum(s["runs"] for s in cells), max(s["max_steps"] for s in cells)
                L += [f"All {runs} runs were censored: none detected within {limit} steps, so there are no "
                      "detection steps to plot (the detection statistics below give the rates).", ""]
            L += (image(f"{exp_id}_km.png", f"{exp_id} Kaplan-Meier") + image(f"{exp_id}_boxplot.png",
                                                                              f"{exp_id} box plots")
                  + image(f"{exp_id}_entropy.png", f"{exp_id} entropy"))
    return L
