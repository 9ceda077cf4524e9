"""``mts bench``'s rounds: every row measured in a fresh child process (:mod:`common.bench.measure`),
N times in rounds over all the rows, each row's median run kept; then the report (:mod:`common.bench.report`)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from common.bench.report import ratio_notes, show
from common.bench.rows import FLOOR_MODES, FLOOR_WORK, ROWS, select_rows, sim_row_of
from common.errors import ConfigError, RunError


def _child(name: str, *, quick: bool, steps: int | None, work: dict | None = None) -> dict:
    command = [sys.executable, "-m", "common.bench.measure", "--row", name]
    if quick:
        command.append("--quick")
    if steps is not None:
        command += ["--steps", str(steps)]
    if work is not None:
        command += ["--work", json.dumps({key: work[key] for key in FLOOR_WORK})]
    proc = subprocess.run(command, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RunError(f"bench row {name} failed (exit {proc.returncode}): {last}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def median_run(measured: list[dict]) -> dict:
    """The median run of a row by ``ms_per_step`` (the lower one of the middle two), with every
    run's ``ms_per_step`` in ``ms_per_step_runs`` when there are several."""
    ordered = sorted(measured, key=lambda r: r["ms_per_step"])
    row = dict(ordered[(len(ordered) - 1) // 2])
    if len(ordered) > 1:
        row["ms_per_step_runs"] = [r["ms_per_step"] for r in ordered]
    return row


def rounds(names: list[str], *, quick: bool, steps: int | None, repeat: int) -> tuple[dict[str, list[dict]], dict[str, str]]:
    """Measure every row of ``names`` ``repeat`` times, in rounds over all of them (so that a drift of the
    machine's speed hits every row alike), each in a child process; ``(row -> its measurements, row -> why its
    first failed measurement failed)``. A failed row does not stop the others (a big run may not start on a
    loaded machine)."""
    # a floor row spends the times of its sim row of the same round: measure the floor rows last
    order = sorted(names, key=lambda n: ROWS[n][0] in FLOOR_MODES)
    runs: dict[str, list[dict]] = {name: [] for name in names}
    failed: dict[str, str] = {}
    start = time.monotonic()
    total = len(order) * repeat
    for k in range(total):
        name = order[k % len(order)]
        sys.stderr.write(f"mts bench [{k + 1}/{total}] {name} ...")
        sys.stderr.flush()
        sim = runs.get(sim_row_of(name)) if ROWS[name][0] in FLOOR_MODES else None
        work = sim[-1] if sim else None
        try:
            runs[name].append(_child(name, quick=quick, steps=steps, work=work))
        except RunError as exc:
            failed.setdefault(name, str(exc))
            sys.stderr.write(f" failed ({time.monotonic() - start:.0f} s so far)\n")
            continue
        sys.stderr.write(f" done ({time.monotonic() - start:.0f} s so far)\n")
    return runs, failed


def bench(*, only: list[str], quick: bool, steps: int | None, repeat: int, json_path: str | None,
          png_path: str | None, run: tuple[bool, str]) -> int:
    """``mts bench``: the rows asked for (``only``, all when empty; ``run``: whether ``mts run`` is there, and
    why not), measured and reported; the exit code (1 if a row failed)."""
    if steps is not None and steps < 1:
        raise ConfigError(f"invalid --steps {steps}: must be an integer >= 1")
    if repeat < 1:
        raise ConfigError(f"invalid --repeat {repeat}: must be an integer >= 1")
    names, notes = select_rows(only, quick=quick, run=run)
    runs, failed = rounds(names, quick=quick, steps=steps, repeat=repeat)
    rows = [median_run(runs[name]) for name in names if runs[name]]
    notes += ratio_notes({r["name"]: r for r in rows})
    notes += [why + ("" if runs[name] else " (no measurement of it)") for name, why in failed.items()]
    show(rows, notes, json_path=json_path, png_path=png_path)
    if failed:
        print(f"mts bench: {len(failed)} row(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1  # a run failure, as the roles' exit codes say (2 is bad input)
    return 0
