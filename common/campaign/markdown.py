"""Markdown pieces of the campaign report: numbers as text and tables."""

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
