"""The stages of :func:`common.kernels.lookahead.second_kernel` that run once per move ``p``: its covered
cells and scenarios, the memo layout of the window ``U(v)``, the expected ``Phi`` of every cell some covered
cell reaches (codes, distinct local outcomes, their ``Phi``) and the expected minimum over the next moves.

Inlined into the kernel (``inline="always"``): the same machine code as one function. The scratch the
stages share is allocated once per decision (:func:`move_scratch`) in named tuples.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from common.kernels.entropy import phi_new
from common.kernels.geometry import feasible_moves
from common.kernels.scenarios import box_row, gather_g_d

_ALL_CODES = 64  # table cells with at most this many codes evaluate Phi for all of them
_NO_MEMO_CODE = 1 << 30  # cells with more local outcomes than this are evaluated without memo (int32 codes)

# The covered cells of a move: region cell -> index k (-1: none), and per k its region cell, variant (1: the
# own report), outcome count, row of src, run length in the enumeration and b~(o) - b; the scenarios' weights.
Cover = namedtuple("Cover", ["pos", "reg", "var", "n", "src", "stride", "dp", "weights"])
# The cells of U(v) some covered cell reaches: their neighbour slots (covered cell, weight K, radix) and
# per such cell its U index, first slot, coupling (in a next coverage), memo mode (0 table, 1 hash, 2
# none), whether its E[Phi] is the same under every move (a Monte Carlo cell no own report reaches), hash mask.
Layout = namedtuple("Layout", ["nb_k", "nb_w", "nb_radix", "cell", "start", "coupled", "mode", "cache", "mask"])
# Per scenario: the cell's local outcome, then its memo slot (hcode: a hash cell's outcome); the new local
# outcomes (memo slot, first scenario, b'); Phi's accumulators; b' of a table's codes; the table stamps;
# the memo (hash tags, and per slot Phi and Phi(+own) - Phi side by side).
Memo = namedtuple("Memo", ["code", "hcode", "new_slot", "new_s", "new_b", "acc_h", "acc_0", "acc_1", "bt_x",
                           "bt_y", "seen", "tag", "values"])
# The d rows (Phi(+own) - Phi per scenario) of U(v): row a for this move, row n_u + a for a cached cell,
# row const_row + a for a cell no covered cell reaches; the d row of each coupled cell; which constant
# rows are filled; which cached cells are done, with their E[Phi].
Rows = namedtuple("Rows", ["d", "sel", "k_done", "c_done", "c_g", "const_row"])
# The next moves' coverage rectangles in U-local coordinates, and the box sums and their minimum.
Boxes = namedtuple("Boxes", ["r0", "r1", "c0", "c1", "best", "box"])


@njit(cache=True, inline="always")
def move_scratch(n_region, n_u, max_out, max_scen, size, rm, any_mc, proto):
    """The scratch of the per-move stages, sized for the largest scenario count of any move:
    ``(Cover, Layout, Memo, Rows, Boxes)``."""
    cover = Cover(np.empty(n_region, dtype=np.int64), np.empty(n_region, dtype=np.int64),
                  np.empty(n_region, dtype=np.int64), np.empty(n_region, dtype=np.int64),
                  np.empty(n_region, dtype=np.int64), np.empty(n_region, dtype=np.int64),
                  np.empty((n_region, max_out)), np.empty(max_scen))
    n_slots = n_u * size * size
    layout = Layout(np.empty(n_slots, dtype=np.int64), np.empty(n_slots), np.empty(n_slots, dtype=np.int32),
                    np.empty(n_u, dtype=np.int64), np.empty(n_u + 1, dtype=np.int64), np.empty(n_u, dtype=np.bool_),
                    np.empty(n_u, dtype=np.int64), np.empty(n_u, dtype=np.bool_), np.empty(n_u, dtype=np.int64))
    # allocated in the order of the kernel before its stages
    code, hcode = np.empty(max_scen, dtype=proto.dtype), np.empty(max_scen, dtype=np.int32)
    pad = max_scen + _ALL_CODES  # a table cell with at most _ALL_CODES codes evaluates all
    new_slot, new_s, new_b = np.empty(pad, dtype=np.int64), np.empty(pad, dtype=np.int64), np.empty(pad)
    acc_h, acc_0, acc_1 = np.empty(pad), np.empty(pad), np.empty(pad)
    bt_x, bt_y = np.empty(2 * max_scen + 1), np.empty(2 * max_scen + 1)
    best, box = np.empty(max_scen), np.empty(max_scen)
    const_row = 2 * n_u if any_mc else n_u
    rows = Rows(np.empty((const_row + n_u, max_scen)), np.empty(n_u, dtype=np.int64), np.zeros(n_u, dtype=np.bool_),
                np.zeros(n_u, dtype=np.bool_), np.empty(n_u), const_row)
    n_moves = (2 * rm + 1) ** 2
    boxes = Boxes(np.empty(n_moves, dtype=np.int64), np.empty(n_moves, dtype=np.int64),
                  np.empty(n_moves, dtype=np.int64), np.empty(n_moves, dtype=np.int64), best, box)
    # the memo of one cell (table, hash or one slot per scenario: fewer than 4 max_scen slots), reused
    # per hash slot: the hash cell it is taken for (a count, in the high 32 bits) and its code (low bits)
    memo = Memo(code, hcode, new_slot, new_s, new_b, acc_h, acc_0, acc_1, bt_x, bt_y,
                np.zeros(2 * max_scen + 1, dtype=np.int32), np.zeros(4 * max_scen, dtype=np.int64),
                np.empty(8 * max_scen))
    return cover, layout, memo, rows, boxes


@njit(cache=True, inline="always")
def cover_cells(cover, src, pr, pc, mc, rs, reg_r, reg_c, otf, tab_n, tab_pr, tab_dp, draw_row, n_draw, n_mc):
    """The covered cells of the region under the move to ``(pr, pc)`` (row-major: the neighbours' and the
    own coverage ``C(p)``) and the scenarios of their joint outcome: with ``mc`` the ``n_mc`` draws of
    :func:`~common.kernels.lookahead_decision.outcome_rows`, equally weighted, else every joint outcome in
    the enumeration order of ``numpy.indices`` (the last covered cell varies fastest), written into the
    enumeration rows of ``src``, weighted by the product of the cells' outcome probabilities in cell order.
    Returns the number of scenarios."""
    covpos, cov_reg, cov_var, cov_n, cov_src, cov_stride, cdp, weights = cover
    ncov = 0
    for ia in range(reg_r.shape[0]):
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
    return n_scen


@njit(cache=True, inline="always")
def window_layout(layout, rows_d, cover, pr, pc, reach_w, u_r, u_c, g0c, g1c, zf, pi, r0, c0, rw, rows, cols, rt,
                  n_scen, mc):
    """The memo layout of ``U(v)`` under the move to ``(pr, pc)``: for every cell the covered cells that
    reach it through the prediction (``K(a, c) = pi(a - c) / Z(c)``, ``eq_transition``) with the radix of
    their outcomes in its code, and its memo mode; a cell none reaches keeps its constant ``Phi``
    (``eq_Phi_def``), summed, and its constant d row. Returns ``(n_var, const_sum)``: the number of
    reached cells and the sum of the constant ``Phi``'s."""
    nb_k, nb_w, nb_radix, v_cell, v_start, v_coupled, v_mode, v_cache, v_mask = layout
    drows, dsel, k_done, const_row = rows_d.d, rows_d.sel, rows_d.k_done, rows_d.const_row
    covpos, cov_var, cov_n = cover.pos, cover.var, cover.n
    size = 2 * rt + 1
    n_var = 0
    v_start[0] = 0
    slot = 0
    const_sum = 0.0
    for a in range(u_r.shape[0]):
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
                    for s in range(row_d.shape[0]):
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
    return n_var, const_sum


