"""``mts sim``: one run in one process (the fast path), writing the run directory."""

from __future__ import annotations

import argparse
import os
import time

from common.contract.rundir import RECORDING_FILE, new_recording_id, new_run_dir, write_json
from common.contract.trace import TraceWriter
from common.model.config import expectation_rule
from common.model.records import header_record
from common.model.sim import Simulation
from common.recording.files import merge_recordings, part_path
from common.runtime.args import add_config_args, resolve_config
from common.runtime.tables import target_value
from common.runtime.warmup import warm_up


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("sim", help="one run in one process (fast path)", description=__doc__)
    add_config_args(parser)
    parser.add_argument("--out", metavar="DIR", help="run directory (default: a new folder under runs/)")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    parser.add_argument("--no-record", dest="record", action="store_false",
                        help=f"write no Rerun recording (default: DIR/{RECORDING_FILE})")
    parser.set_defaults(handler=main)


def run_sim(config: dict, out, *, quiet: bool = True, record: bool = False) -> dict:
    """Run one simulation into the folder ``out``; returns the summary.

    With ``record`` (the CLI's default; off for programmatic callers such as
    campaigns), this one process also logs every role's part of the Rerun
    recording to ``out/recording/sim.rrd``, flushed every step, and merges it
    into ``out/recording.rrd`` at the end. ``wall_s`` then includes the
    logging (not the final merge).
    """
    value = target_value(config, quiet=quiet)
    warm_up()
    sim = Simulation(config, value)
    rec = None
    if record:
        from common.recording.recorder import Recorder, recorded_steps  # lazy: rerun is heavy

        rec = Recorder(part_path(out, "sim"), recording_id=new_recording_id(), role="sim", config=config)
        rec.open()  # rerun imported and the static data sent before the first step
    try:
        with TraceWriter(out / "trace.jsonl") as trace:
            trace.write(header_record(config, mode="sim", target_table=value.config_hash,
                                      lookahead_expectation=expectation_rule(config)))
            start = time.perf_counter()
            for step in sim.records() if rec is None else recorded_steps(sim, rec):
                if step["type"] == "end":
                    wall_s = time.perf_counter() - start
                    end = step
                trace.write(step)
    finally:
        if rec is not None:  # also after an error or Ctrl-C: the steps so far are worth a recording
            rec.close()
            merge_recordings([rec.path], out / RECORDING_FILE, remove_parts=True)
    monte_carlo = any(s.used_monte_carlo for s in sim.searchers.values())
    summary = {
        **{k: v for k, v in end.items() if k != "type"},
        "wall_s": wall_s,
        "lookahead_expectation": "monte_carlo" if monte_carlo else "exact",
        "processes": [{"role": "sim", "id": None, "pid": os.getpid(), "exit_code": 0}],
        "messages": {"sent": 0, "received": 0, "dropped": 0, "rejected": 0, "late": 0},
    }
    write_json(out / "summary.json", summary)
    return summary


def main(args: argparse.Namespace) -> int:
    config = resolve_config(args)
    out = new_run_dir(args.out)
    summary = run_sim(config, out, quiet=args.quiet, record=args.record)
    if not args.quiet:
        if summary["detected_at"] is None:
            verdict = f"not detected within {summary['steps']} steps"
        else:
            verdict = f"detected at step {summary['detected_at']} ({'correct' if summary['correct'] else 'WRONG cell'})"
        print(f"{verdict}; {summary['wall_s']:.2f} s for {summary['steps']} steps; run directory {out}")
        if args.record:
            print(f"recording {out / RECORDING_FILE}; view it with: mts replay {out}")
    return 0
