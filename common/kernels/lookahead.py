"""The searcher's lookahead (``eq_lookahead_cost``): its immediate term, the outcome counts that choose
between exact enumeration and Monte Carlo, and its expected second term (:func:`second_kernel`).

Pure functions of arrays. :mod:`common.model.policies` prepares the inputs and holds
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
  are at most ``lookahead_move._ALL_CODES`` of them and else those a stamp marks as
  occurring; other cells hash their codes. The memoised ``Phi`` is written as
  ``h(b) - I`` (fewer logarithms) and evaluated for all new local outcomes of
  a cell at once (:func:`common.kernels.entropy.phi_new`) with an inlined logarithm the compiler
  vectorises (:func:`common.kernels.logarithm.log2`: bit operations and fdlibm's polynomial, within 3
  ulp of ``numpy.log2``; plain IEEE arithmetic, so the same on every
  machine). ``Phi`` and ``Phi(+own) - Phi`` sit side by side in the memo and
  are gathered in one pass (:func:`common.kernels.scenarios.gather_g_d`); the box sums over ``C(p')``
  add up to three rows of ``Phi(+own) - Phi`` per pass and fold in the
  minimum (:func:`common.kernels.scenarios.box_row`), in the same order of additions as one row at a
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

from common.kernels.entropy import phi
from common.kernels.geometry import feasible_moves
from common.kernels.lookahead_decision import flat_region, normalisers, outcome_rows, outcome_tables, window_prior
from common.kernels.lookahead_move import (
    cover_cells,
    expect_cells,
    expected_minimum,
    move_scratch,
    next_boxes,
    window_layout,
)

_NARROW_SCEN = 1 << 15  # up to this many scenarios, codes and memo slots (below 4 x scenarios) fit uint16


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
            g0 = phi(tab, kid_oth[r - r0, c - c0], b)
            g1 = phi(tab, kid_plus[r - r0, c - c0], b)
            total += g0
            delta[r - wr0, c - wc0] = g1 - g0
    moves_r, moves_c = feasible_moves(pos_r, pos_c, rm, rows, cols)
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
    moves_r, moves_c = feasible_moves(pos_r, pos_c, rm, rows, cols)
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
    moves_r, moves_c = feasible_moves(pos_r, pos_c, rm, rows, cols)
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
    """:func:`second_kernel` (the expected second term of ``eq_lookahead_cost``) with outcome rows and codes
    of the dtype of ``proto``, in inlined stages: once
    per decision the region and the window ``U(v)`` (:mod:`~common.kernels.lookahead_decision`), then per
    move ``p`` its scenarios, the expected ``Phi`` of ``U(v)`` and the expected minimum over the next
    moves (:mod:`~common.kernels.lookahead_move`). Memo slots are relative to the cell (one memo buffer,
    reused cell after cell)."""
    rh, rw = b_region.shape
    bf = b_region.ravel()
    zf = normalisers(pi, r0, c0, rh, rw, rows, cols, rt)
    reg_r, reg_c, kof, kpf, otf = flat_region(r0, c0, rh, rw, oth_total, kid_oth, kid_plus)
    reach_u, reach_w = rs + 2 * rm, rs + rm
    ur0, ur1 = max(pos_r - reach_u, 0), min(pos_r + reach_u + 1, rows)
    uc0, uc1 = max(pos_c - reach_u, 0), min(pos_c + reach_u + 1, cols)
    uh, uw = ur1 - ur0, uc1 - uc0
    u_reg, u_r, u_c, base, g0c, g1c = window_prior(bf, zf, pi, tab, kof, kpf, r0, c0, rw, ur0, uc0, uh, uw, rows,
                                                   cols, rt)
    tab_pr, tab_cum, tab_dp, tab_n = outcome_tables(bf, tab, kof, kpf, otf, reg_r, reg_c, pos_r, pos_c, reach_w)
    n_mc = uniforms.shape[0]
    any_mc = False
    for m in range(use_mc.shape[0]):
        any_mc = any_mc or use_mc[m]
    max_scen = _max_scen(r0, c0, rows, cols, pos_r, pos_c, rs, rm, oth_total, kid_oth, kid_plus, tab, use_mc, n_mc)
    moves_r, moves_c = feasible_moves(pos_r, pos_c, rm, rows, cols)
    draw_row, n_draw, src = outcome_rows(tab_n, tab_cum, uniforms, any_mc, max_scen, proto)
    cover, layout, memo, rows_d, boxes = move_scratch(rh * rw, uh * uw, (tab.shape[1] - 3) // 2, max_scen,
                                                      2 * rt + 1, rm, any_mc, proto)
    stamp = np.int32(0)  # of the codes occurring in a table cell
    hash_stamp = 0  # of the memo slots a hash cell takes
    out = np.empty(moves_r.shape[0])
    for m in range(moves_r.shape[0]):
        pr, pc, mc = moves_r[m], moves_c[m], use_mc[m]
        n_scen = cover_cells(cover, src, pr, pc, mc, rs, reg_r, reg_c, otf, tab_n, tab_pr, tab_dp, draw_row, n_draw,
                             n_mc)
        n_var, const_sum = window_layout(layout, rows_d, cover, pr, pc, reach_w, u_r, u_c, g0c, g1c, zf, pi, r0, c0,
                                         rw, rows, cols, rt, n_scen, mc)
        n_next = next_boxes(boxes, pr, pc, rs, rm, rows, cols, ur0, uc0)
        expect_g, stamp, hash_stamp = expect_cells(layout, memo, rows_d, cover, src, n_var, n_scen, mc, base, u_reg,
                                                   kof, kpf, tab, stamp, hash_stamp)
        out[m] = expected_minimum(boxes, rows_d, n_next, uw, n_scen, cover.weights, const_sum) + expect_g
    return out