@njit(cache=True, inline="always")
def cell_codes(mode, lo, hi, src, cov_src, nb_k, nb_radix, code, hcode, n_scen):
    """The mixed-radix code of a cell's local outcome (the outcomes of the covered cells in its neighbour
    slots ``lo:hi``) in every scenario, into ``code`` for a table cell (``mode`` 0: the code is its memo
    slot) or ``hcode`` for a hash cell (1); loops over the scenarios that vectorise."""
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


@njit(cache=True, inline="always")
def table_outcomes(code, new_slot, new_b, seen, bt_x, bt_y, b0, lo, hi, nb_k, nb_w, cov_n, cdp, n_scen, stamp):
    """The new local outcomes of a table cell: ``b'`` (``eq_transition`` after the outcomes, capped to
    ``[0, 1]``) of every code, built slot by slot in the order of the sum ``b + sum_t (b~ - b) K``; all codes
    when there are at most ``_ALL_CODES``, else those a new ``stamp`` marks as occurring.
    Returns ``(n_new, stamp)``."""
    src_t, dst_t = bt_x, bt_y
    src_t[0] = b0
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
    n_new = 0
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
    return n_new, stamp


@njit(cache=True, inline="always")
def hashed_outcomes(code, hcode, new_s, new_slot, memo_tag, mode, mask, n_scen, hash_stamp):
    """The new local outcomes of a hash cell (``mode`` 1: its codes hashed into the memo's free slots, a
    slot taken for this cell tagged with a new ``hash_stamp``) or of a cell without memo (2: one slot per
    scenario), each with its first scenario; ``code[s]`` becomes the memo slot of scenario ``s``.
    Returns ``(n_new, hash_stamp)``."""
    n_new = 0
    if mode == 1:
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
    return n_new, hash_stamp


