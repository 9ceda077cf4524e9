"""``mts sim``: one run in one process (the fast path), writing the run directory."""

from __future__ import annotations

import argparse
import os
import time

from common.commands._shared import (
    add_config_args, expectation_rule, new_run_dir, resolve_config, target_value, write_json,
)
from common.sim import Simulation
from common.trace import TraceWriter, header_record


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("sim", help="one run in one process (fast path)", description=__doc__)
    add_config_args(parser)
    parser.add_argument("--out", metavar="DIR", help="run directory (default: a new folder under runs/)")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    parser.set_defaults(handler=main)


def run_sim(config: dict, out, *, quiet: bool = True) -> dict:
    """Run one simulation into the folder ``out``; returns the summary."""
    value = target_value(config, quiet=quiet)
    sim = Simulation(config, value)
    with TraceWriter(out / "trace.jsonl") as trace:
        trace.write(header_record(config, mode="sim", target_table=value.config_hash,
                                  lookahead_expectation=expectation_rule(config)))
        start = time.perf_counter()
        for record in sim.records():
            if record["type"] == "end":
                wall_s = time.perf_counter() - start
                end = record
            trace.write(record)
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
    summary = run_sim(config, out, quiet=args.quiet)
    if not args.quiet:
        if summary["detected_at"] is None:
            verdict = f"not detected within {summary['steps']} steps"
        else:
            verdict = f"detected at step {summary['detected_at']} ({'correct' if summary['correct'] else 'WRONG cell'})"
        print(f"{verdict}; {summary['wall_s']:.2f} s for {summary['steps']} steps; run directory {out}")
    return 0
