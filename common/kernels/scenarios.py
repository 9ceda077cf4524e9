"""Passes over the lookahead's scenario rows: the expectation of the memoised ``Phi`` with the rows of
``Phi(+own) - Phi`` gathered (:func:`gather_g_d`), and the box sums over a next coverage folded into
the minimum over the next moves (:func:`box_row`). Each in a fixed order of additions."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def gather_g_d(memo, code, weights, row_d, n, mc, need_d):
    """``sum_s memo[2 code[s]]`` (times ``weights[s]`` unless ``mc``) over ``s < n`` and, with
    ``need_d``, ``row_d[s] = memo[2 code[s] + 1]``, in one pass over the scenarios. The sum in four
    interleaved partial sums (a latency-bound chain of additions otherwise), added as
    ``(s0 + s1) + (s2 + s3)``: a fixed order, the same result on every machine."""
    s0 = s1 = s2 = s3 = 0.0
    n4 = n - n % 4
    if mc and need_d:
        for s in range(0, n4, 4):
            c0, c1, c2, c3 = 2 * code[s], 2 * code[s + 1], 2 * code[s + 2], 2 * code[s + 3]
            s0 += memo[c0]
            s1 += memo[c1]
            s2 += memo[c2]
            s3 += memo[c3]
            row_d[s] = memo[c0 + 1]
            row_d[s + 1] = memo[c1 + 1]
            row_d[s + 2] = memo[c2 + 1]
            row_d[s + 3] = memo[c3 + 1]
        for s in range(n4, n):
            s0 += memo[2 * code[s]]
            row_d[s] = memo[2 * code[s] + 1]
    elif mc:
        for s in range(0, n4, 4):
            s0 += memo[2 * code[s]]
            s1 += memo[2 * code[s + 1]]
            s2 += memo[2 * code[s + 2]]
            s3 += memo[2 * code[s + 3]]
        for s in range(n4, n):
            s0 += memo[2 * code[s]]
    elif need_d:
        for s in range(0, n4, 4):
            c0, c1, c2, c3 = 2 * code[s], 2 * code[s + 1], 2 * code[s + 2], 2 * code[s + 3]
            s0 += weights[s] * memo[c0]
            s1 += weights[s + 1] * memo[c1]
            s2 += weights[s + 2] * memo[c2]
            s3 += weights[s + 3] * memo[c3]
            row_d[s] = memo[c0 + 1]
            row_d[s + 1] = memo[c1 + 1]
            row_d[s + 2] = memo[c2 + 1]
            row_d[s + 3] = memo[c3 + 1]
        for s in range(n4, n):
            s0 += weights[s] * memo[2 * code[s]]
            row_d[s] = memo[2 * code[s] + 1]
    else:
        for s in range(0, n4, 4):
            s0 += weights[s] * memo[2 * code[s]]
            s1 += weights[s + 1] * memo[2 * code[s + 1]]
            s2 += weights[s + 2] * memo[2 * code[s + 2]]
            s3 += weights[s + 3] * memo[2 * code[s + 3]]
        for s in range(n4, n):
            s0 += weights[s] * memo[2 * code[s]]
    return (s0 + s1) + (s2 + s3)


@njit(cache=True)
def box_row(drows, dsel, a0, width, box, best, n, first, last, first_box):
    """Add the d rows of the ``width`` cells ``a0, a0 + 1, ...`` of one row of a box to ``box``
    (``first``: ``box`` starts from them; additions left to right, as ``0 + d_1 + d_2 + ...``);
    on the box's ``last`` row, ``best = box`` (``first_box``) or else ``box = min(best, box)``, the
    caller then swapping the two (a minimum stored over ``best`` itself compiles to masked stores,
    slow on Zen 1). Widths up to 3 in one pass with the sum in registers."""
    ra = drows[dsel[a0]]
    rb = drows[dsel[a0 + 1]] if width >= 2 else ra
    rc = drows[dsel[a0 + 2]] if width >= 3 else ra
    if width > 3:  # all but the last two cells one at a time (the last two below, as width 2)
        for t in range(width - 2):
            ra = drows[dsel[a0 + t]]
            if first and t == 0:
                for s in range(n):
                    box[s] = ra[s]
            else:
                for s in range(n):
                    box[s] = box[s] + ra[s]
        ra, rb = drows[dsel[a0 + width - 2]], drows[dsel[a0 + width - 1]]
        first = False
        width = 2
    if width == 3:
        if first and last:
            if first_box:
                for s in range(n):
                    best[s] = (ra[s] + rb[s]) + rc[s]
            else:
                for s in range(n):
                    v = (ra[s] + rb[s]) + rc[s]
                    b = best[s]
                    box[s] = v if v < b else b
        elif first:
            for s in range(n):
                box[s] = (ra[s] + rb[s]) + rc[s]
        elif last:
            if first_box:
                for s in range(n):
                    best[s] = ((box[s] + ra[s]) + rb[s]) + rc[s]
            else:
                for s in range(n):
                    v = ((box[s] + ra[s]) + rb[s]) + rc[s]
                    b = best[s]
                    box[s] = v if v < b else b
        else:
            for s in range(n):
                box[s] = ((box[s] + ra[s]) + rb[s]) + rc[s]
    elif width == 2:
        if first and last:
            if first_box:
                for s in range(n):
                    best[s] = ra[s] + rb[s]
            else:
                for s in range(n):
                    v = ra[s] + rb[s]
                    b = best[s]
                    box[s] = v if v < b else b
        elif first:
            for s in range(n):
                box[s] = ra[s] + rb[s]
        elif last:
            if first_box:
                for s in range(n):
                    best[s] = (box[s] + ra[s]) + rb[s]
            else:
                for s in range(n):
                    v = (box[s] + ra[s]) + rb[s]
                    b = best[s]
                    box[s] = v if v < b else b
        else:
            for s in range(n):
                box[s] = (box[s] + ra[s]) + rb[s]
    else:
        if first and last:
            if first_box:
                for s in range(n):
                    best[s] = ra[s]
            else:
                for s in range(n):
                    v = ra[s]
                    b = best[s]
                    box[s] = v if v < b else b
        elif first:
            for s in range(n):
                box[s] = ra[s]
        elif last:
            if first_box:
                for s in range(n):
                    best[s] = box[s] + ra[s]
            else:
                for s in range(n):
                    v = box[s] + ra[s]
                    b = best[s]
                    box[s] = v if v < b else b
        else:
            for s in range(n):
                box[s] = box[s] + ra[s]
