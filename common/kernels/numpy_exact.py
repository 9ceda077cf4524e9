"""numpy's own arithmetic reproduced bit for bit in numba: the pairwise sum behind ``numpy.mean``
(:func:`mean_kernel`) and ``numpy.interp`` at one point (:func:`np_interp`)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def _pairwise_block(a, lo, n):
    """numpy's pairwise sum of ``a[lo:lo + n]`` for ``n <= 128`` (``DOUBLE_pairwise_sum``): a plain sum
    below 8 values, else 8 interleaved partial sums added as a tree, then the rest in order."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    m = n - n % 8
    for i in range(lo + 8, lo + m, 8):
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(lo + m, lo + n):
        res += a[i]
    return res


@njit(cache=True, error_model="numpy")
def _pairwise_sum(a):
    """``numpy.add.reduce`` of the 1-D contiguous ``a`` bit for bit: ``0.0 +`` numpy's pairwise sum, whose
    blocks above 128 values split at half rounded down to a multiple of 8 (left part first), evaluated
    here with an explicit stack instead of recursion."""
    n = a.shape[0]
    if n <= 128:
        return 0.0 + _pairwise_block(a, 0, n)
    st_lo = np.empty(192, dtype=np.int64)
    st_n = np.empty(192, dtype=np.int64)
    st_stage = np.empty(192, dtype=np.int64)
    vals = np.empty(96)
    top, n_vals = 0, 0
    st_lo[0], st_n[0], st_stage[0] = 0, n, 0
    top = 1
    while top > 0:
        top -= 1
        lo, m, stage = st_lo[top], st_n[top], st_stage[top]
        if m <= 128:
            vals[n_vals] = _pairwise_block(a, lo, m)
            n_vals += 1
            continue
        if stage == 1:
            right = vals[n_vals - 1]
            left = vals[n_vals - 2]
            n_vals -= 1
            vals[n_vals - 1] = left + right
            continue
        m2 = m // 2
        m2 -= m2 % 8
        st_lo[top], st_n[top], st_stage[top] = lo, m, 1
        st_lo[top + 1], st_n[top + 1], st_stage[top + 1] = lo + m2, m - m2, 0
        st_lo[top + 2], st_n[top + 2], st_stage[top + 2] = lo, m2, 0
        top += 3
    return 0.0 + vals[0]


@njit(cache=True, error_model="numpy")
def mean_kernel(grid):
    """``numpy.mean`` of a C-contiguous grid, bit for bit (:func:`_pairwise_sum` over the cells in memory
    order, divided by their number)."""
    flat = grid.reshape(grid.size)
    return _pairwise_sum(flat) / flat.shape[0]


@njit(cache=True, error_model="numpy")
def np_interp(x, xp, fp):
    """``numpy.interp(x, xp, fp)`` for one ``x``, bit for bit, for strictly increasing finite ``xp`` with at
    least 2 points (numpy's ``arr_interp``: the ends outside, ``fp[j]`` at a knot, else the slope from the
    left knot, from the right one if that is nan)."""
    n = xp.shape[0]
    if np.isnan(x):
        return x
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    lo, hi = 0, n  # xp[lo] <= x < xp[hi] (hi = n: beyond the last knot)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    j = lo
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    res = slope * (x - xp[j]) + fp[j]
    if np.isnan(res):
        res = slope * (x - xp[j + 1]) + fp[j + 1]
        if np.isnan(res) and fp[j] == fp[j + 1]:
            res = fp[j]
    return res
