"""``mts campaign E1|E2|E3|E4|E5|E6|all --out DIR``: the paper's experiments (all: E1-E4), the sensitivity study
E5, the belief-model study E6, figures and a report.

Runs are resumable: rerunning into the same folder skips every finished run.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from common.campaign.experiment import EXPERIMENT_IDS, PAPER_IDS, default_experiments_dir
from common.campaign.runner import run_campaign
from common.contract import configfile
from common.errors import ConfigError, RunError
from common.runtime.args import add_config_args


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "campaign", help="the paper's experiments: results table, figures, report", description=__doc__
    )
    parser.add_argument("experiments", nargs="+", metavar="E",
                        help=f"{', '.join(EXPERIMENT_IDS)}, or all (the paper's: {', '.join(PAPER_IDS)})")
    parser.add_argument("--out", required=True, metavar="DIR", help="campaign folder (created; reused to resume)")
    parser.add_argument("--runs", type=int, default=None, metavar="N",
                        help="runs per scenario, at most each scenario's own count (E1, E5's and E6's team: 30, else 100)")
    parser.add_argument("--jobs", type=int, default=None, metavar="J",
                        help=f"worker processes (default: the core count, {os.cpu_count()})")
    parser.add_argument("--traces", action="store_true",
                        help="keep the full trace of every run (E1 always keeps its trace)")
    parser.add_argument("--dask", metavar="ADDRESS", default=None,
                        help="run on the Dask distributed scheduler at ADDRESS (needs the dask extra)")
    parser.add_argument("--experiments-dir", metavar="DIR", default=None,
                        help="folder of E1.toml .. E6.toml, or your own (default: the ones shipped in the package, "
                             "common/campaign/experiments/)")
    parser.add_argument("--no-figures", action="store_true", help="skip figures and report (runs only)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no messages")
    add_config_args(parser)
    parser.set_defaults(handler=main)


def _ids(names: list[str], directory: Path) -> list[str]:
    """The experiment ids asked for: the paper's (any case), ``all`` of them, or the stem of any experiment file
    in ``directory`` (your own, with ``--experiments-dir``)."""
    out = []
    for name in names:
        if name.lower() == "all":
            wanted = list(PAPER_IDS)
        elif name.upper() in EXPERIMENT_IDS:
            wanted = [name.upper()]
        elif (directory / f"{name}.toml").is_file():
            wanted = [name]
        else:
            raise ConfigError(f"invalid experiment {name!r}: must be one of {', '.join(EXPERIMENT_IDS)}, all, or "
                              f"an experiment file's name in {directory}")
        out += [e for e in wanted if e not in out]
    return out


def main(args: argparse.Namespace) -> int:
    ids = _ids(args.experiments, Path(args.experiments_dir) if args.experiments_dir else default_experiments_dir())
    if args.runs is not None and args.runs < 1:
        raise ConfigError(f"invalid --runs {args.runs}: must be an integer >= 1")
    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"invalid --jobs {args.jobs}: must be an integer >= 1")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"invalid --seed {args.seed}: must be an integer >= 0")
    if not args.no_figures:
        try:
            import matplotlib  # noqa: F401 - only checks that the optional extra is installed
        except ImportError:
            raise RunError("figures need matplotlib: pip install -e '.[campaign]' (or pass --no-figures)") from None
    extra = configfile.load_file(args.config) if args.config else None
    log = (lambda s: None) if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    result = run_campaign(
        ids, out=Path(args.out), runs=args.runs, jobs=args.jobs, overrides=args.overrides, extra=extra,
        campaign_seed=args.seed or 0, keep_traces=args.traces, dask_address=args.dask,
        experiments_dir=Path(args.experiments_dir) if args.experiments_dir else None,
        progress=False if args.quiet else None, figures=not args.no_figures, log=log,
    )
    if not args.quiet:
        print(f"{result.ran} run(s) done, {result.done_before} already there, {result.trained} table(s) trained, "
              f"{result.wall_s:.1f} s; results {result.out / 'results.csv'}"
              + (f"; report {result.report}" if result.report else ""))
    return 0
