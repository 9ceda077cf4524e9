"""The categorical (normalised, single-target) belief: the alternative that Remark rmk_dis rejects.

The paper's belief is a grid of independent per-cell Bernoulli parameters (:mod:`common.model.belief`). The
categorical belief ``q`` is one distribution over the cells (``sum_a q_a = 1``: exactly one target), with the
same sensor model (``eq_posterior``'s ``p_d``, ``p_f``) and the same prediction (``eq_transition``'s restricted,
renormalised ``pi``). Its update and its derivation are in docs/modelling.md, "The categorical belief". Pure:
numpy in, numpy out.

The prediction needs no code of its own: :func:`common.model.belief.transition` is ``eq_transition``'s Markov
kernel, and its cap at 1 never acts on a distribution (no cell can receive more than the total mass, 1), so it
is exactly the categorical filter's prediction and keeps the sum at 1.

Not wired into ``mts sim`` or ``mts run`` yet (no ``belief_model`` config key): this is the numpy reference
the kernels and the server would be checked against.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def fuse_reports(q: np.ndarray, reports: Sequence[tuple[Sequence[tuple[int, int]], Sequence[int]]], *,
                 pd: float, pf: float) -> np.ndarray:
    """Bayes for one step's reports on a categorical belief ``q`` (rows x cols, summing to 1).

    ``reports``: per searcher, its covered cells and one bit per cell. With the target at ``x``, a report
    ``o`` on cell ``a`` has likelihood ``L1(o) = p_d^o (1-p_d)^(1-o)`` if ``a = x``, else ``L0(o) = p_f^o
    (1-p_f)^(1-o)``; reports are independent given ``x``. So

        q~_x  is proportional to  q_x  prod_{r: a_r = x} L1(o_r)  prod_{r: a_r != x} L0(o_r),

    computed in logs with the impossible factors (``L = 0``: ``p_f = 0`` and a positive elsewhere, ``p_d = 1``
    and a negative here) counted apart, so that ``p_f = 0`` and ``p_d = 1`` are exact. When every cell's weight is
    0 (reports impossible under ``q``) the prior is returned, as :func:`common.model.belief.posterior` does.
    """
    q = np.asarray(q, dtype=np.float64)
    log_l1 = np.zeros(q.shape)  # sum of log L1 over the reports on each cell
    log_l0_on = np.zeros(q.shape)  # sum of log L0 over the reports on each cell (to take out of the total)
    zero_l1 = np.zeros(q.shape, dtype=np.int64)  # impossible reports on the cell if the target is there
    zero_l0_on = np.zeros(q.shape, dtype=np.int64)  # reports on the cell with L0 = 0
    total_log_l0, total_zero_l0 = 0.0, 0
    for cells, bits in reports:
        for (r, c), o in zip(cells, bits):
            l1, l0 = (pd, pf) if o else (1.0 - pd, 1.0 - pf)
            if l1 > 0.0:
                log_l1[r, c] += np.log(l1)
            else:
                zero_l1[r, c] += 1
            if l0 > 0.0:
                log_l0_on[r, c] += np.log(l0)
                total_log_l0 += np.log(l0)
            else:
                zero_l0_on[r, c] += 1
                total_zero_l0 += 1
    possible = (zero_l1 == 0) & (total_zero_l0 - zero_l0_on == 0) & (q > 0.0)
    log_w = np.where(possible, np.log(np.where(q > 0.0, q, 1.0)) + log_l1 + (total_log_l0 - log_l0_on), -np.inf)
    if not np.any(possible):
        return q.copy()
    w = np.exp(log_w - np.max(log_w))
    return w / w.sum()

