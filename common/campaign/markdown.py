"""Markdown pieces of the campaign report: numbers as text, rates and medians with their intervals, tables."""

from __future__ import annotations


def fmt(x, digits=3) -> str:
    """A table cell: ``–`` for None, yes / no for a bool, ``digits`` significant digits for a float."""
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def table(header: list[str], rows: list[list]) -> list[str]:
    """The lines of a markdown table (strings as they are, anything else through :func:`fmt`)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(c) if not isinstance(c, str) else c for c in row) + " |" for row in rows]
    return lines


def step_cell(x, limit) -> str:
    """A step from Kaplan-Meier: ``> limit`` when None (the curve does not get there within the limit)."""
    return f"> {limit}" if x is None else fmt(x)


def _interval(lo, hi, *, limit) -> str:
    """``[lo, hi]`` of a median's bootstrap interval; a bound beyond the step limit reads ``> limit``."""
    return f"[{step_cell(lo, limit)}, {step_cell(hi, limit)}]"


def rate_cell(count: int, n: int, lo: float, hi: float) -> str:
    """``12/30 40 % [25, 58]``: a rate with its Wilson 95 % interval."""
    return f"{count}/{n} {count / n:.0%} [{lo:.0%}, {hi:.0%}]" if n else "–"


def median_cell(s: dict) -> str:
    """The Kaplan-Meier median of the time to detection with its bootstrap 95 % interval."""
    limit = s["max_steps"]
    return f"{step_cell(s['censored_median'], limit)} {_interval(s['median_lo'], s['median_hi'], limit=limit)}"
