"""Statistics of a campaign (pure: plain values and numpy in, plain values out; no I/O).

A *run* here is one row of ``results.csv`` as a dict (see
:data:`common.campaign.store.CSV_COLUMNS`): ``detected_at`` is an int or ``None``
(censored at ``max_steps``), ``correct`` a bool or ``None``.

Conventions (docs/experiments.md, "Running a campaign" and "The campaign folder"):
- detection rate = detected runs / runs; quartiles of the detection step are
  taken among the detected runs only (numpy's linear interpolation, the same as
  the box plots);
- false-detection rate = detections at a cell that is not the target's / detected runs;
- the *censored median* counts a censored run as "after the limit" (+inf) and
  takes the middle data point (``inverted_cdf``): it is ``None`` (i.e. "beyond
  the step limit") when more than half the runs never detected. Comparisons
  between policies use it, so a policy that often fails cannot look fast on the
  few runs it detected.
- entropy curves: a run stops at its detection step (as the paper's plots);
  the band at step t is over the runs still searching at t.

The paper's claims, tested on these numbers, are in :mod:`common.campaign.claims`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.model.detection import delta_for_alpha, detectability, prediction_weights, sensors_to_detect

Q = (25.0, 50.0, 75.0)


def quartiles(values: Sequence[float]) -> tuple[float, float, float] | None:
    """``(q1, median, q3)`` of ``values`` (linear interpolation), or None when empty."""
    if len(values) == 0:
        return None
    q1, med, q3 = np.percentile(np.asarray(values, dtype=np.float64), Q)
    return float(q1), float(med), float(q3)


def censored_quantile(detected_at: Sequence[int | None], q: float) -> float | None:
    """The ``q``-quantile of detection steps with censored runs as +inf; None if it is +inf."""
    if len(detected_at) == 0:
        return None
    x = np.array([math.inf if d is None else float(d) for d in detected_at])
    value = float(np.quantile(x, q, method="inverted_cdf"))
    return None if math.isinf(value) else value


def group_stats(rows: Sequence[dict]) -> dict:
    """Per cell of a table: detection rate, quartiles among detected, false-detection rate."""
    n = len(rows)
    steps = [r["detected_at"] for r in rows if r["detected_at"] is not None]
    wrong = sum(1 for r in rows if r["detected_at"] is not None and not r["correct"])
    qs = quartiles(steps)
    return {
        "runs": n,
        "detected": len(steps),
        "censored": n - len(steps),
        "detection_rate": len(steps) / n if n else math.nan,
        "q1": qs[0] if qs else None,
        "median": qs[1] if qs else None,
        "q3": qs[2] if qs else None,
        "iqr": (qs[2] - qs[0]) if qs else None,
        "false_detections": wrong,
        "false_detection_rate": wrong / len(steps) if steps else None,
        "censored_median": censored_quantile([r["detected_at"] for r in rows], 0.5),
        "max_steps": max((int(r["max_steps"]) for r in rows), default=None),
        "mean_wall_s": float(np.mean([r["wall_s"] for r in rows])) if rows else None,
        "mean_cpu_s": float(np.mean([r["cpu_s"] for r in rows])) if rows else None,
        "mean_steps": float(np.mean([r["steps"] for r in rows])) if rows else None,
    }


def reading_rows(rows: Sequence[dict], curves: dict, *, experiment: str, reading: tuple[str, float]) -> list[dict]:
    """``rows`` (one scenario's runs) as scored for ``reading = (detection_rule, alpha)``: each row with the
    ``detected_at`` and ``correct`` of that reading, from its curve line's ``readings``; rows without one are left
    out. :func:`group_stats` of the result is the reading's cell of the table."""
    rule, alpha = reading
    out = []
    for row in rows:
        curve = curves.get((experiment, row["scenario"], row["run"]))
        found = next((r for r in (curve or {}).get("readings", ())
                      if r["detection_rule"] == rule and r["alpha"] == alpha), None)
        if found is not None:
            out.append({**row, "detected_at": found["detected_at"], "correct": found["correct"]})
    return out


def pooled_coverage(rows: Sequence[dict]) -> dict:
    """Step-weighted means over runs of the per-run ``rho``, ``C`` and ``lambda`` columns.

    ``rho`` = fraction of all steps whose true target cell was covered (the
    empirical coverage probability of Assumption homogeneous), ``cells`` = mean
    number of covered cells C, ``lam`` = mean coverage count of covered cells.
    """
    total = sum(int(r["steps"]) for r in rows)
    if total == 0:
        return {"rho": 0.0, "cells": 0.0, "lam": 0.0, "steps": 0}
    return {
        key: sum(float(r[col]) * int(r["steps"]) for r in rows) / total
        for key, col in (("rho", "rho"), ("cells", "mean_cells"), ("lam", "mean_lambda"))
    } | {"steps": total}


def theorem_check(rows: Sequence[dict], *, pd: float, pf: float, alpha: float) -> dict:
    """Theorem homogeneous (``eq_supermartingale``) with the empirical rho of ``rows``.

    The theorem assumes every covered cell is covered exactly lambda times and
    |C(t)| = C at every step; our runs do not, so we use C = the mean number of
    covered cells rounded to an integer and lambda = the mean coverage count
    rounded to an integer (at least 1), and rho = the pooled empirical coverage
    probability (an average, hence an optimistic stand-in for the theorem's
    uniform lower bound).
    """
    cov = pooled_coverage(rows)
    cells = max(1, int(round(cov["cells"])))
    lam = max(1, int(round(cov["lam"])))
    result = detectability(pd=pd, pf=pf, lam=lam, cells=cells, rho=cov["rho"], alpha=alpha)
    return {"rho": cov["rho"], "mean_cells": cov["cells"], "mean_lambda": cov["lam"],
            "cells": cells, "lam": lam, **result}


def curve_band(curves: Sequence[Sequence[float]], *, min_active: int = 1) -> dict:
    """Median and quartile band of per-step curves of different lengths.

    A run stops at its detection step, so at step t the statistics are over the
    runs still searching at t (``active[t]``); steps with fewer than
    ``min_active`` such runs are left out.
    """
    length = max((len(c) for c in curves), default=0)
    t, q1, med, q3, active = [], [], [], [], []
    for step in range(length):
        values = [c[step] for c in curves if len(c) > step]
        if len(values) < min_active:
            break
        a, b, c = np.percentile(values, Q)
        t.append(step)
        q1.append(float(a))
        med.append(float(b))
        q3.append(float(c))
        active.append(len(values))
    return {"t": t, "q1": q1, "median": med, "q3": q3, "active": active}


def entropy_shape(entropy: Sequence[float], hits: Sequence[bool], *, early_steps: int = 40,
                  persist: int = 5) -> dict:
    """What E1's claim is about, read off one run's total posterior entropy curve.

    ``h0`` = entropy at t = 0; ``early_min`` and ``t_min`` = the lowest entropy in
    the first ``early_steps`` steps and where; ``rebound`` = the highest rise after
    ``t_min``; ``rises`` = how many climbs of 5% of ``h0`` or more from a running low,
    each ended by a fall of as much (cycles of decline and increase); ``first_persistent_hit``
    = the first t from which the argmax cell is the target for ``persist``
    consecutive steps (None if never).
    """
    h = np.asarray(entropy, dtype=np.float64)
    if h.size == 0:
        return {}
    early = h[: max(1, min(early_steps, h.size))]
    t_min = int(np.argmin(early))
    rebound = float(np.max(h[t_min:]) - h[t_min])
    step_up = 0.05 * h[0]
    rises, low, high, rising = 0, h[0], h[0], False
    for value in h[1:]:
        if rising:
            high = max(high, value)
            if high - value >= step_up:  # the climb is over: a new decline
                rising, low = False, value
        else:
            low = min(low, value)
            if value - low >= step_up:
                rises += 1
                rising, high = True, value
    first = None
    run = 0
    for t, hit in enumerate(hits):
        run = run + 1 if hit else 0
        if run == persist:
            first = t - persist + 1
            break
    return {"h0": float(h[0]), "early_min": float(early[t_min]), "t_min": t_min, "rebound": rebound,
            "rises": rises, "first_persistent_hit": first, "hit_steps": int(sum(bool(x) for x in hits)),
            "final": float(h[-1])}


def one_fusion_test(*, pd: float, pf: float, alpha: float, pi: np.ndarray, shape: tuple[int, int],
                    sensors: int) -> dict:
    """Can one fusion lift a cell to ``1 - delta`` (``h(delta) = alpha``) under the prediction ``pi``?

    Per cell ``a``: ``lambda*_a`` = :func:`common.model.detection.sensors_to_detect` with the weight
    ``w_a`` of :func:`common.model.detection.prediction_weights`. The ``max_cell`` rule (and ``total``, which
    implies it) can hold only at a cell the team can put ``lambda*_a`` sensors on in one step: with ``sensors``
    (the team size, every searcher covering the cell) the test is *open* iff ``sensors >= min_a lambda*_a``,
    else *barred*. It neglects the belief that flows in from the neighbours (small once one peak stands out), so
    it is the test of the issue's analysis, not a theorem; E5 sets it beside the measured rates.
    ``prior_needed`` is the prior from which ``sensors`` positive reports reach ``1 - delta``
    (``odds = (1 - delta) / delta / (p_d / p_f)^sensors``), to set beside ``w_max``, the most the prediction
    leaves on any cell: the gap is what the neglected inflow would have to supply.
    """
    weights = prediction_weights(pi, shape)
    need = np.array([[sensors_to_detect(pd=pd, pf=pf, alpha=alpha, weight=float(w)) for w in row] for row in weights])
    rows, cols = shape
    corner, edge, inside = float(need[0, 0]), float(need[0, cols // 2]), float(need[rows // 2, cols // 2])
    delta = delta_for_alpha(alpha)
    odds = (1.0 - delta) / delta / ((pd / pf) ** sensors if pf > 0.0 else math.inf)
    return {"min": float(need.min()), "max": float(need.max()), "corner": corner, "edge": edge, "inside": inside,
            "sensors": sensors, "open": bool(sensors >= need.min()), "prior_needed": odds / (1.0 + odds),
            "w_max": float(weights.max())}
