"""The categorical (normalised, single-target) belief: the alternative that Remark rmk_dis rejects.

The paper's belief is a grid of independent per-cell Bernoulli parameters (:mod:`common.model.belief`). The
categorical belief ``q`` is one distribution over the cells (``sum_a q_a = 1``: exactly one target), with the
same sensor model (``eq_posterior``'s ``p_d``, ``p_f``) and the same prediction (``eq_transition``'s restricted,
renormalised ``pi``). Its update and its derivation are in docs/modelling.md, "The categorical belief". Pure:
numpy in, numpy out.

The prediction needs no code of its own: :func:`common.model.belief.transition` is ``eq_transition``'s Markov
kernel, and its cap at 1 never acts on a distribution (no cell can receive more than the total mass, 1), so it
is exactly the categorical filter's prediction and keeps the sum at 1.

``belief_model = "categorical"`` runs it: :class:`common.model.agents.ServerModel` fuses a step's reports with
:func:`fuse_step_in_place` (the likelihood-ratio form, in plain floats on the covered cells and one
normalisation over the grid, as cheap as the Bernoulli fusion), checked against :func:`fuse_reports` (the
reference, in logs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

SensorReport = tuple[Sequence[tuple[int, int]], Sequence[int], float, float]  # cells, bits, p_d, p_f


def fuse_reports(q: np.ndarray, reports: Sequence[tuple[Sequence[tuple[int, int]], Sequence[int]]], *,
                 pd: float, pf: float) -> np.ndarray:
    """:func:`fuse_sensor_reports` for one sensor model shared by every report."""
    return fuse_sensor_reports(q, [(cells, bits, pd, pf) for cells, bits in reports])


def fuse_sensor_reports(q: np.ndarray, reports: Sequence[SensorReport]) -> np.ndarray:
    """Bayes for one step's reports on a categorical belief ``q`` (rows x cols, summing to 1).

    ``reports``: per searcher, its covered cells, one bit per cell and its ``p_d``, ``p_f``. With the target at
    ``x``, a report ``o`` on cell ``a`` has likelihood ``L1(o) = p_d^o (1-p_d)^(1-o)`` if ``a = x``, else
    ``L0(o) = p_f^o (1-p_f)^(1-o)``; reports are independent given ``x``. So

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
    for cells, bits, pd, pf in reports:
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


def fuse_step_in_place(q: np.ndarray, reports: Sequence[SensorReport]) -> None:
    """One step's reports (each with its searcher's ``p_d``, ``p_f``) on ``q``, in place: the likelihood-ratio
    form ``q~_x = q_x R_x / sum_y q_y R_y`` of docs/modelling.md, "The categorical belief".

    ``R`` multiplies only the covered cells, in plain floats (a coverage square is a few cells), then one
    normalisation over the grid. A positive report with ``L0 = 0`` (``p_f = 0``) puts the target in its cell;
    two such cells, or weights that all vanish, are reports impossible under ``q``: ``q`` is left unchanged.
    A weight too large for a float (``p_f`` near 0) falls back to :func:`fuse_sensor_reports`, in logs."""
    prior = q.copy()
    forced: set[tuple[int, int]] = set()
    for cells, bits, pd, pf in reports:
        for (r, c), o in zip(cells, bits):
            l1, l0 = (pd, pf) if o else (1.0 - pd, 1.0 - pf)
            if l0 > 0.0:
                q[r, c] = float(q[r, c]) * (l1 / l0)
            else:
                q[r, c] = float(q[r, c]) * l1
                forced.add((r, c))
    if forced:
        cell = next(iter(forced))
        possible = len(forced) == 1 and q[cell] > 0.0
        q[...] = 0.0 if possible else prior
        if possible:
            q[cell] = 1.0
        return
    total = float(q.sum())
    if total > 0.0 and math.isfinite(total):
        q /= total
    elif total == 0.0:
        q[...] = prior
    else:  # inf (or inf * 0 = nan): a ratio beyond a float
        q[...] = fuse_sensor_reports(prior, reports)
