"""Grid geometry: positions, Chebyshev coverage squares and feasible moves.

Positions are ``(row, col)`` tuples of ints on an ``rows x cols`` grid.

The *fixed move order* used everywhere ties must be broken is the
lexicographic order of the displacement ``(dr, dc)``: for mobility 1 that is
``(-1,-1), (-1,0), (-1,1), (0,-1), (0,0), (0,1), (1,-1), (1,0), (1,1)``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

Position = tuple[int, int]


@lru_cache(maxsize=64)
def displacements(mobility: int) -> tuple[Position, ...]:
    """All displacements with Chebyshev norm <= ``mobility``, in the fixed move order."""
    span = range(-mobility, mobility + 1)
    return tuple((dr, dc) for dr in span for dc in span)


def in_grid(pos: Position, shape: tuple[int, int]) -> bool:
    return 0 <= pos[0] < shape[0] and 0 <= pos[1] < shape[1]


@lru_cache(maxsize=65536)
def feasible_moves(pos: Position, mobility: int, shape: tuple[int, int]) -> tuple[Position, ...]:
    """New positions reachable from ``pos`` in one step, in the fixed move order.

    The paper's action set ``X_t^i = {x : ||x||_inf <= r_m, v + x in A}``.
    """
    r, c = pos
    return tuple(
        (r + dr, c + dc) for dr, dc in displacements(mobility) if in_grid((r + dr, c + dc), shape)
    )


def chebyshev(a: Position, b: Position) -> int:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def window(pos: Position, radius: int, shape: tuple[int, int]) -> tuple[slice, slice]:
    """Slices of the square ``{a : ||a - pos||_inf <= radius}`` clipped to the grid."""
    r, c = pos
    return (
        slice(max(r - radius, 0), min(r + radius + 1, shape[0])),
        slice(max(c - radius, 0), min(c + radius + 1, shape[1])),
    )


@lru_cache(maxsize=65536)
def coverage_cells(pos: Position, radius: int, shape: tuple[int, int]) -> tuple[Position, ...]:
    """The coverage square ``C(v) = {a : ||a - v||_inf <= r_s}`` clipped to the grid, row-major."""
    rows, cols = window(pos, radius, shape)
    return tuple((r, c) for r in range(rows.start, rows.stop) for c in range(cols.start, cols.stop))


def coverage_count(
    positions: list[Position] | tuple[Position, ...], radius: int, shape: tuple[int, int]
) -> np.ndarray:
    """``lambda(a)``: how many of ``positions`` cover each cell (int array of ``shape``)."""
    count = np.zeros(shape, dtype=np.int64)
    for pos in positions:
        count[window(pos, radius, shape)] += 1
    return count


def start_positions(count: int, shape: tuple[int, int]) -> list[Position]:
    """Default start: spread along the first row, column ``floor((k + 0.5) * cols / m)``."""
    cols = shape[1]
    return [(0, int((k + 0.5) * cols / count)) for k in range(count)]
