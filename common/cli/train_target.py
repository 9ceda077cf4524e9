"""``mts train-target``: Phase 1, the target's value table over the average belief."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from common.model.target_learning import train_target_value
from common.runtime.args import add_config_args, resolve_config
from common.runtime.progress import Progress
from common.runtime.tables import save_table


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("train-target", help="Phase 1: learn the target value table", description=__doc__)
    add_config_args(parser)
    parser.add_argument("--out", metavar="FILE.npz", required=True, help="where to write the table")
    parser.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    config = resolve_config(args)
    start = time.perf_counter()
    value = train_target_value(config, progress=Progress("Phase 1"))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_table(value, out)
    took = time.perf_counter() - start
    visited = int((value.samples[:, 0] > 0).sum())
    print(
        f"wrote {out}: {len(value.names)} strategies, {len(value.grid)} belief points ({visited} visited), "
        f"value iteration converged in {value.iterations} iterations; {took:.1f} s; config hash {value.config_hash}",
        file=sys.stdout,
    )
    return 0
