"""The searcher's feasible moves on the grid, in the fixed move order the lookahead's values follow."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def feasible_moves(pos_r, pos_c, rm, rows, cols):
    """The feasible moves from ``(pos_r, pos_c)`` in the fixed move order (row-major displacements
    within ``rm``, clipped to the grid), as ``(rows, cols)`` arrays; :func:`common.model.geometry.feasible_moves`."""
    moves_r = np.empty((2 * rm + 1) ** 2, dtype=np.int64)
    moves_c = np.empty_like(moves_r)
    n = 0
    for dr in range(-rm, rm + 1):
        for dc in range(-rm, rm + 1):
            pr, pc = pos_r + dr, pos_c + dc
            if 0 <= pr < rows and 0 <= pc < cols:
                moves_r[n], moves_c[n] = pr, pc
                n += 1
    return moves_r[:n], moves_c[:n]
