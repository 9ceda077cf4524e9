"""Warming the just-in-time kernels up before a deadline needs them (a process concern, not the model's).

Every process that steps a model calls :func:`warm_up` before its first step: the
roles on a thread while they open their session (:func:`common.runtime.role.preload`),
``mts sim``, the campaign's workers and ``mts bench`` before they time anything.
A model that was not warmed up computes the same values: the kernels compile on
first use instead.
"""

from __future__ import annotations

import fcntl
import os
import tempfile

import numpy as np

from common.kernels.compiled import KIND as KERNEL_KIND
from common.kernels.compiled import kernels as kernel
from common.model.belief import transition
from common.model.policies import SearchGeometry, Team, lookahead_values
from common.model.strategies import strategy_family
from common.model.target_learning import TargetValue

_WARM: set[str] = set()  # the kernel groups compiled or loaded in this process


def warm_up(*, lookahead: bool = True) -> None:
    """Compile (or load from numba's cache) the just-in-time kernels before they are timed or needed.

    Nothing to do when :mod:`common.kernels.compiled` loaded the ahead-of-time build.

    Two groups: the prediction kernels every role uses (``transition``, the KL
    sums of the target's choice) and, with ``lookahead``, the searchers'
    lookahead (the server and the target skip it: loading it costs start-up).
    The first compilation on a machine takes seconds; while numba's cache has no
    index for a kernel yet, processes starting at the same time wait on a file
    lock so that one compiles and the others load its cache. With the cache in
    place (``mts run`` and the docker image compile before the roles start) they
    load it side by side: the lock would queue five roles' loads one after the
    other at start-up. Idempotent.
    """
    wanted = {"prediction", "lookahead"} if lookahead else {"prediction"}
    if KERNEL_KIND == "aot" or wanted <= _WARM:  # the ahead-of-time build is ready as soon as it is loaded
        return
    groups = {"prediction": (kernel.transition_kernel, kernel.kl_sum_kernel, kernel.score_kernel),
              "lookahead": (kernel.immediate_kernel, kernel.outcome_counts, kernel.second_kernel)}
    cold = not all(_in_cache(k) for group in wanted for k in groups[group])
    lock_path = os.path.join(tempfile.gettempdir(), f"mts-numba-{os.getuid()}.lock")
    with open(lock_path, "a") as lock:
        if cold:
            fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            _, pis = strategy_family(1)
            prior = np.full((5, 5), 0.5)
            if "prediction" not in _WARM:
                predicted = transition(prior, pis)
                transition(prior, np.array(pis[1]))
                kernel.kl_sum_kernel(predicted.reshape((len(pis), -1)), 0.5)
                _warm_scores(prior, pis)
                _WARM.add("prediction")
            if lookahead and "lookahead" not in _WARM:
                geo = SearchGeometry((5, 5), 1, 1, 1)
                team = Team.from_sensors({0: (0.8, 0.1), 1: (0.8, 0.1)})
                for max_outcomes in (1, 1 << 20):  # Monte Carlo and exact
                    lookahead_values(
                        prior=prior, pi=pis[0], position=(2, 2), own_type=0, others=[((2, 3), 0)], team=team,
                        geo=geo, xi=0.5, max_outcomes=max_outcomes, mc_samples=4, rng=np.random.default_rng(0),
                    )
                _WARM.add("lookahead")
        finally:
            if cold:
                fcntl.flock(lock, fcntl.LOCK_UN)


def _warm_scores(prior: np.ndarray, pis: np.ndarray) -> None:
    """One ``TargetValue.scores`` (``kernels.score_kernel``) on a made-up three-point value table."""
    grid, k = np.linspace(0.0, 1.0, 3), len(pis)
    TargetValue(grid=grid, value=np.zeros(3), next_mean=np.tile(grid[:, None], (1, k)), reward=np.zeros((3, k)),
                samples=np.ones((3, k)), names=tuple(map(str, range(k))), pis=pis, xi=0.5, iterations=1,
                config_hash="warm-up").scores(prior)


def _in_cache(dispatcher) -> bool:
    """Whether numba's on-disk cache has an index for ``dispatcher`` (False if this numba keeps it elsewhere)."""
    index = getattr(getattr(getattr(dispatcher, "_cache", None), "_cache_file", None), "_index_path", None)
    return index is not None and os.path.exists(index)
