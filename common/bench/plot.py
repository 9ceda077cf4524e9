"""The figure of ``mts bench --png FILE`` (matplotlib, Agg; an edge module: it writes a file).

Two panels against the number of searchers ``m`` (one point per grid and team of the rows):

- ms per step of the sim, run, floor and checked floor rows (log-log: a step that grows linearly
  in ``m`` is a line of slope 1);
- the messages a searcher process takes in per step in the run and floor rows, with the goal
  ``3 + mean neighbours`` (dashed) where the rows carry ``neighbours_per_searcher`` (the mean
  ``send_to`` at the start positions).

Uses :class:`matplotlib.figure.Figure` on an Agg canvas directly (no pyplot global state), as
:mod:`common.campaign.figures` does; :mod:`common.bench.report` imports it only to draw.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

DPI = 120
STYLE = {  # bench mode -> (label, colour, marker, line style)
    "sim": ("mts sim (in process)", "#1f77b4", "o", "-"),
    "run": ("mts run --no-record (m + 2 processes)", "#d62728", "s", "-"),
    "floor": ("protocol floor (bare processes)", "#2ca02c", "^", "none"),  # few rows: points, no line
    "checked": ("checked floor (the floor, its messages validated)", "#9467bd", "v", "none"),
}


def _series(rows: list[dict], kind: str, key: str) -> tuple[list[int], list[float]]:
    """``(m, value)`` of the rows of this bench mode (by name: ``sim-``, ``run-``, ``floor-``, ``checked-``), sorted
    by m."""
    points = sorted((int(r["searchers"]), float(r[key])) for r in rows
                    if str(r.get("name", "")).startswith(kind + "-") and r.get(key) is not None)
    return [m for m, _ in points], [v for _, v in points]


def _m_axis(ax, ms: list[int], grids: dict[int, str]) -> None:
    ax.set_xscale("log", base=2)
    ticks = sorted(set(ms))
    if ticks:
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{m}\n{grids[m]}" if m in grids else str(m) for m in ticks], fontsize=8)
        ax.set_xlim(ticks[0] / 1.3, ticks[-1] * 1.3)
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xlabel("searchers m (and grid)")
    ax.grid(alpha=0.3, which="both")


_OFFSETS = {"right": ((9, -3), "left"), "left": ((-7, -3), "right"), "above": ((0, 6), "center"),
            "below": ((0, -13), "center"), "upper left": ((-7, 6), "right")}


def _annotate(ax, ms: list[int], values: list[float], fmt: str, colour: str, *, where: str = "right") -> None:
    """The values next to their points (``where``: right, left, above or below them)."""
    offset, align = _OFFSETS[where]
    for m, v in zip(ms, values):
        ax.annotate(format(v, fmt), (m, v), textcoords="offset points", xytext=offset, ha=align, fontsize=7,
                    color=colour)


def _lines(ax, rows: list[dict], key: str, kinds: tuple[str, ...], fmt: str, *, floor_labels: str,
           run_labels: str = "right") -> list[int]:
    """One line (points for the floor) of ``key`` against m per row kind, annotated; the m values drawn."""
    drawn: list[int] = []
    for kind in kinds:
        ms, values = _series(rows, kind, key)
        if not ms:
            continue
        label, colour, marker, style = STYLE[kind]
        ax.plot(ms, values, marker=marker, ls=style, color=colour, lw=1.4, ms=5, label=label)
        _annotate(ax, ms, values, fmt, colour,
                  where=floor_labels if kind == "floor" else "upper left" if kind == "checked" else run_labels)
        drawn += ms
    return drawn


def plot(rows: list[dict], path: Path, *, title: str | None = None) -> Path:
    """Draw the two panels of ``rows`` (the bench's row dicts) into the PNG ``path``; returns ``path``."""
    fig = Figure(figsize=(11.5, 4.6))
    FigureCanvasAgg(fig)  # the Agg canvas, without pyplot's global state
    left, right = fig.subplots(1, 2)
    all_m: list[int] = []
    grids = {int(r["searchers"]): "x".join(map(str, r["grid"])) for r in rows if "grid" in r and "searchers" in r}

    all_m += _lines(left, rows, "ms_per_step", ("sim", "run", "floor", "checked"), ".3g", floor_labels="left")
    left.set_yscale("log")
    left.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    left.yaxis.set_minor_locator(NullLocator())
    left.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    step_ms = [v for kind in ("sim", "run", "floor", "checked") for v in _series(rows, kind, "ms_per_step")[1]
               if v > 0]
    if step_ms:  # room above the points for the legend, and below for the labels
        left.set_ylim(min(step_ms) / 1.8, max(step_ms) * 4.0)
    left.set_ylabel("ms per step (wall)")
    left.set_title("Step time")
    _m_axis(left, all_m, grids)
    if left.get_legend_handles_labels()[0]:
        left.legend(loc="upper left", fontsize=8)
    else:
        left.text(0.5, 0.5, "no sim, run or floor rows", ha="center", va="center", transform=left.transAxes)

    right_m = _lines(right, rows, "received_per_searcher_per_step", ("run", "floor"), ".1f", floor_labels="below",
                     run_labels="above")
    goal: dict[int, float] = {}
    for r in rows:
        if str(r.get("name", "")).startswith(("run-", "floor-")) and r.get("neighbours_per_searcher") is not None:
            goal[int(r["searchers"])] = 3.0 + float(r["neighbours_per_searcher"])
    if goal:
        gm = sorted(goal)
        right.plot(gm, [goal[m] for m in gm], ls="--", color="grey", lw=1.2,
                   label="goal: 3 + mean neighbours (send_to at the start positions)")
        right.plot(gm, [goal[m] for m in gm], ls="none", marker="_", ms=14, mew=1.2, color="grey")  # seen alone too
        right_m += gm
    right.set_ylabel("messages taken in per searcher per step")
    right.set_title("Messages per searcher (protocol v2)")
    _m_axis(right, right_m or all_m, grids)
    right.set_ylim(bottom=0)
    if right.get_legend_handles_labels()[0]:
        right.legend(loc="upper left", fontsize=8)
        top = max([*goal.values(), *(v for k in ("run", "floor")
                                      for v in _series(rows, k, "received_per_searcher_per_step")[1])])
        right.set_ylim(0, top * 1.45)  # room for the legend above the lines
    else:
        right.text(0.5, 0.5, "no run or floor rows", ha="center", va="center", transform=right.transAxes)

    fig.suptitle(title or "mts bench: cost per step against the team size", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path
