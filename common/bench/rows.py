"""The rows of ``mts bench`` (docs/performance.md): their grids, teams and steps, and which ones are asked for.

Every row runs the scenario's defaults with ``alpha = 1e-6`` (:data:`NO_DETECTION`) so that no run
stops at a detection; a floor or checked row spends the times of its sim row (:func:`sim_row_of`).
"""

from __future__ import annotations

from common.errors import ConfigError

NO_DETECTION = "alpha=1e-6"
SHORT_PHASE1 = ("training.episodes=2", "training.steps=4")
# m + 2 processes start at once on the machine's cores: give the big runs' joins time (start-up only)
SLOW_START = ("network.join_timeout_ms=180000",)

# name -> (mode, grid side, searchers, steps, quick steps, extra overrides); a run row next to its sim row
ROWS: dict[str, tuple[str, int, int, int, int, tuple[str, ...]]] = {
    "sim-10x10-m3": ("sim", 10, 3, 300, 100, ()),
    "run-10x10-m3": ("run", 10, 3, 300, 100, ()),
    "floor-10x10-m3": ("floor", 10, 3, 300, 100, ()),
    "checked-10x10-m3": ("checked", 10, 3, 300, 100, ()),
    "sim-10x10-m3-rec": ("sim", 10, 3, 300, 100, ()),  # recorded (RECORDED), beside its unrecorded row
    "run-10x10-m3-rec": ("run", 10, 3, 300, 100, ()),
    "sim-32x32-m8": ("sim", 32, 8, 100, 30, SHORT_PHASE1),
    "run-32x32-m8": ("run", 32, 8, 100, 30, (*SHORT_PHASE1, *SLOW_START)),
    "sim-64x64-m16": ("sim", 64, 16, 50, 15, SHORT_PHASE1),
    "run-64x64-m16": ("run", 64, 16, 50, 15, (*SHORT_PHASE1, *SLOW_START)),
    "sim-128x128-m32": ("sim", 128, 32, 30, 8, SHORT_PHASE1),
    "run-128x128-m32": ("run", 128, 32, 30, 8, (*SHORT_PHASE1, *SLOW_START)),
    "sim-128x128-m32-rec": ("sim", 128, 32, 30, 8, SHORT_PHASE1),
    "run-128x128-m32-rec": ("run", 128, 32, 30, 8, (*SHORT_PHASE1, *SLOW_START)),
    "floor-128x128-m32": ("floor", 128, 32, 30, 8, SHORT_PHASE1),
    "sim-256x256-m64": ("sim", 256, 64, 20, 5, SHORT_PHASE1),  # not in --quick (FULL_ONLY)
    "run-256x256-m64": ("run", 256, 64, 20, 5, (*SHORT_PHASE1, *SLOW_START)),
    "phase1-10x10": ("phase1", 10, 3, 0, 0, ()),
    "env-10x10-m3": ("env", 10, 3, 300, 100, ()),  # common.bench.testbed
    "env-64x64-m16": ("env", 64, 16, 50, 15, SHORT_PHASE1),
    "protocol-10x10-m3": ("protocol", 10, 3, 20000, 5000, ()),
    # three hosts (network namespaces, a router each: common.bench.fabric) beside one router, same grid and team
    "sim-64x64-m24": ("sim", 64, 24, 30, 10, SHORT_PHASE1),
    "run-64x64-m24": ("run", 64, 24, 30, 10, (*SHORT_PHASE1, *SLOW_START)),
    "hosts-64x64-m24": ("hosts", 64, 24, 30, 10, (*SHORT_PHASE1, *SLOW_START)),
    "sim-128x128-m48": ("sim", 128, 48, 20, 6, SHORT_PHASE1),
    "run-128x128-m48": ("run", 128, 48, 20, 6, (*SHORT_PHASE1, *SLOW_START)),
    "hosts-128x128-m48": ("hosts", 128, 48, 20, 6, (*SHORT_PHASE1, *SLOW_START)),
}
RECORDED = ("sim-10x10-m3-rec", "run-10x10-m3-rec", "sim-128x128-m32-rec", "run-128x128-m32-rec")
FULL_ONLY = ("sim-256x256-m64", "run-256x256-m64",  # skipped with --quick (66 processes for the run row)
             "sim-128x128-m48", "run-128x128-m48", "hosts-128x128-m48")
FLOOR_MODES = ("floor", "checked")  # rows that spend their sim row's times (measured after it)
FLOOR_WORK = ("model_ms_per_step", "decision_ms_per_step", "decision_ms_per_searcher", "trace_ms_per_step")


def overrides(name: str, steps: int) -> list[str]:
    _, side, searchers, _, _, extra = ROWS[name]
    return [f"grid=[{side},{side}]", f"searchers.count={searchers}", f"max_steps={steps}", NO_DETECTION, *extra]


def sim_row_of(name: str, mode: str = "sim") -> str:
    """The row of ``mode`` of the same grid and team as ``name`` (``run-32x32-m8`` -> ``sim-32x32-m8``)."""
    return f"{mode}-{name.split('-', 1)[1]}"


def select_rows(only: list[str], *, quick: bool, run: tuple[bool, str]) -> tuple[list[str], list[str]]:
    """The rows to measure, in table order, and the notes on those left out (``--quick`` leaves out
    :data:`FULL_ONLY`; a run row needs ``mts run``: ``run`` is whether it is there, and why not)."""
    names = list(only) or list(ROWS)
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        raise ConfigError(f"unknown bench row {unknown[0]!r}: expected one of {', '.join(ROWS)}")
    notes = []
    if quick and any(n in FULL_ONLY for n in names):
        skipped = [n for n in names if n in FULL_ONLY]
        names = [n for n in names if n not in FULL_ONLY]
        notes.append(f"{', '.join(skipped)} skipped with --quick (the full suite only: run without --quick)")
    if any(ROWS[n][0] == "run" for n in names):
        ok, why = run
        if not ok:
            names = [n for n in names if ROWS[n][0] != "run"]
            notes.append(f"run row skipped: {why}")
    return names, notes
