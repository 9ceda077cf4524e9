"""The per-cell expected entropy ``Phi`` (``eq_Phi_def``) of a cell whose coverage key has outcome table ``kid``:
plainly (:func:`phi`), as the prior entropy less the information (:func:`information`), and for many
beliefs at once into the lookahead's memo (:func:`phi_new`, with vectorised logarithms)."""

from __future__ import annotations

import numpy as np
from numba import njit

from common.kernels.logarithm import log2


@njit(cache=True)
def binary_entropy(p: float) -> float:
    """Binary entropy in bits with ``h(0) = h(1) = 0`` (as :func:`common.model.belief.entropy`)."""
    q = 1.0 - p
    a = p * np.log2(p) if p > 0.0 else 0.0
    b = q * np.log2(q) if q > 0.0 else 0.0
    return -(a + b)


@njit(cache=True)
def phi(tab: np.ndarray, kid: int, b: float) -> float:
    """``Phi`` (``eq_Phi_def``) of a cell with belief ``b`` whose coverage key has table ``kid``.

    ``tab[kid]`` is ``[n, H1, H0, L1 (width), L0 (width)]`` (see ``policies._Tables``);
    table 0 is the empty key: ``Phi(0, b) = h(b)``. Written as the plain sum over
    outcomes ``sum_j P_j h(b~_j)``. (Array arguments make numba calls slow, hence
    one table rather than several arrays.)
    """
    if kid == 0:
        return binary_entropy(b)
    width = (tab.shape[1] - 3) // 2
    total = 0.0
    for j in range(int(tab[kid, 0])):
        l1 = tab[kid, 3 + j]
        l0 = tab[kid, 3 + width + j]
        num = b * l1
        den = num + (1.0 - b) * l0
        post = num / den if den > 0.0 else b
        total += den * binary_entropy(post)
    return total


@njit(cache=True)
def information(tab: np.ndarray, kid: int, b: float) -> float:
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
                acc_h[i] = (0.0 - b * log2(b)) - q * log2(q)  # b in [0, 1]: 0 log 0 = 0
        elif cnt == 1:
            for i in range(n):
                b = new_b[i]
                q = 1.0 - b
                pa = b * l1a + q * l0a
                acc_h[i] = (0.0 - b * log2(b)) - q * log2(q)
                acc[i] = acc[i] - pa * log2(pa)
        else:
            for i in range(n):
                b = new_b[i]
                q = 1.0 - b
                pa = b * l1a + q * l0a
                pb = b * l1b + q * l0b
                acc_h[i] = (0.0 - b * log2(b)) - q * log2(q)
                acc[i] = (acc[i] - pa * log2(pa)) - pb * log2(pb)
    elif cnt == 1:
        for i in range(n):
            b = new_b[i]
            q = 1.0 - b
            pa = b * l1a + q * l0a
            acc[i] = acc[i] - pa * log2(pa)
    elif cnt == 2:
        for i in range(n):
            b = new_b[i]
            q = 1.0 - b
            pa = b * l1a + q * l0a
            pb = b * l1b + q * l0b
            acc[i] = (acc[i] - pa * log2(pa)) - pb * log2(pb)
    else:
        for i in range(n):
            b = new_b[i]
            q = 1.0 - b
            pa = b * l1a + q * l0a
            pb = b * l1b + q * l0b
            pc = b * l1c + q * l0c
            acc[i] = ((acc[i] - pa * log2(pa)) - pb * log2(pb)) - pc * log2(pc)


@njit(cache=True, error_model="numpy")
def phi_new(tab, k0, k1, need_d, new_b, slots, n, memo, acc_h, acc_0, acc_1):
    """The memo entries of ``n`` new local outcomes of a cell with beliefs ``new_b`` (capped):
    ``memo[2 slots[i]] = Phi(k0, b_i) = h(b_i) - I(k0, b_i)`` and ``memo[2 slots[i] + 1] =
    Phi(k1, b_i) - Phi(k0, b_i) = I(k0, b_i) - I(k1, b_i)`` (0 without ``need_d``), ``I`` as
    :func:`information` with each ``-p log2 p`` sum over outcomes in outcome order; loops over the
    outcomes with vectorised logarithms (:func:`log2`), up to three outcomes per pass (:func:`_plogp`:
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
