"""The belief prediction ``T(b~, pi)`` (``eq_transition``) of one grid for every strategy of a stack, with
the same floating-point operations in the same order as :func:`common.model.belief.transition`."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def transition_one(post, rows, cols, pis, zs, positive, all_positive, cap, k, dst, qpad, acc, offs, ws):
    """``dst[r * cols + c] = T(post, pis[k])[r, c]`` (as :func:`transition_kernel`) with ``post``, ``zs[k]``
    and ``positive[k]`` flat (row-major, ``rows * cols``); ``qpad``, ``acc``, ``offs``, ``ws`` are scratch
    (:func:`transition_scratch`).

    Where every normaliser is positive and the weights are finite, ``q = post / Z`` sits in ``qpad`` with
    ``R`` zero rows and columns around it, and ``acc`` holds the output rows at the same width, so every
    displacement is one contiguous multiply-add over all rows (a loop the compiler vectorises), up to three
    displacements per pass (``((acc + w0 q0) + w1 q1) + w2 q2``: each cell's additions in the same order).
    An output cell whose source is off the grid reads a zero: ``out + w * 0`` is ``out`` bit for bit
    (``w`` finite, and ``out``, which starts at ``+0``, is never ``-0``), so every cell sees the same
    operations in the same order as the plain loop, which the other case runs (cells that keep their
    weight may hold ``-0``)."""
    size = pis.shape[1]
    radius = (size - 1) // 2
    n = rows * cols
    finite = True
    for i in range(size):
        for j in range(size):
            w = pis[k, i, j]
            if w - w != 0.0:  # nan or infinity
                finite = False
    zk = zs[k]
    if all_positive and finite:
        width = cols + 2 * radius
        n_acc = rows * width
        for r in range(rows):
            base = (r + radius) * width + radius
            src = r * cols
            for c in range(cols):
                qpad[base + c] = post[src + c] / zk[src + c]
        for t in range(n_acc):
            acc[t] = 0.0
        nd = 0  # the displacements with a weight, in row-major order
        for i in range(size):
            for j in range(size):
                w = pis[k, i, j]
                if w != 0.0:
                    offs[nd] = (2 * radius - i) * width + (2 * radius - j)
                    ws[nd] = w
                    nd += 1
        d = 0
        while d < nd:
            if nd - d >= 3:
                w0, w1, w2 = ws[d], ws[d + 1], ws[d + 2]
                s0 = qpad[offs[d]:offs[d] + n_acc]
                s1 = qpad[offs[d + 1]:offs[d + 1] + n_acc]
                s2 = qpad[offs[d + 2]:offs[d + 2] + n_acc]
                for t in range(n_acc):
                    acc[t] = ((acc[t] + w0 * s0[t]) + w1 * s1[t]) + w2 * s2[t]
                d += 3
            elif nd - d == 2:
                w0, w1 = ws[d], ws[d + 1]
                s0 = qpad[offs[d]:offs[d] + n_acc]
                s1 = qpad[offs[d + 1]:offs[d + 1] + n_acc]
                for t in range(n_acc):
                    acc[t] = (acc[t] + w0 * s0[t]) + w1 * s1[t]
                d += 2
            else:
                w0 = ws[d]
                s0 = qpad[offs[d]:offs[d] + n_acc]
                for t in range(n_acc):
                    acc[t] = acc[t] + w0 * s0[t]
                d += 1
        for r in range(rows):
            src = r * width
            dst0 = r * cols
            for c in range(cols):
                v = acc[src + c]
                dst[dst0 + c] = cap if v > cap else v
        return
    q = acc  # rows * cols of it
    pk = positive[k]
    for t in range(n):
        if all_positive or pk[t]:
            q[t] = post[t] / zk[t]
            dst[t] = 0.0
        else:
            q[t] = 0.0
            dst[t] = post[t]
    for i in range(size):
        for j in range(size):
            w = pis[k, i, j]
            if w == 0.0:
                continue
            dr, dc = i - radius, j - radius
            for r in range(max(0, dr), rows - max(0, -dr)):
                o = r * cols
                s = (r - dr) * cols - dc
                for c in range(max(0, dc), cols - max(0, -dc)):
                    dst[o + c] = dst[o + c] + w * q[s + c]
    for t in range(n):
        if dst[t] > cap:
            dst[t] = cap


@njit(cache=True, error_model="numpy")
def transition_scratch(rows, cols, size):
    """Zeroed ``qpad`` and ``acc`` for :func:`transition_one`."""
    radius = (size - 1) // 2
    width = cols + 2 * radius
    return (np.zeros((rows + 2 * radius) * width + 2 * radius), np.zeros(rows * width + rows * cols),
            np.empty(size * size, dtype=np.int64), np.empty(size * size))


@njit(cache=True, error_model="numpy")
def transition_kernel(post, pis, zs, positive, all_positive, cap):
    """``T(b~, pi)`` (``eq_transition``) of one grid ``post`` for every ``pis[k]``: ``(K, rows, cols)``.

    ``zs[k]`` is the move normaliser of ``pis[k]`` and ``positive[k]`` where it is
    positive. As :func:`common.model.belief.transition`: cells whose normaliser is 0
    keep their weight, every displacement adds ``pi(y) b~(a - y) / Z(a - y)``
    (displacements in row-major order, each rounded as ``out + (w * q)``), then the
    cap (:func:`transition_one`).
    """
    n_k = pis.shape[0]
    rows, cols = post.shape
    out = np.empty((n_k, rows, cols))
    n = rows * cols
    flat = out.reshape((n_k, n))
    post_f, zs_f, pos_f = post.reshape(n), zs.reshape((n_k, n)), positive.reshape((n_k, n))
    qpad, acc, offs, ws = transition_scratch(rows, cols, pis.shape[1])
    for k in range(n_k):
        transition_one(post_f, rows, cols, pis, zs_f, pos_f, all_positive, cap, k, flat[k], qpad, acc, offs, ws)
    return out
