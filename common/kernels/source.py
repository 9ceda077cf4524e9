"""Compiled (numba) hot loops: the searcher's lookahead and the belief prediction.

Pure functions of arrays. :func:`transition_kernel` is :func:`common.model.belief.transition`
for one belief grid, with the same floating-point operations in the same order;
:func:`score_kernel` is ``TargetValue.scores`` (mean, prediction, KL sums and the
two interpolations) in one call, with the same bits as its numpy form.
The rest is the lookahead; :mod:`common.model.policies` prepares the inputs and holds
the documentation of what is computed (``immediate_values``,
``lookahead_values``). Everything there works on a *region*: the grid-clipped
window of radius ``r_s + 2 r_ms + r_mt`` around the searcher (or any window
holding the cells a function reads), given as ``b_region`` with its top-left
grid cell ``(r0, c0)``. Cost is independent of the grid size.

How the expectation of ``eq_lookahead_cost`` is evaluated fast, with the same
value as the plain enumeration (to rounding):

- ``b'(o) = T(b~(o), pi)`` is linear in ``b~`` before the cap at 1, so on the
  window ``U(v)`` it is ``T(b) + sum_c (b~_c(o_c) - b_c) K(., c)`` over the
  covered cells ``c``, with ``K(a, c) = pi(a - c) / Z(c)`` the footprint of
  ``c``. ``T(b)`` is computed once per decision.
- Cell ``a`` of ``U(v)`` depends on the outcomes of the covered cells ``c``
  with ``K(a, c) != 0`` only (at most ``(2 r_mt + 1)^2`` of them). Cells with
  none keep a constant ``Phi``; for the others the pair
  ``(Phi(lambda'(a), b'_a), Phi(lambda'(a) + own, b'_a))`` is memoised per
  cell on the mixed-radix code of those outcomes, so ``Phi`` is evaluated once
  per distinct local outcome instead of once per scenario.
- Only cells in the union of the next coverages ``C(p')`` enter the inner
  minimum; the rest of ``U(v)``, and the sum of ``Phi(lambda'(a), .)`` over all of
  it, add the same amount to every ``p'`` and leave the minimum as expectations.
- The work is laid out cell by cell over all scenarios at once: the codes
  are uint16 loops over scenarios (int32 above 2^15 scenarios; read straight
  from the rows of outcomes, which the compiler vectorises), the memo one
  buffer reused cell after cell; a cell with at most twice as many codes as
  scenarios keeps its memo as a table and builds ``b'`` for every code slot
  by slot (the same sums in the same order), evaluating all codes when there
  are at most ``_ALL_CODES`` of them and else those a stamp marks as
  occurring; other cells hash their codes. The memoised ``Phi`` is written as
  ``h(b) - I`` (fewer logarithms) and evaluated for all new local outcomes of
  a cell at once (:func:`_phi_new`) with an inlined logarithm the compiler
  vectorises (:func:`_log2`: bit operations and fdlibm's polynomial, within 3
  ulp of ``numpy.log2``; plain IEEE arithmetic, so the same on every
  machine). ``Phi`` and ``Phi(+own) - Phi`` sit side by side in the memo and
  are gathered in one pass (:func:`_gather_g_d`); the box sums over ``C(p')``
  add up to three rows of ``Phi(+own) - Phi`` per pass and fold in the
  minimum (:func:`_box_row`), in the same order of additions as one row at a
  time.
- Monte Carlo outcomes of every coverable region cell, with and without the own
  report, are drawn from the uniforms once per decision and shared by all moves;
  so a cell of ``U(v)`` that no own report reaches under a move sees the same
  draws under every such move, and its ``E[Phi]`` term and its row of
  ``Phi(+own) - Phi`` are computed once per decision (about a quarter of the
  cell-scenario work in E1).

Measured (``mts bench``, tests/unit/test_lookahead_fast.py for the equality):
on 694 captured E1 decisions (a 300-step run, 2 GHz Zen 1) :func:`second_kernel`
takes about 0.98 ms per call, down from 1.14 ms with int32 codes and one
logarithm per pass (the same values, bit for bit) and 1.9 ms for the layout
before that (int64 codes, a per-scenario dedup loop, separate logarithm
passes; same values to 4e-16 relative). Against that previous kernel the same
algorithm written with numpy alone took about 13x longer, which is why numba is
a dependency, and the plain enumeration of ``tests/reference_lookahead.py`` about 30x.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_ALL_CODES = 64  # table cells with at most this many codes evaluate Phi for all of them
_NO_MEMO_CODE = 1 << 30  # cells with more local outcomes than this are evaluated without memo (int32 codes)
_NARROW_SCEN = 1 << 15  # up to this many scenarios, codes and memo slots (below 4 x scenarios) fit uint16


@njit(cache=True)
def _h(p: float) -> float:
    """Binary entropy in bits with ``h(0) = h(1) = 0`` (as :func:`common.model.belief.entropy`)."""
    q = 1.0 - p
    a = p * np.log2(p) if p > 0.0 else 0.0
    b = q * np.log2(q) if q > 0.0 else 0.0
    return -(a + b)


_LN2_INV = 1.4426950408889634


# fdlibm's minimax coefficients of log(1 + f) = 2 s + s R(s^2), s = f / (2 + f), |s| < 0.1716
# (|R(z) - (log((1 + s) / (1 - s)) - 2 s) / s| < 2^-58.45)
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_FOLD = 0x3FE6A09E667F3BCE  # bits of the smallest folded mantissa: the double after sqrt(1/2)


@njit(cache=True, error_model="numpy", inline="always")
def _log2(x):
    """``log2(x)`` for finite ``x >= 0``: ``x = m 2^e`` with ``m`` in ``(sqrt(1/2), sqrt(2)]`` from
    the bits (adding ``1 - _FOLD`` carries into the exponent exactly when the mantissa exceeds
    ``sqrt(2)``), ``ln m = 2 s + s R(s^2)`` with ``s = (m - 1) / (m + 1)`` and fdlibm's polynomial
    ``R``: within 3 ulp of ``numpy.log2`` for normal numbers (0.2 on average, as the series to
    ``s^21`` it replaces), finite for 0 and subnormals (not accurate there).
    Integer bit operations and plain IEEE arithmetic only (no libm, no conversion from int64, no
    branch), so loops calling it vectorise and give the same result on every machine."""
    bits = np.float64(x).view(np.uint64) + np.uint64(0x3FF0000000000000 - _FOLD)
    m = np.uint64((bits & np.uint64(0x000FFFFFFFFFFFFF)) + np.uint64(_FOLD)).view(np.float64)
    # the biased exponent as the low bits of 2^52 (an int64 -> float64 conversion does not vectorise;
    # unsigned: a logical shift, one instruction where AVX2 has no 64-bit arithmetic shift)
    e = np.uint64((bits >> np.uint64(52)) | np.uint64(0x4330000000000000)).view(np.float64) - 4503599627371519.0
    s = (m - 1.0) / (m + 1.0)
    z = s * s
    r = z * (_LG1 + z * (_LG2 + z * (_LG3 + z * (_LG4 + z * (_LG5 + z * (_LG6 + z * _LG7))))))
    return e + (2.0 * s + s * r) * _LN2_INV


@njit(cache=True, error_model="numpy")
def log2_many(x, out):
    """``out[:] = log2(x)`` for finite ``x >= 0`` (:func:`_log2` over an array; what the tests measure)."""
    for i in range(x.shape[0]):
        out[i] = _log2(x[i])


@njit(cache=True, error_model="numpy", inline="always")
def _plogp(tab, kid, j0, cnt, new_b, acc, n, acc_h):
    """``acc[i] -= p_j log2 p_j`` for the ``cnt`` outcomes ``j0, j0 + 1, ...`` (at most 3) of table ``kid``
    at belief ``new_b[i]``, in outcome order (finite at ``p = 0``: ``0 log 0 = 0``), in one pass over
    ``i``; ``j0 == 0`` and ``cnt <= 2``: the pass also sets ``acc_h[i] = h(new_b[i])``."""
    max_out = (tab.shape[1] - 3) // 2
    l1a, l0a = tab[kid, 3 + j0], tab[kid, 3 + max_out + j0]
    l1b, l0b = (tab[kid, 4 + j0], tab[kid, 4 + max_out + j0]) if cnt >= 2 else (l1a, l0a)
    l1c, l0c = (tab[kid, 5 + j0], tab[kid, 5 + max_out + j0]) if cnt >= 3 else (l1a, l0a)
    if j0 == 0 and cnt <= 2:
        if cnt == 0:
            for i in range(n):
                b = new_b[i]
                q = 1.0 - b
                acc_h[i] = (0.0 - b * _log2(b)) - q * _log2(q)  # b in [0, 1]: 0 log 0 = 0
        elif cnt == 1:
            for i in range(n):
                b = new_b[i]
                q = 1.0 - b
                pa = b * l1a + q * l0a
                acc_h[i] = (0.0 - b * _log2(b)) - q * _log2(q)
                acc[i] = acc[i] - pa * _log2(pa)
        else:
            for i in range(n):
                b = new_b[i]
                q = 1.0 - b
                pa = b * l1a + q * l0a
                pb = b * l1b + q * l0b
                acc_h[i] = (0.0 - b * _log2(b)) - q * _log2(q)
                acc[i] = (acc[i] - pa * _log2(pa)) - pb * _log2(pb)
    elif cnt == 1:
        for i in range(n):
            b = new_b[i]
            q = 1.0 - b
            pa = b * l1a + q * l0a
            acc[i] = acc[i] - pa * _log2(pa)
    elif cnt == 2:
        for i in range(n):
            b = new_b[i]
            q = 1.0 - b
            pa = b * l1a + q * l0a
            pb = b * l1b + q * l0b
            acc[i] = (acc[i] - pa * _log2(pa)) - pb * _log2(pb)
    else:
        for i in range(n):
            b = new_b[i]
            q = 1.0 - b
            pa = b * l1a + q * l0a
            pb = b * l1b + q * l0b
            pc = b * l1c + q * l0c
            acc[i] = ((acc[i] - pa * _log2(pa)) - pb * _log2(pb)) - pc * _log2(pc)


@njit(cache=True, error_model="numpy")
def _phi_new(tab, k0, k1, need_d, new_b, slots, n, memo, acc_h, acc_0, acc_1):
    """The memo entries of ``n`` new local outcomes of a cell with beliefs ``new_b`` (capped):
    ``memo[2 slots[i]] = Phi(k0, b_i) = h(b_i) - I(k0, b_i)`` and ``memo[2 slots[i] + 1] =
    Phi(k1, b_i) - Phi(k0, b_i) = I(k0, b_i) - I(k1, b_i)`` (0 without ``need_d``), ``I`` as
    :func:`_info` with each ``-p log2 p`` sum over outcomes in outcome order; loops over the
    outcomes with vectorised logarithms (:func:`_log2`), up to three outcomes per pass (:func:`_plogp`:
    independent logarithms side by side, each sum still subtracted term by term in outcome order)."""
    n0 = int(tab[k0, 0]) if k0 != 0 else 0
    n1 = int(tab[k1, 0]) if (need_d and k1 != 0) else 0
    for i in range(n):
        acc_0[i] = 0.0
        acc_1[i] = 0.0
    # h(b) in one pass with the first two outcomes of k0 (of k1 if k0 has none)
    kf, af, cf = (k0, acc_0, min(n0, 2)) if n0 > 0 else (k1, acc_1, min(n1, 2))
    _plogp(tab, kf, 0, cf, new_b, af, n, acc_h)
    if n0 > 0:
        for j in range(cf, n0, 3):
            _plogp(tab, k0, j, min(n0 - j, 3), new_b, acc_0, n, acc_h)
        for j in range(0, n1, 3):
            _plogp(tab, k1, j, min(n1 - j, 3), new_b, acc_1, n, acc_h)
    else:
        for j in range(cf, n1, 3):
            _plogp(tab, k1, j, min(n1 - j, 3), new_b, acc_1, n, acc_h)
    h01, h00 = tab[k0, 1], tab[k0, 2]
    h11, h10 = tab[k1, 1], tab[k1, 2]
    for i in range(n):
        b = new_b[i]
        i0 = acc_0[i] - b * h01 - (1.0 - b) * h00 if n0 > 0 else 0.0
        hit = slots[i]
        memo[2 * hit] = acc_h[i] - i0
        if need_d:
            i1 = acc_1[i] - b * h11 - (1.0 - b) * h10 if n1 > 0 else 0.0
            memo[2 * hit + 1] = i0 - i1
        else:
            memo[2 * hit + 1] = 0.0


@njit(cache=True)
def _phi(tab: np.ndarray, kid: int, b: float) -> float:
    """``Phi`` (``eq_Phi_def``) of a cell with belief ``b`` whose coverage key has table ``kid``.

    ``tab[kid]`` is ``[n, H1, H0, L1 (width), L0 (width)]`` (see ``policies._Tables``);
    table 0 is the empty key: ``Phi(0, b) = h(b)``. Written as the plain sum over
    outcomes ``sum_j P_j h(b~_j)``. (Array arguments make numba calls slow, hence
    one table rather than several arrays.)
    """
    if kid == 0:
        return _h(b)
    width = (tab.shape[1] - 3) // 2
    total = 0.0
    for j in range(int(tab[kid, 0])):
        l1 = tab[kid, 3 + j]
        l0 = tab[kid, 3 + width + j]
        num = b * l1
        den = num + (1.0 - b) * l0
        post = num / den if den > 0.0 else b
        total += den * _h(post)
    return total


@njit(cache=True)
def _moves(pos_r, pos_c, rm, rows, cols):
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


@njit(cache=True)
def immediate_kernel(b_region, r0, c0, rows, cols, pos_r, pos_c, rs, rm, kid_oth, kid_plus, tab):
    """First term of ``eq_lookahead_cost`` for every feasible move (fixed move order).

    ``sum_{a in W(v)} Phi(lambda(a), b_a)`` with ``W(v)`` of radius ``r_s + r_ms``:
    the sum of ``Phi`` without the own coverage plus, over ``C(p)``, the change
    the own coverage makes. ``kid_oth``/``kid_plus`` are the table indices of each
    region cell's key without/with one more report of the own type.
    """
    reach = rs + rm
    wr0, wr1 = max(pos_r - reach, 0), min(pos_r + reach + 1, rows)
    wc0, wc1 = max(pos_c - reach, 0), min(pos_c + reach + 1, cols)
    delta = np.zeros((wr1 - wr0, wc1 - wc0))
    total = 0.0
    for r in range(wr0, wr1):
        for c in range(wc0, wc1):
            b = b_region[r - r0, c - c0]
            g0 = _phi(tab, kid_oth[r - r0, c - c0], b)
            g1 = _phi(tab, kid_plus[r - r0, c - c0], b)
            total += g0
            delta[r - wr0, c - wc0] = g1 - g0
    moves_r, moves_c = _moves(pos_r, pos_c, rm, rows, cols)
    out = np.empty(moves_r.shape[0])
    for m in range(moves_r.shape[0]):
        pr, pc = moves_r[m], moves_c[m]
        box = 0.0
        for r in range(max(pr - rs, 0), min(pr + rs + 1, rows)):
            for c in range(max(pc - rs, 0), min(pc + rs + 1, cols)):
                box += delta[r - wr0, c - wc0]
        out[m] = total + box
    return out


@njit(cache=True)
def outcome_counts(r0, c0, rows, cols, pos_r, pos_c, rs, rm, oth_total, kid_oth, kid_plus, tab, cap):
    """Per feasible move ``p``: the number of joint outcomes of the covered cells of the region,
    saturated at ``cap + 1`` (the exact / Monte Carlo switch of ``lookahead_values``)."""
    rh, rw = oth_total.shape
    moves_r, moves_c = _moves(pos_r, pos_c, rm, rows, cols)
    out = np.empty(moves_r.shape[0], dtype=np.int64)
    for m in range(moves_r.shape[0]):
        pr, pc = moves_r[m], moves_c[m]
        prod = 1
        for i in range(rh):
            for j in range(rw):
                own = abs(r0 + i - pr) <= rs and abs(c0 + j - pc) <= rs
                if own:
                    k = int(tab[kid_plus[i, j], 0])
                elif oth_total[i, j] > 0:
                    k = int(tab[kid_oth[i, j], 0])
                else:
                    continue
                if prod <= cap:
                    prod *= k
                    if prod > cap:
                        prod = cap + 1
        out[m] = prod
    return out


@njit(cache=True)
def _info(tab: np.ndarray, kid: int, b: float) -> float:
    """Mutual information of the target bit and the outcome of key ``kid`` at belief ``b``, in bits.

    ``I = H(P) - b H1 - (1 - b) H0`` with ``P_j = b L1_j + (1 - b) L0_j`` and ``H1``,
    ``H0`` the entropies of ``L1``, ``L0``; ``Phi(key, b) = h(b) - I`` (``eq_Phi_def``:
    the expected posterior entropy is the prior entropy less the information).
    """
    if kid == 0:
        return 0.0
    width = (tab.shape[1] - 3) // 2
    hp = 0.0
    for j in range(int(tab[kid, 0])):
        p = b * tab[kid, 3 + j] + (1.0 - b) * tab[kid, 3 + width + j]
        if p > 0.0:
            hp -= p * np.log2(p)
    return hp - b * tab[kid, 1] - (1.0 - b) * tab[kid, 2]


@njit(cache=True)
def _gather_g_d(memo, code, weights, row_d, n, mc, need_d):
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
def _box_row(drows, dsel, a0, width, box, best, n, first, last, first_box):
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


@njit(cache=True)
def second_kernel(b_region, pi, r0, c0, rows, cols, pos_r, pos_c, rs, rm, rt,
                  oth_total, kid_oth, kid_plus, tab, use_mc, uniforms):
    """``E_o[min_{p'} sum_{a in U(v)} Phi(lambda'(a), b'_a(o))]`` for every feasible move ``p``.

    ``use_mc[m]`` selects, per move, the exact enumeration of the joint outcomes
    of the region's covered cells (row-major cells, the first one varying
    slowest, probability the product of the cells' outcome probabilities) or the
    Monte Carlo mean over the rows of ``uniforms`` (``(samples, n)``, one column
    per region cell some move can cover, row-major: the cells a neighbour covers
    and those within ``r_s + r_ms`` of the position): the outcome of a cell is
    the first whose cumulative probability exceeds ``u * total`` (``searchsorted``
    right), capped at the last one.
    """
    # uint16 outcome rows and codes (half the memory traffic of int32, and 16 lanes per vector) while
    # every code and memo slot fits, else int32
    max_scen = _max_scen(r0, c0, rows, cols, pos_r, pos_c, rs, rm, oth_total, kid_oth, kid_plus, tab, use_mc,
                         uniforms.shape[0])
    if max_scen <= _NARROW_SCEN and (tab.shape[1] - 3) // 2 <= 1 << 16:
        return _second(b_region, pi, r0, c0, rows, cols, pos_r, pos_c, rs, rm, rt, oth_total, kid_oth,
                       kid_plus, tab, use_mc, uniforms, np.empty(0, dtype=np.uint16))
    return _second(b_region, pi, r0, c0, rows, cols, pos_r, pos_c, rs, rm, rt, oth_total, kid_oth, kid_plus,
                   tab, use_mc, uniforms, np.empty(0, dtype=np.int32))


@njit(cache=True)
def _max_scen(r0, c0, rows, cols, pos_r, pos_c, rs, rm, oth_total, kid_oth, kid_plus, tab, use_mc, n_mc):
    """The largest scenario count of any move of :func:`second_kernel` (at least 1)."""
    rh, rw = oth_total.shape
    max_scen = 1
    moves_r, moves_c = _moves(pos_r, pos_c, rm, rows, cols)
    for m in range(moves_r.shape[0]):
        if use_mc[m]:
            max_scen = max(max_scen, n_mc)
        else:
            n_scen = 1
            for i in range(rh):
                for j in range(rw):
                    if abs(r0 + i - moves_r[m]) <= rs and abs(c0 + j - moves_c[m]) <= rs:
                        n_scen *= int(tab[kid_plus[i, j], 0])
                    elif oth_total[i, j] > 0:
                        n_scen *= int(tab[kid_oth[i, j], 0])
            max_scen = max(max_scen, n_scen)
    return max_scen


@njit(cache=True)
def _second(b_region, pi, r0, c0, rows, cols, pos_r, pos_c, rs, rm, rt,
            oth_total, kid_oth, kid_plus, tab, use_mc, uniforms, proto):
    """:func:`second_kernel` with outcome rows and codes of the dtype of ``proto``; memo slots are
    relative to the cell (one memo buffer, reused cell after cell)."""
    rh, rw = b_region.shape
    n_region = rh * rw
    bf = b_region.ravel()
    size = 2 * rt + 1
    zf = np.zeros(n_region)  # Z(a') = sum_y pi(y) [a' + y on the grid] (move_normaliser)
    for ia in range(n_region):
        ar, ac = r0 + ia // rw, c0 + ia % rw
        for i in range(size):
            if 0 <= ar + i - rt < rows:
                for j in range(size):
                    if 0 <= ac + j - rt < cols:
                        zf[ia] += pi[i, j]
    reach_u = rs + 2 * rm
    reach_w = rs + rm
    ur0, ur1 = max(pos_r - reach_u, 0), min(pos_r + reach_u + 1, rows)
    uc0, uc1 = max(pos_c - reach_u, 0), min(pos_c + reach_u + 1, cols)
    uh, uw = ur1 - ur0, uc1 - uc0
    n_u = uh * uw
    max_out = (tab.shape[1] - 3) // 2

    reg_r = np.empty(n_region, dtype=np.int64)  # grid row / col of each region cell
    reg_c = np.empty(n_region, dtype=np.int64)
    for i in range(rh):
        for j in range(rw):
            reg_r[i * rw + j] = r0 + i
            reg_c[i * rw + j] = c0 + j
    kof = np.empty(n_region, dtype=np.int64)
    kpf = np.empty(n_region, dtype=np.int64)
    otf = np.empty(n_region, dtype=np.int64)
    for i in range(rh):
        for j in range(rw):
            kof[i * rw + j] = kid_oth[i, j]
            kpf[i * rw + j] = kid_plus[i, j]
            otf[i * rw + j] = oth_total[i, j]

    # U(v): T(b) before the cap (in the summation order of belief.transition), constant Phi's, footprints.
    u_reg = np.empty(n_u, dtype=np.int64)
    u_r = np.empty(n_u, dtype=np.int64)
    u_c = np.empty(n_u, dtype=np.int64)
    base = np.empty(n_u)
    g0c = np.empty(n_u)
    g1c = np.empty(n_u)
    for a in range(n_u):
        ar, ac = ur0 + a // uw, uc0 + a % uw
        ia = (ar - r0) * rw + (ac - c0)
        u_reg[a], u_r[a], u_c[a] = ia, ar, ac
        acc = bf[ia] if zf[ia] == 0.0 else 0.0
        for i in range(size):
            for j in range(size):
                p = pi[i, j]
                if p == 0.0:
                    continue
                sr, sc = ar - (i - rt), ac - (j - rt)
                if sr < 0 or sr >= rows or sc < 0 or sc >= cols:
                    continue
                z = zf[(sr - r0) * rw + (sc - c0)]
                acc += p * (bf[(sr - r0) * rw + (sc - c0)] / z if z > 0.0 else 0.0)
        base[a] = acc
        bc = min(acc, 1.0)
        hb = _h(bc)
        g0c[a] = hb - _info(tab, kof[ia], bc)
        g1c[a] = hb - _info(tab, kpf[ia], bc)

    # Outcome tables of every region cell as covered by the neighbours only (O) and with the own
    # report added (P, cells some candidate covers), and the Monte Carlo draws of both, once.
    tab_pr = np.zeros((2, n_region, max_out))
    tab_cum = np.zeros((2, n_region, max_out))
    tab_dp = np.zeros((2, n_region, max_out))
    tab_n = np.zeros((2, n_region), dtype=np.int64)
    for ia in range(n_region):
        for var in range(2):
            if var == 0:
                if otf[ia] == 0:
                    continue
                kid = kof[ia]
            else:
                if abs(reg_r[ia] - pos_r) > reach_w or abs(reg_c[ia] - pos_c) > reach_w:
                    continue
                kid = kpf[ia]
            b = bf[ia]
            nk = int(tab[kid, 0])
            tab_n[var, ia] = nk
            run = 0.0
            for o in range(nk):  # eq_posterior per outcome, in the order of outcome_likelihoods
                num = b * tab[kid, 3 + o]
                den = num + (1.0 - b) * tab[kid, 3 + max_out + o]
                tab_pr[var, ia, o] = den
                run += den
                tab_cum[var, ia, o] = run
                tab_dp[var, ia, o] = (num / den if den > 0.0 else b) - b
    n_mc = uniforms.shape[0]
    any_mc = False
    for m in range(use_mc.shape[0]):
        any_mc = any_mc or use_mc[m]
    # Rows of ``src`` (int32): the Monte Carlo outcomes of every (var, cell) with outcomes
    # (``draw_row``), then one row per covered cell for the exact enumeration of a move.
    draw_row = np.full((2, n_region), -1, dtype=np.int64)
    n_draw = 0
    if any_mc:
        for var in range(2):
            for ia in range(n_region):
                if tab_n[var, ia] > 0:
                    draw_row[var, ia] = n_draw
                    n_draw += 1

    # Scratch, sized for the largest scenario count of any move.
    max_scen = _max_scen(r0, c0, rows, cols, pos_r, pos_c, rs, rm, oth_total, kid_oth, kid_plus, tab, use_mc,
                         uniforms.shape[0])
    moves_r, moves_c = _moves(pos_r, pos_c, rm, rows, cols)
    n_moves = moves_r.shape[0]
    src = np.zeros((n_draw + n_region, max_scen), dtype=proto.dtype)
    if any_mc:
        ut = np.empty((n_region, n_mc))  # the column of every coverable cell, in row-major order
        col = 0
        for ia in range(n_region):
            if tab_n[0, ia] > 0 or tab_n[1, ia] > 0:
                for s in range(n_mc):
                    ut[ia, s] = uniforms[s, col]
                col += 1
        x = np.empty(n_mc)
        for var in range(2):
            for ia in range(n_region):
                nk = tab_n[var, ia]
                if nk == 0:
                    continue
                total = tab_cum[var, ia, nk - 1]
                row = src[draw_row[var, ia]]
                for s in range(n_mc):
                    x[s] = ut[ia, s] * total
                # searchsorted (right) on the running sums, capped at the last outcome: the number
                # of the first nk - 1 running sums at most u * total
                for o in range(nk - 1):
                    c = tab_cum[var, ia, o]
                    for s in range(n_mc):
                        row[s] += 1 if c <= x[s] else 0

    covpos = np.empty(n_region, dtype=np.int64)
    cov_reg = np.empty(n_region, dtype=np.int64)
    cov_var = np.empty(n_region, dtype=np.int64)
    cov_n = np.empty(n_region, dtype=np.int64)
    cov_src = np.empty(n_region, dtype=np.int64)
    cov_stride = np.empty(n_region, dtype=np.int64)  # the row of src holding covered cell k's outcomes
    cdp = np.empty((n_region, max_out))  # b~(o) - b of covered cell k
    weights = np.empty(max_scen)
    n_slots = size * size
    nb_k = np.empty(n_u * n_slots, dtype=np.int64)
    nb_w = np.empty(n_u * n_slots)
    nb_radix = np.empty(n_u * n_slots, dtype=np.int32)
    v_cell = np.empty(n_u, dtype=np.int64)
    v_start = np.empty(n_u + 1, dtype=np.int64)
    v_coupled = np.empty(n_u, dtype=np.bool_)
    v_mode = np.empty(n_u, dtype=np.int64)  # memo by code: 0 table, 1 hash; 2 none
    v_cache = np.empty(n_u, dtype=np.bool_)
    v_mask = np.empty(n_u, dtype=np.int64)
    code = np.empty(max_scen, dtype=proto.dtype)  # per scenario: the cell's local outcome, then its memo slot
    hcode = np.empty(max_scen, dtype=np.int32)  # the local outcome of a hash cell
    pad = max_scen + _ALL_CODES  # a table cell with at most _ALL_CODES codes evaluates all
    new_slot = np.empty(pad, dtype=np.int64)  # memo slots first seen for a cell, and their b'
    new_s = np.empty(pad, dtype=np.int64)  # the first scenario of each (hash and no-memo cells)
    new_b = np.empty(pad)
    acc_h = np.empty(pad)
    acc_0 = np.empty(pad)
    acc_1 = np.empty(pad)
    bt_x = np.empty(2 * max_scen + 1)  # b' of every code of a table cell (built slot by slot)
    bt_y = np.empty(2 * max_scen + 1)
    best = np.empty(max_scen)
    box = np.empty(max_scen)
    # d rows (Phi(+own) - Phi per scenario) of the cells of U(v): row a for this move, row n_u + a for
    # a Monte Carlo cell that no own report reaches (c_done: the same under every such move p, so
    # its E[g0] term c_g and its d row are computed at the first such move and reused).
    const_row = 2 * n_u if any_mc else n_u  # rows const_row + a: cells no covered cell reaches
    drows = np.empty((const_row + n_u, max_scen))
    dsel = np.empty(n_u, dtype=np.int64)  # the d row of each coupled cell
    k_done = np.zeros(n_u, dtype=np.bool_)
    c_done = np.zeros(n_u, dtype=np.bool_)
    c_g = np.empty(n_u)
    box_r0 = np.empty((2 * rm + 1) ** 2, dtype=np.int64)
    box_r1 = np.empty_like(box_r0)
    box_c0 = np.empty_like(box_r0)
    box_c1 = np.empty_like(box_r0)

    seen = np.zeros(2 * max_scen + 1, dtype=np.int32)  # stamp of the codes occurring in a table cell
    stamp = np.int32(0)
    # the memo of one cell (table, hash or one slot per scenario: fewer than 4 max_scen slots), reused
    # per hash slot: the hash cell it is taken for (a count, in the high 32 bits) and its code (low bits)
    memo_tag = np.zeros(4 * max_scen, dtype=np.int64)
    memo = np.empty(8 * max_scen)  # per memo slot: Phi (g0) and Phi(+own) - Phi (d), side by side
    hash_stamp = 0
    out = np.empty(n_moves)
    for m in range(n_moves):
        pr, pc = moves_r[m], moves_c[m]
        mc = use_mc[m]

        # Covered cells of the region, row-major, and each one's outcome in every scenario.
        ncov = 0
        for ia in range(n_region):
            own = abs(reg_r[ia] - pr) <= rs and abs(reg_c[ia] - pc) <= rs
            if not own and otf[ia] == 0:
                covpos[ia] = -1
                continue
            var = 1 if own else 0
            covpos[ia] = ncov
            cov_reg[ncov] = ia
            cov_var[ncov] = var
            cov_n[ncov] = tab_n[var, ia]
            cov_src[ncov] = draw_row[var, ia] if mc else n_draw + ncov
            for o in range(cov_n[ncov]):
                cdp[ncov, o] = tab_dp[var, ia, o]
            ncov += 1
        if mc:
            n_scen = n_mc
            for s in range(n_scen):
                weights[s] = 1.0 / n_mc
        else:  # enumeration order of numpy.indices: the last covered cell varies fastest
            n_scen = 1
            for k in range(ncov):
                n_scen *= cov_n[k]
            stride = 1
            for k in range(ncov - 1, -1, -1):  # cell k's outcome o fills runs of stride_k scenarios
                cov_stride[k] = stride
                stride *= cov_n[k]
            for s in range(n_scen):
                weights[s] = 1.0
            for k in range(ncov):  # the probabilities multiplied in cell order, run by run
                nk, run = cov_n[k], cov_stride[k]
                row = src[cov_src[k]]
                for start in range(0, n_scen, run * nk):
                    for o in range(nk):
                        po = tab_pr[cov_var[k], cov_reg[k], o]
                        for s in range(start + o * run, start + (o + 1) * run):
                            row[s] = o
                            weights[s] *= po

        # Cells of U(v) that some covered cell reaches: neighbour lists, codes and memo layout.
        n_var = 0
        v_start[0] = 0
        slot = 0
        const_sum = 0.0
        for a in range(n_u):
            ar, ac = u_r[a], u_c[a]
            coupled = abs(ar - pr) <= reach_w and abs(ac - pc) <= reach_w
            radix = 1
            first = slot
            own_reach = False
            for i in range(size):
                sr = ar - (i - rt)
                if sr < 0 or sr >= rows:
                    continue
                for j in range(size):
                    sc = ac - (j - rt)
                    if sc < 0 or sc >= cols:
                        continue
                    ia = (sr - r0) * rw + (sc - c0)
                    k = covpos[ia]
                    if k < 0:
                        continue
                    z = zf[ia]
                    if z > 0.0:
                        w = pi[i, j] / z
                    else:
                        w = 1.0 if (i == rt and j == rt) else 0.0
                    if w == 0.0:
                        continue
                    nb_k[slot] = k
                    nb_w[slot] = w
                    own_reach = own_reach or cov_var[k] == 1
                    nb_radix[slot] = min(radix, _NO_MEMO_CODE)
                    if radix <= _NO_MEMO_CODE:
                        radix *= cov_n[k]
                    slot += 1
            if slot == first:  # no covered cell reaches a: constant
                const_sum += g0c[a]
                if coupled:
                    dsel[a] = const_row + a
                    if not k_done[a]:  # the same d in every scenario of every move: filled once
                        d = g1c[a] - g0c[a]
                        row_d = drows[const_row + a]
                        for s in range(max_scen):
                            row_d[s] = d
                        k_done[a] = True
                continue
            v_cell[n_var] = a
            v_coupled[n_var] = coupled
            v_cache[n_var] = mc and not own_reach
            v_start[n_var + 1] = slot
            if radix <= 2 * n_scen:
                v_mode[n_var] = 0
            elif radix > _NO_MEMO_CODE:  # too many local outcomes to code: one slot per scenario
                v_mode[n_var] = 2
            else:  # too many local outcomes for a table: hash their codes
                hsize = 1
                while hsize < 2 * n_scen:
                    hsize *= 2
                v_mode[n_var] = 1
                v_mask[n_var] = hsize - 1
            n_var += 1

        # The next moves p' from p and their coverage rectangles in U-local coordinates.
        next_r, next_c = _moves(pr, pc, rm, rows, cols)
        n_next = next_r.shape[0]
        for q in range(n_next):
            qr, qc = next_r[q], next_c[q]
            box_r0[q] = max(qr - rs, 0) - ur0
            box_r1[q] = min(qr + rs + 1, rows) - ur0
            box_c0[q] = max(qc - rs, 0) - uc0
            box_c1[q] = min(qc + rs + 1, cols) - uc0

        expect_g = 0.0  # E[sum of g0]: the same for every p', so outside the min
        for v in range(n_var):
            a = v_cell[v]
            coupled = v_coupled[v]
            cache = v_cache[v]
            if cache and c_done[a]:
                expect_g += c_g[a]
                if coupled:
                    dsel[a] = n_u + a
                continue
            need_d = coupled or cache
            lo, hi = v_start[v], v_start[v + 1]
            mode = v_mode[v]
            # the code of the cell's local outcome in every scenario (the loops vectorise); for a table
            # cell it is its memo slot
            if mode == 0:
                row = src[cov_src[nb_k[lo]]]
                for s in range(n_scen):
                    code[s] = row[s]
                for t in range(lo + 1, hi):
                    row = src[cov_src[nb_k[t]]]
                    r = nb_radix[t]
                    for s in range(n_scen):
                        code[s] = code[s] + row[s] * r
            elif mode == 1:
                row = src[cov_src[nb_k[lo]]]
                for s in range(n_scen):
                    hcode[s] = row[s]
                for t in range(lo + 1, hi):
                    row = src[cov_src[nb_k[t]]]
                    r = nb_radix[t]
                    for s in range(n_scen):
                        hcode[s] = np.int32(hcode[s] + row[s] * r)
            # Phi once per distinct local outcome (memo slots are valid for this move only); code[s]
            # becomes the memo slot of scenario s
            n_new = 0
            if mode == 0:
                # b' of every code of the table, slot by slot in the order of the sum
                # b + sum_t (b~ - b) K; with few codes all are evaluated, else the codes that occur
                src_t, dst_t = bt_x, bt_y
                src_t[0] = base[a]
                width = 1
                for t in range(lo, hi):
                    k, w = nb_k[t], nb_w[t]
                    for o in range(cov_n[k]):
                        dx = cdp[k, o] * w
                        dst = dst_t[o * width:(o + 1) * width]  # a view: no index wrap-around, so it vectorises
                        for c in range(width):
                            dst[c] = src_t[c] + dx
                    width *= cov_n[k]
                    src_t, dst_t = dst_t, src_t
                if width <= _ALL_CODES:
                    for c in range(width):
                        new_slot[c] = c
                        new_b[c] = min(max(src_t[c], 0.0), 1.0)
                    n_new = width
                else:
                    stamp += 1
                    for s in range(n_scen):
                        seen[code[s]] = stamp
                    for c in range(width):
                        new_slot[n_new] = c
                        new_b[n_new] = min(max(src_t[c], 0.0), 1.0)
                        n_new += 1 if seen[c] == stamp else 0
            else:
                if mode == 1:
                    mask = v_mask[v]
                    hash_stamp += 1
                    taken = hash_stamp << 32  # tags below this are free (left by earlier cells)
                    for s in range(n_scen):
                        cv = hcode[s]
                        tag = taken | cv
                        h = ((cv * 2654435761) >> 16) & mask
                        while True:
                            t = memo_tag[h]
                            if t == tag:
                                break
                            if t < taken:  # free: claim it for this code
                                memo_tag[h] = tag
                                new_s[n_new] = s
                                new_slot[n_new] = h
                                n_new += 1
                                break
                            h = (h + 1) & mask
                        code[s] = h
                else:
                    for s in range(n_scen):
                        new_s[s] = s
                        new_slot[s] = s
                        code[s] = s
                    n_new = n_scen
                # b' of the new outcomes from their first scenarios, slot by slot (as above)
                b0 = base[a]
                for i in range(n_new):
                    new_b[i] = b0
                for t in range(lo, hi):
                    k, w = nb_k[t], nb_w[t]
                    row = src[cov_src[k]]
                    crow = cdp[k]
                    for i in range(n_new):
                        new_b[i] += crow[row[new_s[i]]] * w
                for i in range(n_new):
                    new_b[i] = min(max(new_b[i], 0.0), 1.0)
            ia_a = u_reg[a]
            _phi_new(tab, kof[ia_a], kpf[ia_a], need_d, new_b, new_slot, n_new, memo, acc_h, acc_0, acc_1)
            # E[g0] and the d row, gathered in one pass
            r_d = n_u + a if cache else a
            acc = _gather_g_d(memo, code, weights, drows[r_d], n_scen, mc, need_d)
            if mc:
                expect_g += acc / n_scen
                if cache:
                    c_g[a] = acc / n_scen
                    c_done[a] = True
            else:
                expect_g += acc
            if coupled:
                dsel[a] = r_d

        # min over p' of the box sums over C(p'), box rows added in row-major order
        for q in range(n_next):
            i0, i1, j0, j1 = box_r0[q], box_r1[q], box_c0[q], box_c1[q]
            for i in range(i0, i1):
                _box_row(drows, dsel, i * uw + j0, j1 - j0, box, best, n_scen, i == i0, i == i1 - 1, q == 0)
            if q > 0:  # the minimum is in box
                box, best = best, box
        expect = 0.0
        for s in range(n_scen):
            expect += weights[s] * (const_sum + best[s])
        out[m] = expect + expect_g
    return out


@njit(cache=True, error_model="numpy")
def kl_sum_kernel(predicted, q):
    """``sum_a D_KL(Bern(p_a) || Bern(q))`` in bits for every grid of the stack ``predicted``
    (``(K, n)``, C-contiguous), ``0 < q < 1``, with ``0 log 0 = 0``: the terms of :func:`_kl_terms`,
    summed in cell order."""
    n_k, n = predicted.shape
    terms = np.empty((n_k, n))
    out = np.empty(n_k)
    for k in range(n_k):
        _kl_terms(predicted[k], q, terms, k)
        total = 0.0
        for i in range(n):
            total += terms[k, i]
        out[k] = total
    return out


@njit(cache=True, error_model="numpy")
def _transition_one(post, rows, cols, pis, zs, positive, all_positive, cap, k, dst, qpad, acc, offs, ws):
    """``dst[r * cols + c] = T(post, pis[k])[r, c]`` (as :func:`transition_kernel`) with ``post``, ``zs[k]``
    and ``positive[k]`` flat (row-major, ``rows * cols``); ``qpad``, ``acc``, ``offs``, ``ws`` are scratch
    (:func:`_transition_scratch`).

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
def _transition_scratch(rows, cols, size):
    """Zeroed ``qpad`` and ``acc`` for :func:`_transition_one`."""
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
    cap (:func:`_transition_one`).
    """
    n_k = pis.shape[0]
    rows, cols = post.shape
    out = np.empty((n_k, rows, cols))
    n = rows * cols
    flat = out.reshape((n_k, n))
    post_f, zs_f, pos_f = post.reshape(n), zs.reshape((n_k, n)), positive.reshape((n_k, n))
    qpad, acc, offs, ws = _transition_scratch(rows, cols, pis.shape[1])
    for k in range(n_k):
        _transition_one(post_f, rows, cols, pis, zs_f, pos_f, all_positive, cap, k, flat[k], qpad, acc, offs, ws)
    return out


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
def _np_interp(x, xp, fp):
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


@njit(cache=True, error_model="numpy")
def _kl_terms(pred, q, terms, k):
    """``terms[k, i]`` = the KL term of cell ``i``: ``p log2(p / q) + (1 - p) log2((1 - p) / (1 - q))``
    with ``0 log 0 = 0`` (:func:`kl_sum_kernel`, :func:`score_kernel`). (An exported kernel that inlines
    :func:`_log2` itself, compiled ahead of time before ``second_kernel``, makes numba 0.68's ``pycc``
    fail to type ``second_kernel``: hence this helper.)"""
    for i in range(pred.shape[0]):
        p = pred[i]
        l1 = _log2(p / q)
        l0 = _log2((1.0 - p) / (1.0 - q))
        a = p * l1 if p > 0.0 else 0.0
        b = (1.0 - p) * l0 if p < 1.0 else 0.0
        terms[k, i] = a + b


@njit(cache=True, error_model="numpy")
def score_kernel(post, pis, zs, positive, all_positive, cap, grid, next_mean, value, xi):
    """``TargetValue.scores`` in one call, bit for bit: per strategy ``k``,
    ``-kl_sum(T(post, pis[k]), mean) + xi * interp(interp_rows(mean, grid, next_mean)[k], grid, value)``
    with ``mean = numpy.mean(post)`` (:func:`mean_kernel`), the prediction of :func:`transition_kernel`,
    the KL sum of :func:`kl_sum_kernel` (0 unless ``0 < mean < 1``) and the interpolations of
    ``target_learning._interp_rows`` and ``numpy.interp`` (:func:`_np_interp`; ``grid`` strictly
    increasing, finite, at least 2 points). The strategies' KL sums, each in cell order, are added in
    one pass over the cells (independent chains of additions side by side)."""
    rows, cols = post.shape
    n = rows * cols
    n_k = pis.shape[0]
    mean = mean_kernel(post)
    kl = np.zeros(n_k)
    if not (mean <= 0.0 or mean >= 1.0):
        post_f, zs_f, pos_f = post.reshape(n), zs.reshape((n_k, n)), positive.reshape((n_k, n))
        qpad, acc, offs, ws = _transition_scratch(rows, cols, pis.shape[1])
        pred = np.empty(n)
        terms = np.empty((n_k, n))
        for k in range(n_k):
            _transition_one(post_f, rows, cols, pis, zs_f, pos_f, all_positive, cap, k, pred, qpad, acc, offs, ws)
            _kl_terms(pred, mean, terms, k)
        for i in range(n):
            for k in range(n_k):
                kl[k] += terms[k, i]
    n_pts = grid.shape[0]
    out = np.empty(n_k)
    inside = mean > grid[0] and mean < grid[n_pts - 1]  # False for nan
    j = 0
    if inside:
        lo, hi = 0, n_pts  # the last knot at or below the mean (numpy.searchsorted(..., "right") - 1)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if grid[mid] <= mean:
                lo = mid
            else:
                hi = mid
        j = lo
    for k in range(n_k):
        if inside:
            slope = (next_mean[j + 1, k] - next_mean[j, k]) / (grid[j + 1] - grid[j])
            hat = slope * (mean - grid[j]) + next_mean[j, k]
            if np.isnan(hat):
                hat = slope * (mean - grid[j + 1]) + next_mean[j + 1, k]
        else:
            hat = _np_interp(mean, grid, next_mean[:, k])
        out[k] = -kl[k] + xi * _np_interp(hat, grid, value)
    return out
