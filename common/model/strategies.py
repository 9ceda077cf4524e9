"""The target's finite family of mixed strategies and sampling a move from one.

A strategy is a ``(2 r_mt + 1, 2 r_mt + 1)`` array: ``pi[dr + r][dc + r]`` is the
probability of displacement ``(dr, dc)`` (the trace's ``pi_next`` layout).
The family (docs/modelling.md) holds: the uniform random walk; lazy walks
that stay with probability 0, .25, .5 or .75 and otherwise move uniformly to
one of the other displacements; and drifts toward each of the 8 compass
directions at two strengths ``s`` (probability ``s`` on the full-mobility step
in that direction, the rest spread uniformly over all displacements).
"""

from __future__ import annotations

from bisect import bisect_right
from functools import lru_cache
from itertools import accumulate

import numpy as np

from common.model.geometry import Position, in_grid

LAZY_STAY = (0.0, 0.25, 0.5, 0.75)
DRIFT_STRENGTHS = (0.4, 0.8)
DIRECTIONS = {
    "N": (-1, 0), "NE": (-1, 1), "E": (0, 1), "SE": (1, 1),
    "S": (1, 0), "SW": (1, -1), "W": (0, -1), "NW": (-1, -1),
}


def uniform_strategy(mobility: int) -> np.ndarray:
    size = 2 * mobility + 1
    return np.full((size, size), 1.0 / size**2)


@lru_cache(maxsize=8)
def _family(mobility: int) -> tuple[tuple[str, ...], np.ndarray]:
    size = 2 * mobility + 1
    uniform = uniform_strategy(mobility)
    names, pis = ["uniform"], [uniform]
    if size > 1:
        for stay in LAZY_STAY:
            pi = np.full((size, size), (1.0 - stay) / (size**2 - 1))
            pi[mobility, mobility] = stay
            names.append(f"lazy{stay:g}")
            pis.append(pi)
        for name, (dr, dc) in DIRECTIONS.items():
            for strength in DRIFT_STRENGTHS:
                pi = (1.0 - strength) * uniform
                pi[mobility + mobility * dr, mobility + mobility * dc] += strength
                names.append(f"drift{name}{strength:g}")
                pis.append(pi)
    stack = np.stack(pis)
    stack.setflags(write=False)
    return tuple(names), stack


def strategy_family(mobility: int) -> tuple[tuple[str, ...], np.ndarray]:
    """``(names, pis)`` with ``pis`` of shape ``(K, S, S)``; 21 strategies for mobility >= 1."""
    return _family(mobility)


def sample_move(
    pi: np.ndarray, position: Position, shape: tuple[int, int], rng: np.random.Generator
) -> Position:
    """Draw the target's next cell from ``pi`` restricted to feasible moves and renormalised.

    One uniform draw from ``rng``; with no feasible move of positive probability
    the target stays.
    """
    radius = (pi.shape[0] - 1) // 2
    cells, weights = [], []
    for i, row in enumerate(np.asarray(pi, dtype=np.float64).tolist()):  # plain floats: a 3x3 table
        for j, w in enumerate(row):
            cell = (position[0] + i - radius, position[1] + j - radius)
            if w > 0.0 and in_grid(cell, shape):
                cells.append(cell)
                weights.append(w)
    u = rng.random()
    if not cells:
        return position
    cum = list(accumulate(weights))  # the running sums of np.cumsum, in the same order
    index = bisect_right(cum, u * cum[-1])  # np.searchsorted(..., side="right")
    return cells[min(index, len(cells) - 1)]