@njit(cache=True, inline="always")
def first_scenario_beliefs(new_b, new_s, n_new, b0, lo, hi, nb_k, nb_w, src, cov_src, cdp):
    """``b'`` of each new local outcome of a hash or no-memo cell from its first scenario, slot by slot in
    the order of the sum ``b + sum_t (b~ - b) K`` (as :func:`table_outcomes`), capped to ``[0, 1]``."""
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


@njit(cache=True, inline="always")
def expect_cells(layout, memo, rows_d, cover, src, n_var, n_scen, mc, base, u_reg, kof, kpf, tab, stamp, hash_stamp):
    """``E[sum of Phi(lambda'(a), b'_a)]`` (``eq_Phi_def``) over the reached cells of ``U(v)``, the same for
    every next move (so outside the minimum), with ``Phi`` once per distinct local outcome of a cell, and
    the d row of each cell a next coverage holds or a cached cell; a cached cell's term and row are reused
    from the first move that computed them. Returns ``(expect_g, stamp, hash_stamp)``. (Every array is taken
    out of its tuple once, here: a tuple's field read in the loop costs a reference count update.)"""
    nb_k, nb_w, nb_radix, v_cell, v_start, v_coupled, v_mode, v_cache, v_mask = layout
    code, hcode, new_slot, new_s, new_b, acc_h, acc_0, acc_1, bt_x, bt_y, seen, memo_tag, memo_v = memo
    drows, dsel, c_done, c_g = rows_d.d, rows_d.sel, rows_d.c_done, rows_d.c_g
    cov_src, cov_n, cdp, weights = cover.src, cover.n, cover.dp, cover.weights
    n_u = u_reg.shape[0]
    expect_g = 0.0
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
        cell_codes(mode, lo, hi, src, cov_src, nb_k, nb_radix, code, hcode, n_scen)
        # Phi once per distinct local outcome (memo slots are valid for this move only)
        if mode == 0:
            n_new, stamp = table_outcomes(code, new_slot, new_b, seen, bt_x, bt_y, base[a], lo, hi, nb_k, nb_w, cov_n,
                                          cdp, n_scen, stamp)
        else:
            n_new, hash_stamp = hashed_outcomes(code, hcode, new_s, new_slot, memo_tag, mode, v_mask[v], n_scen,
                                                hash_stamp)
            first_scenario_beliefs(new_b, new_s, n_new, base[a], lo, hi, nb_k, nb_w, src, cov_src, cdp)
        ia_a = u_reg[a]
        phi_new(tab, kof[ia_a], kpf[ia_a], need_d, new_b, new_slot, n_new, memo_v, acc_h, acc_0, acc_1)
        # E[g0] and the d row, gathered in one pass
        r_d = n_u + a if cache else a
        acc = gather_g_d(memo_v, code, weights, drows[r_d], n_scen, mc, need_d)
        if mc:
            expect_g += acc / n_scen
            if cache:
                c_g[a] = acc / n_scen
                c_done[a] = True
        else:
            expect_g += acc
        if coupled:
            dsel[a] = r_d
    return expect_g, stamp, hash_stamp


@njit(cache=True, inline="always")
def next_boxes(boxes, pr, pc, rs, rm, rows, cols, ur0, uc0):
    """The next moves ``p'`` from ``(pr, pc)`` and their coverage rectangles ``C(p')`` in U-local
    coordinates. Returns their number."""
    box_r0, box_r1, box_c0, box_c1 = boxes.r0, boxes.r1, boxes.c0, boxes.c1
    next_r, next_c = feasible_moves(pr, pc, rm, rows, cols)
    n_next = next_r.shape[0]
    for q in range(n_next):
        qr, qc = next_r[q], next_c[q]
        box_r0[q] = max(qr - rs, 0) - ur0
        box_r1[q] = min(qr + rs + 1, rows) - ur0
        box_c0[q] = max(qc - rs, 0) - uc0
        box_c1[q] = min(qc + rs + 1, cols) - uc0
    return n_next


@njit(cache=True, inline="always")
def expected_minimum(boxes, rows_d, n_next, uw, n_scen, weights, const_sum):
    """``E_o[const_sum + min_{p'} sum_{a in C(p')} d_a]``: the inner minimum of ``eq_lookahead_cost`` over
    the next moves, each box's rows added in row-major order (:func:`~common.kernels.scenarios.box_row`),
    then weighted over the scenarios in scenario order."""
    box_r0, box_r1, box_c0, box_c1, best, box = boxes
    drows, dsel = rows_d.d, rows_d.sel
    for q in range(n_next):
        i0, i1, j0, j1 = box_r0[q], box_r1[q], box_c0[q], box_c1[q]
        for i in range(i0, i1):
            box_row(drows, dsel, i * uw + j0, j1 - j0, box, best, n_scen, i == i0, i == i1 - 1, q == 0)
        if q > 0:  # the minimum is in box
            box, best = best, box
    expect = 0.0
    for s in range(n_scen):
        expect += weights[s] * (const_sum + best[s])
    return expect
