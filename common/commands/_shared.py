"""Pieces every subcommand shares: config arguments, run folders, the Phase 1 cache, progress."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from common import config as config_mod
from common.compiled import cache_root
from common.target_learning import TargetValue, train_target_value, training_hash


def add_config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE.toml", help="TOML config file (see README: Configuration)")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override one config key with a TOML value, e.g. --set grid=[5,5] --set searchers.count=4",
    )
    parser.add_argument("--seed", type=int, default=None, help="the run's one integer seed")


def resolve_config(args: argparse.Namespace) -> dict:
    return config_mod.load(args.config, overrides=args.overrides, seed=args.seed)


def cache_dir() -> Path:
    """Where Phase 1 tables are cached: ``$MTS_CACHE_DIR`` or ``~/.cache/mts``."""
    return cache_root() / "targets"


class Progress:
    """A one-line progress display on stderr (only when stderr is a terminal, unless forced)."""

    def __init__(self, label: str, *, enabled: bool | None = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.start = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.start
        eta = elapsed / done * (total - done) if done else 0.0
        sys.stderr.write(f"\r{self.label}: {done}/{total}  {elapsed:5.1f}s  eta {eta:5.1f}s ")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def target_value(config: dict, *, quiet: bool = False) -> TargetValue:
    """The Phase 1 table for ``config``: loaded from the cache, or trained (seconds) and cached."""
    path = cache_dir() / f"{training_hash(config)}.npz"
    if path.exists():
        return TargetValue.load(path)
    if not quiet:
        print(f"training the target value table (Phase 1), cached at {path}", file=sys.stderr)
    value = train_target_value(config, progress=None if quiet else Progress("Phase 1"))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    value.save(tmp)
    os.replace(tmp, path)
    return value


def new_run_dir(out: str | None) -> Path:
    """``--out DIR`` as given, or a fresh ``runs/<UTC time>`` folder."""
    if out:
        path = Path(out)
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        path = Path("runs") / stamp
        n = 1
        while path.exists():
            n += 1
            path = Path("runs") / f"{stamp}-{n}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_json(path: Path, obj) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def expectation_rule(config: dict) -> str:
    """How the lookahead takes its expectation, for the trace header (DESIGN.md section 3)."""
    la = config["lookahead"]
    return (f"exact enumeration while joint outcomes <= {la['max_outcomes']}, "
            f"else Monte Carlo with {la['mc_samples']} samples from the searcher's policy stream")
