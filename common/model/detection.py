"""Detection rule, detectability criteria and the empirical coverage probability.

- Definition (detection threshold): ``max_a h(b~_a) <= alpha`` and exactly one
  cell with ``b~_a > 0.5`` (rule ``max_cell``, the paper's definition); the other
  readings of the paper's text are rules too (``total``, ``non_peak``: :func:`detection`).
- Theorem homogeneous (``eq_supermartingale``) and Corollary no false alarm.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import lru_cache

import numpy as np

from common.errors import ModelError
from common.model.belief import entropy
from common.model.geometry import coverage_cells


def detection(posterior: np.ndarray, alpha: float, *, rule: str = "max_cell",
              cell_entropy: np.ndarray | None = None) -> tuple[bool, tuple[int, int] | None]:
    """``(detected, peak)``: the alpha rule on ``b~``; ``peak`` is the unique cell above 0.5 if detected.

    Every rule needs exactly one cell with ``b~_a > 0.5``; then, with ``h`` the binary entropy:

    - ``max_cell`` (the paper's Definition detection threshold): ``max_a h(b~_a) <= alpha``;
    - ``total`` (the E1 text, "the total entropy drops below alpha"): ``sum_a h(b~_a) <= alpha``;
    - ``non_peak``: ``h(b~_a) <= alpha`` for every cell but that peak (the peak need only exceed 0.5).

    ``total`` implies ``max_cell``, which implies ``non_peak``.
    ``cell_entropy``: ``entropy(posterior)`` if the caller has it already."""
    peak, statistic = rule_statistic(posterior, rule=rule, cell_entropy=cell_entropy)
    ok = peak is not None and statistic <= alpha
    return ok, peak if ok else None


def rule_statistic(posterior: np.ndarray, *, rule: str,
                   cell_entropy: np.ndarray | None = None) -> tuple[tuple[int, int] | None, float]:
    """``(peak, statistic)`` of :func:`detection`: the rule holds for ``alpha`` iff ``peak`` is not None and
    ``statistic <= alpha`` (one statistic scores every ``alpha`` of a rule: :mod:`common.model.readings`).
    ``peak`` is None (and the statistic ``inf``) unless exactly one cell has ``b~_a > 0.5``."""
    above = np.argwhere(posterior > 0.5)
    if len(above) != 1:
        return None, math.inf
    peak = (int(above[0][0]), int(above[0][1]))
    cell_entropy = entropy(posterior) if cell_entropy is None else cell_entropy
    if rule == "max_cell":
        return peak, float(np.max(cell_entropy))
    if rule == "total":
        return peak, float(np.sum(cell_entropy))
    if rule == "non_peak":
        others = np.delete(cell_entropy.ravel(), peak[0] * cell_entropy.shape[1] + peak[1])
        return peak, float(np.max(others)) if others.size else -math.inf
    raise ModelError(f"unknown detection rule {rule!r}")


def argmax_cell(posterior: np.ndarray) -> tuple[int, int]:
    """The cell of highest posterior (first in row-major order on ties)."""
    r, c = np.unravel_index(int(np.argmax(posterior)), posterior.shape)
    return int(r), int(c)


def peak_cell(posterior: np.ndarray) -> tuple[int, int] | None:
    """The trace's ``peak``: the argmax cell when its posterior exceeds 0.5, else None."""
    cell = argmax_cell(posterior)
    return cell if posterior[cell] > 0.5 else None


@lru_cache(maxsize=1024)
def delta_for_alpha(alpha: float) -> float:
    """``delta`` in (0, 0.5] with ``h(delta) = alpha`` (bisection until the interval stops shrinking).

    ``h(delta)`` then equals ``alpha`` to rounding; ``delta`` itself is only as
    accurate as the inverse of ``h`` is conditioned: near ``alpha = 1`` (``h`` is
    flat at 0.5) to about ``1e-8``.
    """
    if not 0.0 < alpha <= 1.0:
        raise ModelError(f"alpha must be in (0, 1], got {alpha}")
    lo, hi = 0.0, 0.5
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if float(entropy(mid)) < alpha:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def detectability(*, pd: float, pf: float, lam: int, cells: int, rho: float, alpha: float) -> dict:
    """Theorem homogeneous: check ``eq_supermartingale`` and ``alpha >= h(rho / C)``.

    ``lower = (1-delta) p_f^l / (delta p_d^l + (1-delta) p_f^l)``,
    ``upper = rho delta (1-p_f)^l / (delta (1-p_d)^l + (1-delta) (1-p_f)^l)``,
    ``holds = lower <= rho/C <= upper``; ``detectable`` (this project's exact check of the
    theorem, a sufficient condition) is ``holds and alpha_ok``. ``corollary`` is the
    paper's Corollary no false alarm as the paper states it: with ``p_f = 0`` and ``C > 1``
    alpha-detectable for any ``alpha > h(rho / C)``. Its proof takes the right side of
    ``eq_supermartingale`` at ``p_f = 0`` to be ``rho / (1 + (1-p_d)^lambda)``; it is
    ``rho delta / (delta (1-p_d)^lambda + 1 - delta)`` (docs/modelling.md), so the
    corollary can claim what the exact check refutes (p_f = 0, C = 9, rho = 0.5,
    alpha = 0.4): it is reported beside ``detectable``, never folded into it.
    """
    delta = delta_for_alpha(alpha)
    ratio = rho / cells
    lower = (1 - delta) * pf**lam / (delta * pd**lam + (1 - delta) * pf**lam)
    upper = rho * delta * (1 - pf) ** lam / (delta * (1 - pd) ** lam + (1 - delta) * (1 - pf) ** lam)
    holds = bool(lower <= ratio <= upper)
    h_ratio = float(entropy(ratio))
    alpha_ok = bool(alpha >= h_ratio)
    # Both results assume (Assumption homogeneous) P(target covered) >= rho > 0; with
    # rho = 0 (e.g. an empirical rho from a run that never covered the target)
    # eq_supermartingale can hold trivially (p_f = 0: 0 <= 0 <= 0), yet nothing follows.
    covered = rho > 0.0
    corollary = bool(covered and pf == 0.0 and cells > 1 and alpha > h_ratio)
    return {
        "delta": delta, "lower": lower, "ratio": ratio, "upper": upper, "holds": holds,
        "alpha_ok": alpha_ok, "h_ratio": h_ratio, "corollary": corollary,
        "detectable": bool(covered and holds and alpha_ok),
    }


def prediction_weights(pi: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``w_a``: the share of a cell's own belief that the prediction ``T(., pi)`` leaves on it (``eq_transition``).

    ``w_a = pi[r, r] / sum of pi over the displacements feasible from a`` (pi restricted to the grid and
    renormalised, ``r = r_mt``). The uniform walk with ``r_mt = 1``: 1/9 inside, 1/6 on an edge, 1/4 in a corner.
    """
    pi = np.asarray(pi, dtype=np.float64)
    r = pi.shape[0] // 2
    rows, cols = shape
    out = np.empty(shape)
    for a in range(rows):
        for c in range(cols):
            feasible = pi[max(0, r - a): r + rows - a, max(0, r - c): r + cols - c]
            total = float(feasible.sum())
            out[a, c] = pi[r, r] / total if total > 0.0 else 1.0
    return out


def sensors_to_detect(*, pd: float, pf: float, alpha: float, weight: float, model: str = "bernoulli") -> float:
    """How many positive reports ``lambda*`` one fusion needs to lift a cell to ``1 - delta`` (``h(delta) = alpha``).

    After a prediction a cell keeps at most the share ``w`` of its own belief (:func:`prediction_weights`; the
    inflow from neighbours, which hold little mass once a peak stands out, is neglected), so its prior is at most
    ``w``. ``lambda`` positive reports multiply its odds by ``(p_d / p_f)^lambda`` (``eq_posterior``), and its
    entropy is within ``alpha`` only from ``b~ >= 1 - delta``:

        w (p_d/p_f)^lambda / (1 - w) >= (1 - delta) / delta
        <=>  lambda >= ln((1 - delta) (1 - w) / (delta w)) / ln(p_d / p_f).

    A team that cannot put ``lambda*`` sensors on one cell in one step never meets the ``max_cell`` rule under
    that prediction, whatever it does (p_d = 0.8, p_f = 0.3, alpha = 0.4, the uniform walk: 3.6 in a corner,
    4.1 on an edge, 4.6 inside). ``inf`` when ``p_d <= p_f`` (reports carry no evidence for the target) or
    ``w = 0`` (a prediction that never stays, such as ``lazy0``, leaves the cell none of its own belief).

    ``model = "categorical"`` (docs/modelling.md, "The categorical belief"): the cell's odds against the rest
    move by its own reports and by the others' too, at best (all the rest of the mass on cells every sensor
    reports negative) by ``(p_d (1 - p_f) / (p_f (1 - p_d)))^lambda``, so ``lambda*`` divides by that log instead
    (1.6 in a corner, 2.0 inside at the values above: three sensors are not barred). A prediction of a
    distribution leaves a cell at most ``w`` of the peak plus its share of the rest, which sums to 1 with it.
    """
    if not (0.0 <= weight <= 1.0 and 0.0 <= pf < 1.0 and 0.0 < pd <= 1.0):
        raise ModelError(f"sensors_to_detect needs 0 <= weight <= 1, 0 <= pf < 1, 0 < pd <= 1; got weight={weight}, "
                         f"pd={pd}, pf={pf}")
    if weight == 0.0:
        return math.inf
    delta = delta_for_alpha(alpha)
    need = (1.0 - delta) * (1.0 - weight) / (delta * weight)
    if need <= 1.0:
        return 0.0
    if pf == 0.0:
        return 1.0  # one positive report is proof (no false alarms)
    if pd <= pf:
        return math.inf
    if model == "categorical":
        return 1.0 if pd == 1.0 else math.log(need) / math.log(pd * (1.0 - pf) / (pf * (1.0 - pd)))
    return math.log(need) / math.log(pd / pf)


def empirical_rho(steps: Iterable[dict], *, sensing_radius: int, shape: tuple[int, int]) -> dict:
    """From trace step records: ``rho`` = fraction of steps whose true target cell is covered.

    Also the mean number of covered cells ``C`` and the mean coverage count
    ``lambda`` over covered cells, the other inputs of Theorem homogeneous.
    Counted on cell sets (exact integers), a few microseconds a step: a campaign does it for every run.
    """
    hits = total = 0
    cells_sum = lam_sum = 0.0
    for step in steps:
        squares = [coverage_cells(tuple(s["pos"]), sensing_radius, shape) for s in step["searchers"]]
        covered = set().union(*squares)
        total += 1
        hits += tuple(step["target"]) in covered
        cells_sum += len(covered)
        lam_sum += sum(len(sq) for sq in squares) / len(covered) if covered else 0.0
    if total == 0:
        return {"rho": 0.0, "cells": 0.0, "lam": 0.0, "steps": 0}
    return {"rho": hits / total, "cells": cells_sum / total, "lam": lam_sum / total, "steps": total}
