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
  are at most ``_ALL_CODES`` of them and else those a stamp marks as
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

from common.kernels.entropy import binary_entropy, information, phi, phi_new
from common.kernels.geometry import feasible_moves
from common.kernels.scenarios import box_row, gather_g_d

_ALL_CODES = 64  # table cells with at most this many codes evaluate Phi for all of them
_NO_MEMO_CODE = 1 << 30  # cells with more local outcomes than this are evaluated without memo (int32 codes)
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
        hb = binary_entropy(bc)
        g0c[a] = hb - information(tab, kof[ia], bc)
        g1c[a] = hb - information(tab, kpf[ia], bc)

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
    moves_r, moves_c = feasible_moves(pos_r, pos_c, rm, rows, cols)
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
        next_r, next_c = feasible_moves(pr, pc, rm, rows, cols)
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
            phi_new(tab, kof[ia_a], kpf[ia_a], need_d, new_b, new_slot, n_new, memo, acc_h, acc_0, acc_1)
            # E[g0] and the d row, gathered in one pass
            r_d = n_u + a if cache else a
            acc = gather_g_d(memo, code, weights, drows[r_d], n_scen, mc, need_d)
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
                box_row(drows, dsel, i * uw + j0, j1 - j0, box, best, n_scen, i == i0, i == i1 - 1, q == 0)
            if q > 0:  # the minimum is in box
                box, best = best, box
        expect = 0.0
        for s in range(n_scen):
            expect += weights[s] * (const_sum + best[s])
        out[m] = expect + expect_g
    return out
