"""The Phase 1 table cache: a config's target value table, trained once and kept by its training hash.

Tables live under ``$MTS_CACHE_DIR/targets`` (``~/.cache/mts/targets``), one
``<training hash>.npz`` each (:func:`common.model.target_learning.training_hash`:
every config key the training reads). A table is written to a temporary file and
renamed, so processes that train the same table at once never read half of one.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from common.kernels.compiled import cache_root
from common.model.target_learning import TargetValue, train_target_value, training_hash
from common.runtime.logs import logger
from common.runtime.progress import Progress

log = logger("tables")


def save_table(value: TargetValue, path: str | Path) -> None:
    """``value`` as an ``.npz`` file (no pickles: plain arrays, names and numbers)."""
    np.savez(
        path, grid=value.grid, value=value.value, next_mean=value.next_mean, reward=value.reward,
        samples=value.samples, names=np.array(value.names), pis=value.pis,
        xi=np.array(value.xi), iterations=np.array(value.iterations),
        config_hash=np.array(value.config_hash),
    )


def load_table(path: str | Path) -> TargetValue:
    """The table :func:`save_table` wrote to ``path``."""
    with np.load(path, allow_pickle=False) as data:
        return TargetValue(
            grid=data["grid"], value=data["value"], next_mean=data["next_mean"],
            reward=data["reward"], samples=data["samples"],
            names=tuple(str(x) for x in data["names"]), pis=data["pis"],
            xi=float(data["xi"]), iterations=int(data["iterations"]),
            config_hash=str(data["config_hash"]),
        )


def cache_dir() -> Path:
    """Where Phase 1 tables are cached: ``$MTS_CACHE_DIR`` or ``~/.cache/mts``."""
    return cache_root() / "targets"


def target_value(config: dict, *, quiet: bool = False) -> TargetValue:
    """The Phase 1 table for ``config``: loaded from the cache, or trained (seconds) and cached."""
    path = cache_dir() / f"{training_hash(config)}.npz"
    if path.exists():
        return load_table(path)
    if not quiet:
        log.info("training the target value table (Phase 1), cached at %s", path)
    value = train_target_value(config, progress=None if quiet else Progress("Phase 1"))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    save_table(value, tmp)
    os.replace(tmp, path)
    return value
