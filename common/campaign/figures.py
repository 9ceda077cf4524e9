"""The campaign's figures as PNG files (matplotlib, Agg; an edge module: it writes files).

Uses :class:`matplotlib.figure.Figure` directly (no pyplot global state).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import PercentFormatter

from common.campaign.statistics import curve_band

DPI = 120
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b")


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def e1_entropy(path: Path, *, entropy, max_cell_entropy, hits, alpha: float, detected_at, title: str) -> Path:
    """Total posterior entropy over steps with argmax == target marks; max cell entropy with the alpha line."""
    t = np.arange(len(entropy))
    fig = Figure(figsize=(8, 5.6))
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    top.plot(t, entropy, color=COLORS[0], lw=1.4, label="total posterior entropy  sum_a h(b~_a(t))")
    mark = np.flatnonzero(np.asarray(hits, dtype=bool))
    top.plot(mark, np.asarray(entropy)[mark], "o", color="black", ms=3.2,
             label=f"argmax_a b~_a(t) is the target's cell ({len(mark)} steps)")
    bottom.plot(t, max_cell_entropy, color=COLORS[2], lw=1.2, label="max_a h(b~_a(t))")
    bottom.axhline(alpha, color=COLORS[1], ls="--", lw=1.2, label=f"alpha = {alpha:g}")
    for ax in (top, bottom):
        if detected_at is not None:
            ax.axvline(detected_at, color="grey", ls=":", lw=1.2)
        ax.grid(alpha=0.3)
    verdict = f"detected at step {detected_at}" if detected_at is not None else f"not detected in {len(t)} steps"
    top.set_title(f"{title}: {verdict}")
    top.set_ylabel("entropy (bits)")
    top.legend(loc="upper right", fontsize=8)
    bottom.set_ylabel("bits")
    bottom.set_xlabel("step t")
    bottom.set_ylim(0, 1.05)
    bottom.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def e1_heatmaps(path: Path, *, steps: list[dict], chosen: list[int], sensing_radius: int, title: str) -> Path:
    """Posterior belief maps at the ``chosen`` steps with searchers (and coverage) and the target."""
    fig = Figure(figsize=(3.3 * len(chosen) + 0.9, 3.9))
    axes = fig.subplots(1, len(chosen), squeeze=False)[0]
    image = None
    for ax, t in zip(axes, chosen):
        step = steps[t]
        post = np.asarray(step["posterior"])
        image = ax.imshow(post, vmin=0.0, vmax=1.0, cmap="viridis", origin="upper")
        at: dict[tuple[int, int], list[int]] = {}
        for s in step["searchers"]:
            r, c = s["pos"]
            at.setdefault((r, c), []).append(s["id"])
            # the sensed square, clipped to the grid (as the coverage is): never drawn past its edge
            r0, c0 = max(r - sensing_radius, 0), max(c - sensing_radius, 0)
            r1, c1 = min(r + sensing_radius, post.shape[0] - 1), min(c + sensing_radius, post.shape[1] - 1)
            ax.add_patch(Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0 + 1, r1 - r0 + 1, fill=False, ec="white", lw=1.0,
                                   ls="--"))
        for (r, c), ids in at.items():
            ax.plot(c, r, "o", ms=13, mfc=COLORS[3], mec="white", mew=1.2)
            ax.text(c + 0.32, r - 0.32, ",".join(map(str, ids)), ha="left", va="bottom", fontsize=7,
                    color="white", fontweight="bold")
        tr, tc = step["target"]
        ax.plot(tc, tr, "*", ms=13, mfc=COLORS[1], mec="white", mew=0.8)  # on top: visible inside a searcher
        label = f"step {t}"
        if step.get("detected"):
            label += " (detected)"
        ax.set_title(label, fontsize=10)
        ax.set_xticks(range(post.shape[1]))
        ax.set_yticks(range(post.shape[0]))
        ax.set_xlim(-0.5, post.shape[1] - 0.5)  # the grid and nothing else, whatever is drawn near its edge
        ax.set_ylim(post.shape[0] - 0.5, -0.5)
        ax.tick_params(labelsize=6)
    fig.suptitle(f"{title}: posterior b~(t); orange circles = searchers with their ids (dashed: coverage), "
                 "red star = target", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.93, 1))
    cax = fig.add_axes((0.945, 0.15, 0.012, 0.68))
    fig.colorbar(image, cax=cax, label="b~_a(t)")
    return _save(fig, path)


def boxplot(path: Path, *, groups: list[dict], title: str, xlabel: str, limit: int,
            colors: list[str] | None = None, legend: list[tuple[str, str]] | None = None,
            group_labels: list[tuple[float, str]] | None = None) -> Path:
    """Box plots of detection steps among detected runs, one per group, with detected / censored counts.

    ``groups``: dicts with ``label``, ``steps`` (detection steps of detected
    runs), ``runs`` and optionally ``position``. Censored runs are not drawn
    as points: each box is annotated ``detected/runs`` and the censored count.
    """
    fig = Figure(figsize=(max(6.0, 0.95 * len(groups) + 2.5), 4.8))
    ax = fig.subplots()
    positions = [g.get("position", i + 1) for i, g in enumerate(groups)]
    data = [g["steps"] if len(g["steps"]) else [np.nan] for g in groups]
    parts = ax.boxplot(data, positions=positions, widths=0.6, patch_artist=True, showfliers=True,
                       flierprops={"marker": ".", "ms": 4}, medianprops={"color": "black", "lw": 1.6})
    for k, box in enumerate(parts["boxes"]):
        box.set_facecolor((colors[k] if colors else COLORS[0]) + "66")
    ax.axhline(limit, color="grey", ls=":", lw=1)
    ax.annotate(f"step\nlimit\n{limit}", xy=(1.0, limit), xycoords=("axes fraction", "data"), xytext=(3, 0),
                textcoords="offset points", va="center", ha="left", fontsize=7, color="grey")
    top = limit * 1.24  # room above the limit for the counts, clear of any box
    for pos, g in zip(positions, groups):
        censored = g["runs"] - len(g["steps"])
        ax.text(pos, limit * 1.02, f"{len(g['steps'])}/{g['runs']}\ndetected", ha="center", va="bottom", fontsize=7)
        if censored:
            ax.text(pos, limit * 1.13, f"{censored} censored", ha="center", va="bottom", fontsize=7, color=COLORS[1])
        if not len(g["steps"]):
            ax.text(pos, limit * 0.5, "no\ndetection", ha="center", va="center", fontsize=8, color=COLORS[1])
    ax.set_ylim(0, top)
    ax.set_xticks(positions)
    long_labels = max((len(g["label"]) for g in groups), default=0) > 12  # slanted, so that they do not overlap
    ax.set_xticklabels([g["label"] for g in groups], fontsize=8, rotation=25 if long_labels else 0,
                       ha="right" if long_labels else "center", rotation_mode="anchor")
    for center, text in group_labels or ():
        ax.annotate(text, xy=(center, 0), xycoords=("data", "axes fraction"), xytext=(0, -26),
                    textcoords="offset points", ha="center", va="top", fontsize=9, fontweight="bold")
    ax.set_xlabel(xlabel, labelpad=22 if group_labels else 4)
    ax.set_ylabel("detection step (detected runs only)")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    if legend:
        from matplotlib.patches import Patch

        ax.legend(handles=[Patch(fc=c + "66", ec="black", label=name) for name, c in legend], fontsize=8,
                  loc="lower left", bbox_to_anchor=(1.0, 0.0))
    fig.tight_layout()
    return _save(fig, path)


def entropy_bands(path: Path, *, series: list[dict], title: str, limit: int, min_active: int = 3) -> Path:
    """Median and quartile band of total posterior entropy per scenario, with runs still searching.

    ``series``: dicts with ``label`` and ``curves`` (one per-step list per run;
    a run stops at its detection step). At step t the band is over the runs
    still searching at t, drawn while at least ``min_active`` remain.
    """
    fig = Figure(figsize=(8, 5.6))
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for k, s in enumerate(series):
        band = curve_band(s["curves"], min_active=1)
        color = COLORS[k % len(COLORS)]
        active = np.asarray(band["active"])
        keep = active >= min_active
        t = np.asarray(band["t"])[keep]
        top.fill_between(t, np.asarray(band["q1"])[keep], np.asarray(band["q3"])[keep], color=color, alpha=0.2, lw=0)
        top.plot(t, np.asarray(band["median"])[keep], color=color, lw=1.5, label=f"{s['label']} (median, IQR band)")
        bottom.step(band["t"], active, where="post", color=color, lw=1.3, label=s["label"])
    top.set_ylabel("total posterior entropy (bits)")
    top.set_title(title, fontsize=10)
    top.legend(fontsize=8, loc="upper right")
    top.grid(alpha=0.3)
    bottom.set_ylabel("runs still searching")
    bottom.set_xlabel(f"step t (a run stops at its detection step; band over runs still searching, "
                      f">= {min_active})")
    bottom.set_xlim(0, limit)
    bottom.set_ylim(bottom=0)
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def rate_heatmaps(path: Path, *, panels: list[dict], title: str, xlabel: str, ylabel: str,
                  colorbar: str) -> Path:
    """Side-by-side heatmaps of rates in [0, 1], each cell annotated with its value in percent (grey: no value).

    Each panel: ``title``, ``values`` (rows x columns, NaN for no value), ``xticks``, ``yticks`` and optionally
    ``marks`` (same shape, bool: cells drawn with a hatch, e.g. the ones a test says cannot detect) and
    ``groups`` (row indices after which a thicker line separates groups of rows)."""
    n_rows = max(len(p["yticks"]) for p in panels)
    n_cols = sum(len(p["xticks"]) for p in panels)
    title_lines = title.count("\n") + 1
    height = 1.6 + 0.34 * n_rows + 0.22 * title_lines
    fig = Figure(figsize=(2.4 + 0.62 * n_cols + 1.6 * len(panels), height))
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    image = None
    for ax, panel in zip(axes, panels):
        values = np.asarray(panel["values"], dtype=np.float64)
        masked = np.ma.masked_invalid(values)
        image = ax.imshow(masked, cmap="viridis", vmin=0.0, vmax=1.0, aspect="auto")
        ax.set_facecolor("#d9d9d9")
        marks = panel.get("marks")
        for i in range(values.shape[0]):
            for j in range(values.shape[1]):
                v = values[i, j]
                if marks is not None and marks[i][j]:
                    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///", edgecolor="white",
                                           lw=0))
                text = "–" if np.isnan(v) else f"{100 * v:.0f}"
                ax.text(j, i, text, ha="center", va="center", fontsize=7,
                        color="black" if not np.isnan(v) and v > 0.6 else "white")
        for g in panel.get("groups", ()):
            ax.axhline(g + 0.5, color="white", lw=2.5)
        ax.set_xticks(range(len(panel["xticks"])), panel["xticks"], fontsize=8)
        ax.set_yticks(range(len(panel["yticks"])), panel["yticks"], fontsize=8)
        ax.set_title(panel["title"], fontsize=10)
        ax.set_xlabel(xlabel, fontsize=9)
    axes[0].set_ylabel(ylabel, fontsize=9)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0, 0.93, 1 - 0.2 * (title_lines - 1) / height))  # room for the title's extra lines
    cax = fig.add_axes((0.945, 0.15, 0.012, 0.7))
    fig.colorbar(image, cax=cax, label=colorbar, format=PercentFormatter(1.0))
    return _save(fig, path)


def kaplan_meier(path: Path, *, series: list[dict], title: str, limit: int) -> Path:
    """Kaplan-Meier curves of the share of runs not yet detected over steps, one per scenario, censored at the
    step limit (every run counts; :func:`common.campaign.statistics.kaplan_meier`). ``series``: dicts with
    ``label``, ``times`` and ``events`` (:func:`common.campaign.statistics.detection_times`)."""
    from common.campaign.statistics import kaplan_meier as km

    fig = Figure(figsize=(7.5, 4.6))
    ax = fig.subplots()
    for k, s in enumerate(series):
        u, surv = km(np.asarray(s["times"]), np.asarray(s["events"]))
        x = np.concatenate([[0.0], u, [float(limit)]])
        y = np.concatenate([[1.0], surv, [surv[-1] if surv.size else 1.0]])
        detected = int(np.sum(s["events"]))
        ax.step(x, y, where="post", color=COLORS[k % len(COLORS)], lw=1.5,
                label=f"{s['label']} ({detected}/{len(s['events'])} detected)")
    ax.axhline(0.5, color="grey", ls=":", lw=1)
    ax.axvline(limit, color="grey", ls=":", lw=1)
    ax.set_xlim(0, limit * 1.02)
    ax.set_ylim(0, 1.02)
    ax.yaxis.set_major_formatter(PercentFormatter(1.0))
    ax.set_xlabel(f"step t (censored at the limit, {limit})")
    ax.set_ylabel("runs not yet detected (Kaplan-Meier)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return _save(fig, path)
