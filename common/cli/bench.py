"""``mts bench``: the performance suite (docs/performance.md), one fresh process per row.

Rows, each measured in its own child process (``python -m common.bench.measure
--row NAME``) so that its peak RSS is its own:

- ``sim-RxC-mM``: the in-process model (:class:`common.model.sim.Simulation`) writing
  its trace like ``mts sim``, for 10x10 m=3 (E1) up to 256x256 m=64.
  ``ms_per_step`` is the wall time of the steps (trace writing included, start-up
  and compilation excluded: ``summary.json``'s ``wall_s`` per step), next to the
  CPU time per step (on a shared machine the gap is contention), the time of the
  searchers' decisions per searcher and per step, and of the trace writing.
- ``phase1-10x10``: Phase 1 (``train_target_value``) on the E1 defaults.
- ``run-RxC-mM``: ``mts run --no-record`` (m + 2 OS processes; the sim rows do not record either) on
  the grid and team of the sim row ``sim-RxC-mM``, its ``summary.json`` and the roles' stats read
  back: the overhead ratio over that sim row, the CPU time per step of all the roles together (every
  thread, from the first step: above the wall time when processes work in parallel, near twice it
  when two cores are full), the decision time per searcher over processes (wall, and the CPU time of
  the deciding thread: their gap is the wait for a CPU), the messages and payload bytes sent per step
  (a publication counts once, however many processes receive it), the messages and payload kB each
  searcher process took in per step (the mean over them of ``messages.received`` and
  ``bytes_received`` per step), and the start-up (``summary.json``'s ``startup_s``: launch to the
  first step).
- ``floor-RxC-mM``: the protocol floor (:mod:`common.bench.floor`): the run row's
  messages of protocol v2 between m + 2 bare processes over the same zenoh sessions (the searchers
  stay at their start positions), with the sim row's model and trace times spent as CPU busy loops
  and nothing else (no validation, bookkeeping or model). ``mts run`` sends the same messages
  through the same layer and does more, so the row is a lower bound for it and its ratio over the
  sim row the best ``mts run``'s could be on this machine; ``mts run`` minus the floor is what the
  roles' own work adds. It takes the times of the sim row ``sim-RxC-mM`` from the same round (or
  measures that sim row itself when it is not asked for).
- ``checked-RxC-mM``: the checked floor (:mod:`common.bench.floor`, ``--checked``): the floor row
  whose processes decode and validate every message they take in exactly as the roles do. Its ratio
  over the floor row is what the protocol's strict validation costs here; it is a lower bound for
  ``mts run`` as well.
- ``hosts-RxC-mM``: ``mts run --hosts`` over three hosts made of network namespaces
  (:mod:`common.bench.fabric`: a router each, the team in three runs of ids), beside ``run-RxC-mM``
  (one router) of the same grid and team: ms per step, and the bytes and packets crossing between
  hosts per step, read off each host's link (zenoh's wheel keeps no per-router message counts). It
  needs root and iproute2; elsewhere it fails with a note that says so.

Every run and floor row gets ``overhead_vs_sim`` (its ms per step over its sim row's), a run or
checked row ``overhead_vs_floor`` where its floor row was measured too, and a run row
``overhead_vs_checked`` where its checked row was. ``sim-256x256-m64`` and
``run-256x256-m64`` are left out with ``--quick``. ``--png FILE`` (or ``--json FILE``, beside it)
draws the rows (:mod:`common.bench.plot`).

With ``--repeat N`` every row is measured N times, in rounds over all the rows (so that a
drift of a shared machine's speed hits every row alike), and the table and JSON give each
row's median run, with every run's ``ms_per_step`` in ``ms_per_step_runs``; the run/sim
ratio is that of the medians.

Every row runs the scenario's defaults with ``alpha = 1e-6`` so that no run stops
at a detection and the step counts are the ones asked for; the big grids train
their (cached) Phase 1 table on 2 short episodes, since only the step cost is
measured there, and their runs wait up to 3 minutes for the m + 2 processes to join.
"""

from __future__ import annotations

import argparse

from common.bench.rows import FULL_ONLY, ROWS
from common.bench.runner import bench


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="the performance suite", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help=f"fewer steps per row, without {' and '.join(FULL_ONLY)}")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as a JSON list (and their figure beside "
                                                         "it, FILE with .png, unless --png says where)")
    parser.add_argument("--png", metavar="FILE", help="draw the rows (ms per step and messages taken in per searcher "
                                                      "against m) into this PNG file")
    parser.add_argument("--only", metavar="ROW", action="append", default=[],
                        help=f"run only this row (repeatable): {', '.join(ROWS)}")
    parser.add_argument("--steps", type=int, default=None, help="override every row's step count")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="measure every row N times, in rounds over all rows, and report each row's median "
                             "run (for a shared machine whose speed drifts; default 1)")
    parser.set_defaults(handler=main)


def run_available() -> tuple[bool, str]:
    from common import cli

    if "run" in cli.COMMANDS:
        return True, ""
    return False, "`mts run` is not registered in common.cli.COMMANDS (not built yet)"


def main(args: argparse.Namespace) -> int:
    return bench(only=args.only, quick=args.quick, steps=args.steps, repeat=args.repeat, json_path=args.json,
                 png_path=args.png, run=run_available())
