"""The stages of :func:`common.kernels.lookahead.second_kernel` that run once per decision, for every move:
the region laid out flat, the window ``U(v)``'s prediction before the outcomes, the outcome tables of every
region cell and the Monte Carlo outcomes drawn from the uniforms.

Inlined into the kernel (``inline="always"``): the same machine code as one function.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from common.kernels.entropy import binary_entropy, information


@njit(cache=True, inline="always")
def normalisers(pi, r0, c0, rh, rw, rows, cols, rt):
    """``Z(a') = sum_y pi(y) [a' + y on the grid]`` of every cell of the ``rh x rw`` region from grid cell
    ``(r0, c0)``, row-major: the normaliser of the feasible strategy of ``eq_transition``
    (``belief.move_normaliser``), summed in row-major displacement order."""
    n_region = rh * rw
    size = 2 * rt + 1
    zf = np.zeros(n_region)
    for ia in range(n_region):
        ar, ac = r0 + ia // rw, c0 + ia % rw
        for i in range(size):
            if 0 <= ar + i - rt < rows:
                for j in range(size):
                    if 0 <= ac + j - rt < cols:
                        zf[ia] += pi[i, j]
    return zf


@njit(cache=True, inline="always")
def flat_region(r0, c0, rh, rw, oth_total, kid_oth, kid_plus):
    """The region's cells row-major: their grid rows and columns, their key tables without and with one
    more own report, and the neighbours' report counts ``(reg_r, reg_c, kof, kpf, otf)``."""
    n_region = rh * rw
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
    return reg_r, reg_c, kof, kpf, otf


@njit(cache=True, inline="always")
def window_prior(bf, zf, pi, tab, kof, kpf, r0, c0, rw, ur0, uc0, uh, uw, rows, cols, rt):
    """The window ``U(v)`` (``uh x uw`` grid cells from ``(ur0, uc0)``), row-major: each cell's region
    index and grid position, ``T(b)`` before the cap (``eq_transition``, in the summation order of
    ``belief.transition``), and the ``Phi`` (``eq_Phi_def``, as ``h(b) - I``) of the capped value without
    and with one more own report, which a cell keeps when no covered cell reaches it.
    Returns ``(u_reg, u_r, u_c, base, g0c, g1c)``."""
    size = 2 * rt + 1
    n_u = uh * uw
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
    return u_reg, u_r, u_c, base, g0c, g1c


@njit(cache=True, inline="always")
def outcome_tables(bf, tab, kof, kpf, otf, reg_r, reg_c, pos_r, pos_c, reach_w):
    """The outcome table of every region cell in two variants: as covered by the neighbours only (0, cells
    they cover) and with the own report added (1, cells within ``reach_w`` of the position, which some
    move covers). Per outcome ``o`` (in the order of ``outcome_likelihoods``): its probability, the running
    sum of those, and ``b~(o) - b`` (``eq_posterior``). Returns ``(tab_pr, tab_cum, tab_dp, tab_n)``."""
    n_region = bf.shape[0]
    max_out = (tab.shape[1] - 3) // 2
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
    return tab_pr, tab_cum, tab_dp, tab_n


@njit(cache=True, inline="always")
def outcome_rows(tab_n, tab_cum, uniforms, any_mc, max_scen, proto):
    """The rows of outcomes ``src`` (of the dtype of ``proto``, ``max_scen`` scenarios wide): with
    ``any_mc``, first the Monte Carlo outcome in every draw of each (variant, cell) with outcomes, row
    ``draw_row[var, cell]`` (the uniforms' column of each coverable cell in row-major order; the outcome
    is the first whose running sum exceeds ``u * total``, ``searchsorted`` right, capped at the last), then
    one row per region cell for the exact enumeration of a move (filled per move).
    Returns ``(draw_row, n_draw, src)``."""
    n_region = tab_n.shape[1]
    n_mc = uniforms.shape[0]
    draw_row = np.full((2, n_region), -1, dtype=np.int64)
    n_draw = 0
    if any_mc:
        for var in range(2):
            for ia in range(n_region):
                if tab_n[var, ia] > 0:
                    draw_row[var, ia] = n_draw
                    n_draw += 1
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
    return draw_row, n_draw, src
